"""The ``serve`` command's flags: the server's (address, limits, logs) and access and TLS.

Kept here, not in the CLI module, so the service's settings live beside the service
(:class:`.config.ServiceConfig` fields of the same meaning). No web imports.
"""

from __future__ import annotations

import argparse
import math
import os

from ..options import positive_int

__all__ = ["TOKENS_ENV", "add_server_flags", "add_access_flags", "access_settings"]

#: Where ``--tokens`` comes from when the flag is not given.
TOKENS_ENV = "KAIHARA_KF_TOKENS_FILE"


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text[:40]}'") from None
    if not (value > 0 and value < math.inf):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got '{text[:40]}'")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got '{text}'") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be from 0 to 65535, got {value}")
    return value


def add_server_flags(p: argparse.ArgumentParser) -> None:
    """Add ``--host --port --workers --max-upload-mb --max-frames --timeout --log-level --log-format
    --grace --root-path`` (defaults from :mod:`kaihara_kf.options`)."""
    from ..options import SERVICE_GRACE_S, SERVICE_MAX_FRAMES, SERVICE_MAX_UPLOAD_BYTES, SERVICE_TIMEOUT_S

    mb = 1024 * 1024
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=_port, default=8000, help="TCP port (default 8000)")
    p.add_argument("--workers", type=positive_int, metavar="N", help="render worker processes (default: CPU count)")
    p.add_argument("--max-upload-mb", type=_positive_float, default=SERVICE_MAX_UPLOAD_BYTES / mb, metavar="MB",
                   help=f"largest accepted request body (default {SERVICE_MAX_UPLOAD_BYTES / mb:g})")
    p.add_argument("--max-frames", type=positive_int, default=SERVICE_MAX_FRAMES, metavar="N",
                   help=f"longest accepted clip in frames (default {SERVICE_MAX_FRAMES:,})")
    p.add_argument("--timeout", type=_positive_float, default=SERVICE_TIMEOUT_S, metavar="S",
                   help=f"per-request time limit in seconds; past it 503/504 (default {SERVICE_TIMEOUT_S:g})")
    p.add_argument("--log-level", choices=("critical", "error", "warning", "info", "debug"), default="info",
                   help="server log level (default info)")
    p.add_argument("--log-format", choices=("text", "json"), default="text",
                   help="access log lines: text, or one JSON object per line (default text)")
    p.add_argument("--grace", type=_positive_float, default=SERVICE_GRACE_S, metavar="S",
                   help=f"on SIGTERM/SIGINT, seconds requests in flight may take to finish (default {SERVICE_GRACE_S:g})")
    p.add_argument("--root-path", default="", metavar="PREFIX",
                   help="URL prefix a reverse proxy serves this under, e.g. /kaihara (default: none)")


def _address_list(text: str) -> tuple[str, ...]:
    import ipaddress

    if text.strip().lower() == "none":
        return ()
    entries = tuple(e.strip() for e in text.split(",") if e.strip())
    for entry in entries:
        try:
            ipaddress.ip_network(entry, strict=False)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{entry[:60]}' is not an IP address or network") from None
    return entries


def add_access_flags(parser: argparse.ArgumentParser) -> None:
    """Add ``--tokens --metrics-token --rate --burst --per-client --trusted-proxies --certfile --keyfile``."""
    g = parser.add_argument_group("access", "who may use the service, how much, and over TLS "
                                            "(see the README's HTTP service section)")
    g.add_argument("--tokens", metavar="FILE", default=os.environ.get(TOKENS_ENV) or None,
                   help=f"tokens file, one 'name: token' or 'name: sha256:HEX' per line; every route but "
                        f"/healthz then needs 'Authorization: Bearer <token>'; SIGHUP re-reads it "
                        f"(default: ${TOKENS_ENV}, else none: no authentication)")
    g.add_argument("--metrics-token", metavar="NAME",
                   help="the entry of the tokens file that alone opens /metrics (default: /metrics is open)")
    g.add_argument("--rate", type=_positive_float, metavar="R",
                   help="requests per second per client (its token, or its address without tokens); "
                        "over it 429 with Retry-After (default: no limit)")
    g.add_argument("--burst", type=positive_int, metavar="N",
                   help="requests a client may send at once under --rate (default: 2 s worth, at least 10)")
    g.add_argument("--per-client", type=positive_int, metavar="N",
                   help="uploads in flight per client; over it 429 (default: no limit but the server's own)")
    g.add_argument("--trusted-proxies", type=_address_list, metavar="LIST", default=("127.0.0.1", "::1"),
                   help="addresses/networks whose X-Forwarded-For/-Proto/-Host name the client, comma-separated, "
                        "or 'none' (default: 127.0.0.1,::1, a proxy on this machine)")
    g.add_argument("--certfile", metavar="PEM", help="serve HTTPS with this certificate chain (default: plain HTTP)")
    g.add_argument("--keyfile", metavar="PEM", help="the certificate's private key (default: in --certfile)")


def access_settings(args) -> dict:
    """The :class:`.config.ServiceConfig` fields the flags set."""
    return {"tokens_file": args.tokens, "metrics_token": args.metrics_token, "rate": args.rate,
            "burst": args.burst, "per_client": args.per_client, "trusted_proxies": tuple(args.trusted_proxies),
            "certfile": args.certfile, "keyfile": args.keyfile}
