"""The outermost ASGI layer: request ids, the client's address, the access log, metrics,
the in-flight limit, and telling the connection guards when a request is with the app.

Pure ASGI (no Starlette base class), so it sees every answer, the framework's own
404/405 and 500 included, and adds ``X-Request-ID`` to each.
"""

from __future__ import annotations

import json
import logging
import re
import time
import uuid
from contextvars import ContextVar
from typing import Any

__all__ = ["RequestContext", "request_id_var", "ACCESS_LOGGER"]

ACCESS_LOGGER = "kaihara_kf.access"
#: Ids a client or proxy may hand in: short, and nothing that could break a log line.
_SANE_ID = re.compile(r"[A-Za-z0-9._:@+=-]{1,128}")
#: Operators' probes answer even when the server is saturated.
_EXEMPT = {"/healthz", "/metrics"}

request_id_var: ContextVar[str] = ContextVar("kaihara_kf_request_id", default="-")


def _incoming_id(scope) -> str | None:
    for name, value in scope.get("headers", ()):
        if name == b"x-request-id":
            text = value.decode("latin-1").strip()
            return text if _SANE_ID.fullmatch(text) else None
    return None


class RequestContext:
    """Wraps the app: ``X-Request-ID`` in, out and in the log; metrics; the concurrency cap."""

    def __init__(self, app, *, metrics, max_concurrency: int, log_format: str = "text",
                 path_headers: dict | None = None, trusted_proxies=None):
        from .limits import TrustedProxies

        self.app, self.metrics, self.max_concurrency = app, metrics, max_concurrency
        #: who may speak for a client in X-Forwarded-For/-Proto/-Host (see .limits)
        self.trusted = trusted_proxies if trusted_proxies is not None else TrustedProxies()
        #: the server's connection guards (.connections.ConnectionGuard), set by serve()
        self.connections: Any = None
        #: the app's state and the FastAPI app itself (set by create_app)
        self.state: Any = None
        self.fastapi: Any = None
        #: path -> extra response headers (the docs pages' Content-Security-Policy)
        self.path_headers = {p: [(k.lower().encode(), v.encode()) for k, v in h.items()]
                             for p, h in (path_headers or {}).items()}
        self.log_format = log_format
        self.in_flight = 0
        self.log = logging.getLogger(ACCESS_LOGGER)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        rid = _incoming_id(scope) or uuid.uuid4().hex
        path = scope["path"]
        root = scope.get("root_path") or ""
        if root and path.startswith(root):  # uvicorn puts --root-path in front of the path
            path = path[len(root):] or "/"
        state = scope.setdefault("state", {})
        state.update(request_id=rid, path=path, token=None, client_address=self.trusted.client_address(scope),
                     forwarded_proto=self.trusted.forwarded(scope, b"proto"),
                     forwarded_host=self.trusted.forwarded(scope, b"host"))
        connection = self.connections.begin(scope.get("client")) if self.connections is not None else None
        rid_token = request_id_var.set(rid)
        t0 = time.perf_counter()
        answer = {"status": 500, "bytes": 0}
        extra = [(b"x-request-id", rid.encode()), *self.path_headers.get(path, ())]

        async def send_with_id(message):
            if message["type"] == "http.response.start":
                answer["status"] = message["status"]
                message = dict(message, headers=[*message.get("headers", []), *extra])
            elif message["type"] == "http.response.body":
                answer["bytes"] += len(message.get("body", b""))
            await send(message)

        exempt = path in _EXEMPT
        try:
            if not exempt and self.in_flight >= self.max_concurrency:
                await _json_answer(send_with_id, 503, {
                    "error": "busy", "request_id": rid,
                    "detail": f"the server has {self.in_flight} requests in flight, its limit; retry later"},
                    [(b"retry-after", b"5")])
                return
            self.in_flight += not exempt
            try:
                await self.app(scope, receive, send_with_id)
            finally:
                self.in_flight -= not exempt
        finally:
            if connection is not None:
                connection.done()
            seconds = time.perf_counter() - t0
            route = scope.get("route")
            endpoint = getattr(route, "path", None) or "other"
            self.metrics.observe_request(endpoint, answer["status"], seconds, state.get("token"))
            self._access(scope, rid, answer, seconds)
            request_id_var.reset(rid_token)

    def _access(self, scope, rid: str, answer: dict, seconds: float) -> None:
        if not self.log.isEnabledFor(logging.INFO):
            return
        client = scope.get("client")
        who = f"{client[0]}:{client[1]}" if client else "-"
        state = scope["state"]
        if client and state["client_address"] != str(client[0]):  # a trusted proxy's client
            who = state["client_address"]
        name = state.get("token")  # the token's name, never the token
        # Printable only: a %0A in the path must not forge a second log line.
        path = "".join(ch if ch.isprintable() else "?" for ch in scope.get("path", "")[:200])
        if self.log_format == "json":
            line = json.dumps({
                "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + "Z", "request_id": rid,
                "client": who, "token": name, "method": scope.get("method"), "path": path,
                "http_version": scope.get("http_version"), "status": answer["status"],
                "bytes": answer["bytes"], "duration_ms": round(seconds * 1000, 3)}, ensure_ascii=True)
        else:
            line = (f'{who} - "{scope.get("method")} {path} HTTP/{scope.get("http_version")}" '
                    f'{answer["status"]} {answer["bytes"]}B {seconds * 1000:.1f}ms id={rid}'
                    + (f" token={name}" if name else ""))
        self.log.info(line)


async def _json_answer(send, status: int, body: dict, headers=()) -> None:
    data = json.dumps(body).encode()
    await send({"type": "http.response.start", "status": status, "headers": [
        (b"content-type", b"application/json"), (b"content-length", str(len(data)).encode()), *headers]})
    await send({"type": "http.response.body", "body": data})
