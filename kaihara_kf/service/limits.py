"""Per-client limits: requests per second (token buckets) and jobs in flight; who a client is.

A client is its token's name when the server has tokens, else its address. The
address is the socket's peer, or — when that peer is a trusted proxy — the address
the proxy saw, from ``X-Forwarded-For`` read right to left past trusted proxies (the
entries further left are whatever the client wrote, so they are never believed).
"""

from __future__ import annotations

import ipaddress
import math
import time

__all__ = ["RateLimiter", "JobLimiter", "TrustedProxies", "default_burst"]


def default_burst(rate: float) -> int:
    """Requests a client may send at once: two seconds' worth, and at least 10 (a
    browser opening ``/docs`` asks for about six things)."""
    return max(10, math.ceil(2 * rate))


class RateLimiter:
    """A token bucket per client: ``rate`` requests per second, ``burst`` at once.

    Memory is bounded: past ``max_clients`` buckets, the full ones (clients that have
    been quiet long enough to be indistinguishable from new ones) are dropped, and if
    that is not enough the oldest half.
    """

    def __init__(self, rate: float, burst: int | None = None, *, max_clients: int = 100_000, clock=time.monotonic):
        self.rate = float(rate)
        self.burst = float(burst if burst is not None else default_burst(rate))
        self.max_clients = max_clients
        self._clock = clock
        self._buckets: dict[str, tuple[float, float]] = {}

    def take(self, client: str) -> float:
        """0 if ``client`` may go now (one token spent), else the seconds until it may."""
        now = self._clock()
        level, then = self._buckets.get(client, (self.burst, now))
        level = min(self.burst, level + (now - then) * self.rate)
        if level >= 1.0:
            self._buckets[client] = (level - 1.0, now)
            if len(self._buckets) > self.max_clients:
                self._prune(now)
            return 0.0
        self._buckets[client] = (level, now)
        return (1.0 - level) / self.rate

    def _prune(self, now: float) -> None:
        full = [k for k, (level, then) in self._buckets.items() if level + (now - then) * self.rate >= self.burst]
        for k in full:
            del self._buckets[k]
        if len(self._buckets) > self.max_clients:
            for k in list(self._buckets)[: len(self._buckets) // 2]:
                del self._buckets[k]


class JobLimiter:
    """At most ``per_client`` jobs in flight per client."""

    def __init__(self, per_client: int):
        self.per_client = int(per_client)
        self._running: dict[str, int] = {}

    def acquire(self, client: str) -> bool:
        n = self._running.get(client, 0)
        if n >= self.per_client:
            return False
        self._running[client] = n + 1
        return True

    def release(self, client: str) -> None:
        n = self._running.get(client, 0) - 1
        if n > 0:
            self._running[client] = n
        else:
            self._running.pop(client, None)

    def running(self, client: str) -> int:
        return self._running.get(client, 0)


def _header(scope, name: bytes) -> str | None:
    values = [v.decode("latin-1") for k, v in scope.get("headers", ()) if k == name]
    return ",".join(values) if values else None


class TrustedProxies:
    """Addresses (or networks) whose ``X-Forwarded-For`` / ``-Proto`` / ``-Host`` are believed."""

    def __init__(self, entries=()):
        self.networks = tuple(ipaddress.ip_network(e, strict=False) for e in entries)

    def __contains__(self, host) -> bool:
        try:
            ip = ipaddress.ip_address(host)
        except ValueError:
            return False
        if ip.version == 6 and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return any(ip in net for net in self.networks)

    def client_address(self, scope) -> str:
        """The client's address: the peer, or what a trusted proxy says it saw."""
        client = scope.get("client")
        peer = str(client[0]) if client else "-"
        if peer not in self:
            return peer
        forwarded = _header(scope, b"x-forwarded-for")
        if not forwarded:
            return peer
        address = peer
        for hop in reversed([h.strip() for h in forwarded.split(",")]):
            try:
                ipaddress.ip_address(hop)
            except ValueError:
                break  # garbage: believe nothing further left
            address = hop
            if hop not in self:
                break
        return address

    def forwarded(self, scope, name: bytes) -> str | None:
        """A trusted proxy's ``X-Forwarded-<name>`` (its last value), or None."""
        client = scope.get("client")
        if not client or str(client[0]) not in self:
            return None
        value = _header(scope, b"x-forwarded-" + name)
        return value.split(",")[-1].strip().lower() if value else None
