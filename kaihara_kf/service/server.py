"""Running the app: the listening socket, TLS, uvicorn, logs, signals (SIGHUP: tokens) and draining."""

from __future__ import annotations

import logging
import signal
import socket
import sys
from dataclasses import replace

from .config import LOG_FORMATS, ServiceConfig

__all__ = ["bind_socket", "serve", "check_tls", "exposure_warnings"]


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


def exposure_warnings(host: str, port: int, cfg: ServiceConfig) -> list[str]:
    """What to tell an operator who binds beyond this machine (nothing on loopback)."""
    if _is_loopback(host):
        return []
    where = f"listening on {host}:{port}, beyond this machine"
    if not cfg.tokens_file:
        return [f"kaihara-kf: warning: {where}, with no tokens file: anyone who can reach the port can use "
                "the service (give it a tokens file, or put it behind a proxy that authenticates)"]
    if not cfg.certfile:
        return [f"kaihara-kf: warning: {where}, without TLS: tokens cross the network in clear text unless a "
                "proxy in front of the service terminates TLS"]
    return []


#: TLS 1.2 suites offered (TLS 1.3's are OpenSSL's): forward-secret AEAD only, as in
#: Mozilla's "intermediate" profile. TLS 1.0/1.1 are off (Python's default minimum).
TLS12_CIPHERS = "ECDHE+AESGCM:ECDHE+CHACHA20:DHE+AESGCM:DHE+CHACHA20:!aNULL:!eNULL"


class _KeyNeedsPassword(Exception):
    pass


def _no_password():
    raise _KeyNeedsPassword  # OpenSSL would otherwise prompt on the terminal


def check_tls(cfg: ServiceConfig) -> None:
    """Load the certificate and key once, so a bad pair is one line before the server starts."""
    import ssl

    from ..errors import UsageError

    if cfg.keyfile and not cfg.certfile:
        raise UsageError("a key file goes with a certificate file: give the certificate too", option="certfile")
    if not cfg.certfile:
        return
    names = cfg.certfile + (f" / {cfg.keyfile}" if cfg.keyfile else "")
    try:
        ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER).load_cert_chain(cfg.certfile, cfg.keyfile, password=_no_password)
    except _KeyNeedsPassword:
        raise UsageError(f"TLS key {cfg.keyfile or cfg.certfile} is encrypted; give an unencrypted key "
                         "(readable by the service's user only)", option="keyfile") from None
    except ssl.SSLError as exc:
        raise UsageError(f"TLS certificate/key {names}: {exc.reason or exc} (PEM files: the certificate chain, "
                         "and its private key)", option="certfile") from None
    except OSError as exc:
        raise UsageError(f"TLS certificate/key {names}: {exc.strerror or exc}", option="certfile") from None


def serve(host: str = "127.0.0.1", port: int = 8000, config: ServiceConfig | None = None, *,
          sock: socket.socket | None = None, log_level: str = "info", root_path: str = "", **overrides) -> int:
    """Run the service until SIGTERM/SIGINT, then drain: returns 0.

    On the signal the socket stops accepting, idle connections are closed, requests in
    flight get ``grace_s`` to finish (then are cancelled), the workers stop. SIGHUP
    re-reads the tokens file (when there is one) without dropping a request.

    Runs uvicorn through its public API only (``Config``, ``Server.serve``), on an event
    loop whose servers guard each connection (:mod:`.connections`).
    """
    import asyncio

    from ..errors import UsageError

    try:
        import uvicorn
    except ImportError:
        raise UsageError("the service needs its extra: pip install 'kaihara_kf[service]'") from None
    cfg = replace(config or ServiceConfig(), **overrides)
    if cfg.log_format not in LOG_FORMATS:
        raise UsageError(f"log format '{cfg.log_format}': use one of {', '.join(LOG_FORMATS)}", option="log_format")
    check_tls(cfg)
    from .app import create_app
    from .connections import ConnectionGuard

    app = create_app(cfg)  # reads the tokens file: a bad one stops here, before the port is taken
    if sock is None:
        sock = bind_socket(host, port)
    for line in exposure_warnings(host, port, cfg):
        print(line, file=sys.stderr)
    guard = ConnectionGuard(cfg.header_timeout_s, _connection_cap(cfg))
    app.connections = guard
    app.state.service.metrics.connections_closed = guard.closed
    _configure_access_log(cfg.log_format, log_level)
    server = uvicorn.Server(uvicorn.Config(
        app, log_level=log_level, root_path=root_path, http="h11", ws="none",
        access_log=False,  # ours carries the request id and the token name (middleware.RequestContext)
        # The client address is the socket's peer (the connection guards match requests by
        # it); X-Forwarded-* from trusted proxies are read by the middleware instead.
        proxy_headers=False,
        timeout_keep_alive=max(1, round(cfg.keep_alive_s)),
        timeout_graceful_shutdown=max(1, round(cfg.grace_s)),
        h11_max_incomplete_event_size=64 * 1024,
        ssl_certfile=cfg.certfile, ssl_keyfile=cfg.keyfile,
        # uvicorn's default ("TLSv1") also offers TLS 1.2 suites with CBC and SHA-1 MACs.
        ssl_ciphers=TLS12_CIPHERS,
    ))
    # uvicorn drains on SIGINT/SIGTERM, then re-raises the signal; that is a normal stop
    # for a server, so it ends with status 0 rather than "interrupted".
    previous = signal.signal(signal.SIGTERM, _sigterm_to_keyboard_interrupt)
    try:
        with asyncio.Runner(loop_factory=guard.new_loop) as runner:
            runner.run(_run(server, sock, app.state.service.tokens))
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        sock.close()
    return 0


async def _run(server, sock: socket.socket, tokens) -> None:
    import asyncio

    loop = asyncio.get_running_loop()
    if tokens is not None:
        # In the loop, between requests: the new set replaces the old in one assignment.
        loop.add_signal_handler(signal.SIGHUP, lambda: print(tokens.reload(), file=sys.stderr, flush=True))
    try:
        await server.serve(sockets=[sock])
    finally:
        if tokens is not None:
            loop.remove_signal_handler(signal.SIGHUP)


def _sigterm_to_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt
