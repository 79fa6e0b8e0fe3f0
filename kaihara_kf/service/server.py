"""Running the app: the listening socket, uvicorn, logs, signals and draining."""

from __future__ import annotations

import logging
import signal
import socket
import sys
from dataclasses import replace

from .config import LOG_FORMATS, ServiceConfig

__all__ = ["bind_socket", "serve"]


def _is_loopback(host: str) -> bool:
    import ipaddress

    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening socket, or a one-line UsageError saying why not."""
    from ..errors import UsageError

    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(2048)
    except OSError as exc:
        raise UsageError(f"cannot listen on {host}:{port}: {exc.strerror or exc}; "
                         "choose another port or host") from None
    sock.set_inheritable(True)
    return sock


def _connection_cap(cfg: ServiceConfig) -> int:
    """``max_connections``, kept below the file-descriptor limit (which is raised to its hard cap)."""
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        if hard == resource.RLIM_INFINITY or soft < hard:
            target = 65536 if hard == resource.RLIM_INFINITY else hard
            try:
                resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
                soft = target
            except (OSError, ValueError):
                pass
    except ImportError:  # not POSIX
        return cfg.max_connections
    # Leave room for the workers' pipes, logs, the listening socket and imports.
    reserve = 64 + 4 * cfg.pool_size()
    return max(16, min(cfg.max_connections, soft - reserve))


def _configure_access_log(log_format: str, level: str) -> None:
    from .middleware import ACCESS_LOGGER

    logger = logging.getLogger(ACCESS_LOGGER)
    logger.handlers.clear()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s" if log_format == "json" else "%(levelname)s:     %(message)s"))
    logger.addHandler(handler)
    logger.propagate = False
    logger.setLevel(logging.INFO if level in ("info", "debug", "trace") else logging.WARNING)


def serve(host: str = "127.0.0.1", port: int = 8000, config: ServiceConfig | None = None, *,
          sock: socket.socket | None = None, log_level: str = "info", root_path: str = "", **overrides) -> int:
    """Run the service until SIGTERM/SIGINT, then drain: returns 0.

    On the signal the socket stops accepting, idle connections are closed, requests in
    flight get ``grace_s`` to finish (then are cancelled), the workers stop.
    """
    from ..errors import UsageError

    try:
        import uvicorn

        from .protocol import guarded_protocol
    except ImportError:
        raise UsageError("the service needs its extra: pip install 'kaihara_kf[service]'") from None
    cfg = replace(config or ServiceConfig(), **overrides)
    if cfg.log_format not in LOG_FORMATS:
        raise UsageError(f"log format '{cfg.log_format}': use one of {', '.join(LOG_FORMATS)}")
    if sock is None:
        sock = bind_socket(host, port)
    if not _is_loopback(host):
        print(f"kaihara-kf: warning: listening on {host}:{port}, beyond this machine; the service has "
              "no authentication, so put it behind a proxy that has", file=sys.stderr)
    from .app import create_app

    max_connections = _connection_cap(cfg)
    app = create_app(cfg)
    protocol = guarded_protocol(cfg.header_timeout_s, max_connections)
    app.state.service.metrics.connections_closed = protocol.shed
    _configure_access_log(cfg.log_format, log_level)
    server = uvicorn.Server(uvicorn.Config(
        app, log_level=log_level, root_path=root_path, http=protocol,
        access_log=False,  # ours carries the request id (middleware.RequestContext)
        timeout_keep_alive=max(1, round(cfg.keep_alive_s)),
        timeout_graceful_shutdown=max(1, round(cfg.grace_s)),
        h11_max_incomplete_event_size=64 * 1024,
    ))
    # uvicorn drains on SIGINT/SIGTERM, then re-raises the signal; that is a normal stop
    # for a server, so it ends with status 0 rather than "interrupted".
    previous = signal.signal(signal.SIGTERM, _sigterm_to_keyboard_interrupt)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        sock.close()
    return 0


def _sigterm_to_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt
