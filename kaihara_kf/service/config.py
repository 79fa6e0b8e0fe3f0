"""Limits and settings of one service instance (no web imports)."""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..options import (MAX_REQUEST_COUNT, SERVICE_GRACE_S, SERVICE_MAX_FRAMES, SERVICE_MAX_UPLOAD_BYTES,
                       SERVICE_TIMEOUT_S)

__all__ = ["DEFAULT_MAX_UPLOAD_BYTES", "DEFAULT_MAX_FRAMES", "DEFAULT_TIMEOUT_S", "MAX_COUNT", "ServiceConfig"]

# The defaults live with the other shells' in kaihara_kf.options (the CLI's help reads them there).
DEFAULT_MAX_UPLOAD_BYTES = SERVICE_MAX_UPLOAD_BYTES
DEFAULT_MAX_FRAMES = SERVICE_MAX_FRAMES
DEFAULT_TIMEOUT_S = SERVICE_TIMEOUT_S
DEFAULT_GRACE_S = SERVICE_GRACE_S
#: Keyframes one request may ask for (:data:`kaihara_kf.options.MAX_REQUEST_COUNT`; the
#: adaptive count's own cap is another number, ``selection.MAX_COUNT``).
MAX_COUNT = MAX_REQUEST_COUNT
LOG_FORMATS = ("text", "json")


@dataclass(frozen=True)
class ServiceConfig:
    """Limits, pool size and connection handling of one service instance.

    workers : render worker processes (default: the CPU count).
    max_upload_bytes : largest request body; larger ones get 413 before they are read.
    max_frames : longest clip, in frames; longer ones get 413 (applied while parsing).
    timeout_s : wall-clock limit of one request once its upload is in (queueing for a
        worker included); past it the request gets 503 (still queued) or 504 (running,
        the worker is killed).
    upload_timeout_s : limit for receiving the upload itself (408 past it).
    max_queue : requests that may wait for a free worker while all are busy; more get
        503 at once (0: no waiting).
    header_timeout_s : a connection must deliver a complete request head within this
        long of opening (or of its previous answer), else it is closed (408 if it sent
        part of one). Bounds idle and slow-header ("slowloris") connections.
    keep_alive_s : idle time after an answer before a keep-alive connection is closed.
    max_connections : open connections; past it the oldest connection that has no
        request in flight is closed, so idle sockets cannot starve new clients. Capped
        below the process's file-descriptor limit at start.
    max_concurrency : requests in flight (queued or running, uploads included); past it
        503 at once.
    grace_s : on SIGTERM/SIGINT, how long requests in flight may take to finish.
    log_format : access log lines as 'text' or 'json' (one object per line).
    test_hooks : let the ``_hook`` query option crash/stall a worker. Only the test suite
        sets it (``create_app(test_hooks=True)``); the CLI never does.

    Access (who may use the service, and how much; see :mod:`.access`):

    tokens_file : the tokens file (``name: token`` or ``name: sha256:<hex>`` per line);
        when set every route but ``/healthz`` needs a token. Re-read on SIGHUP.
    metrics_token : the name of the entry in the tokens file that alone opens
        ``/metrics`` (and nothing else); None leaves ``/metrics`` open.
    rate, burst : requests per second per client, and how many at once (default
        :func:`.limits.default_burst`); None: no rate limit.
    per_client : jobs (uploads) in flight per client; None: only the global bounds.
    trusted_proxies : addresses or networks whose ``X-Forwarded-For/-Proto/-Host``
        are believed (a reverse proxy on this machine by default).
    certfile, keyfile : PEM certificate chain and private key: serve HTTPS.
    """

    workers: int | None = None
    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES
    max_frames: int = DEFAULT_MAX_FRAMES
    timeout_s: float = DEFAULT_TIMEOUT_S
    upload_timeout_s: float = 60.0
    max_queue: int = 256
    header_timeout_s: float = 10.0
    keep_alive_s: float = 5.0
    max_connections: int = 1000
    max_concurrency: int = 512
    grace_s: float = DEFAULT_GRACE_S
    log_format: str = "text"
    test_hooks: bool = False

    # --- access: tokens, per-client limits, TLS ---------------------------------------
    tokens_file: str | None = None
    metrics_token: str | None = None
    rate: float | None = None
    burst: int | None = None
    per_client: int | None = None
    trusted_proxies: tuple[str, ...] = ("127.0.0.1", "::1")
    certfile: str | None = None
    keyfile: str | None = None

    def pool_size(self) -> int:
        return self.workers or os.cpu_count() or 1
