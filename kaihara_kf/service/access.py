"""Who may use the service, and how much: an ASGI layer in front of the FastAPI app.

Inside :class:`.middleware.RequestContext` (so every answer here carries the request id,
is logged and counted), outside FastAPI (so nothing of the app runs for a stranger).

* **Tokens** (when the server has a tokens file, :mod:`.auth`): every route needs
  ``Authorization: Bearer <token>`` or a browser session (:mod:`.login`), except
  ``/healthz`` (always open) and ``/metrics`` (open, or only the metrics token when
  one is named). Missing or wrong: 401 JSON with ``WWW-Authenticate: Bearer``; a
  browser asking for a page gets the login form (also 401). Unknown paths are 401 too,
  so a stranger learns nothing of the routes.
* **Per-client limits** (:mod:`.limits`): ``rate`` requests per second (``/healthz`` and
  ``/metrics`` exempt) and ``per_client`` jobs in flight (the upload routes); over
  either, 429 JSON with ``Retry-After``. A client is its token's name, or its address
  when there are no tokens (and for requests whose token failed).

The token name goes to ``scope["state"]["token"]`` for the access log and metrics.
"""

from __future__ import annotations

import json
import math

from .login import (MAX_FORM_BYTES, cookie_value, login_page, parse_login_form, safe_next, same_site,
                    session_header)

__all__ = ["AccessControl", "JOB_ROUTES", "build_access"]

#: (method, path) pairs that start a render job.
JOB_ROUTES = {("POST", "/v1/summaries"), ("POST", "/v1/keyframes"), ("POST", "/")}
_SAFE_METHODS = ("GET", "HEAD", "OPTIONS")
_REALM = 'Bearer realm="kaihara-kf"'


async def _answer(send, status: int, body: bytes, ctype: bytes, headers=()) -> None:
    await send({"type": "http.response.start", "status": status, "headers": [
        (b"content-type", ctype), (b"content-length", str(len(body)).encode()), *headers]})
    await send({"type": "http.response.body", "body": body})


async def _json(send, scope, status: int, error: str, detail: str, headers=()) -> None:
    body = json.dumps({"error": error, "detail": detail, "request_id": scope["state"].get("request_id", "-")})
    await _answer(send, status, body.encode(), b"application/json", headers)


def _headers(scope) -> dict[bytes, str]:
    return {k: v.decode("latin-1") for k, v in scope.get("headers", ())}


def _bearer(headers: dict[bytes, str]) -> tuple[str | None, bool]:
    """(the token, whether an Authorization header was there at all)."""
    value = headers.get(b"authorization")
    if value is None:
        return None, False
    scheme, _, token = value.strip().partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        return None, True
    return token.strip()[:4096], True


class AccessControl:
    """The access layer; ``store`` (:class:`.auth.TokenStore`), ``rate`` and ``jobs`` may each be None."""

    def __init__(self, app, *, store=None, rate=None, jobs=None, metrics=None):
        self.app, self.store, self.rate, self.jobs, self.metrics = app, store, rate, jobs, metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        state = scope.setdefault("state", {})
        path = state.get("path", scope["path"])
        method = scope["method"]
        if path == "/healthz":
            return await self.app(scope, receive, send)
        headers = _headers(scope)
        if self.store is not None and path in ("/login", "/logout"):
            return await self._login(scope, receive, send, path, headers)
        name, failure = self._authenticate(scope, path, method, headers)
        state["token"] = name
        client = f"token:{name}" if name else f"address:{state.get('client_address', '-')}"
        if self.rate is not None and path != "/metrics":
            wait = self.rate.take(client)
            if wait:
                return await self._refuse(scope, send, name, 429, "rate_limited",
                                          f"more than {self.rate.rate:g} requests per second from this client "
                                          f"(bursts of {self.rate.burst:g}); slow down",
                                          [(b"retry-after", str(max(1, math.ceil(wait))).encode())])
        if failure is not None:
            return await self._unauthorized(scope, send, path, method, headers, *failure)
        if self.jobs is None or (method, path) not in JOB_ROUTES:
            return await self.app(scope, receive, send)
        if not self.jobs.acquire(client):
            return await self._refuse(scope, send, name, 429, "too_many_jobs",
                                      f"this client has {self.jobs.per_client} jobs in flight, its limit; "
                                      "send the next when one is answered", [(b"retry-after", b"1")])
        try:
            await self.app(scope, receive, send)
        finally:
            self.jobs.release(client)

    # --- authentication ---------------------------------------------------------------

    def _authenticate(self, scope, path: str, method: str, headers) -> tuple[str | None, tuple | None]:
        """(token name or None, None) when the request may go on, else (None, (error, detail, hint))."""
        store = self.store
        if store is None:
            return None, None
        token, had_header = _bearer(headers)
        if path == "/metrics" and store.metrics_name is None:
            return None, None
        if path == "/metrics":
            name = store.match_metrics(token) if token else None
            if name:
                return name, None
            return None, ("unauthorized", "this endpoint needs the metrics token as 'Authorization: Bearer <token>'",
                          'error="invalid_token"' if had_header else "")
        if token is not None:
            name = store.match_api(token)
            if name:
                return name, None
            return None, ("unauthorized", "the token was not accepted (unknown, revoked or mistyped)",
                          'error="invalid_token"')
        if had_header:
            return None, ("unauthorized", "the Authorization header is not 'Bearer <token>'", 'error="invalid_request"')
        session = cookie_value(scope.get("headers", ()))
        name = store.session_name(session) if session else None
        if name is None:
            detail = ("the session has ended (logged out, expired, token revoked or server restarted); log in again"
                      if session else "this server needs a token: send 'Authorization: Bearer <token>'")
            return None, ("unauthorized", detail, "")
        if method not in _SAFE_METHODS and not same_site(headers, self._host(scope, headers)):
            return None, ("cross_site", "a request with the session cookie must come from this site's own pages", "")
        return name, None

    def _host(self, scope, headers) -> str | None:
        return scope["state"].get("forwarded_host") or headers.get(b"host")

    async def _unauthorized(self, scope, send, path, method, headers, error, detail, hint) -> None:
        if self.metrics is not None:
            self.metrics.refused(error, "-")
        if error == "cross_site":
            return await _json(send, scope, 403, error, detail)
        challenge = [(b"www-authenticate", (f"{_REALM}, {hint}" if hint else _REALM).encode())]
        # A browser (it asks for HTML) gets the form, also when it posts the upload page
        # after its session ended; programs get JSON.
        wants_page = (method in ("GET", "HEAD", "POST") and "text/html" in headers.get(b"accept", "")
                      and path != "/metrics")
        if wants_page:
            query = scope.get("query_string", b"").decode("latin-1")
            page = login_page(scope.get("root_path", ""), safe_next(path + (f"?{query}" if query else "")))
            return await self._page(send, 401, page, challenge)
        await _json(send, scope, 401, error, detail, challenge)

    async def _refuse(self, scope, send, name, status, error, detail, headers) -> None:
        if self.metrics is not None:
            self.metrics.refused(error, name or "-")
        await _json(send, scope, status, error, detail, headers)

    async def _page(self, send, status: int, html: str, headers=()) -> None:
        from .pages import PAGE_CSP

        await _answer(send, status, html.encode(), b"text/html; charset=utf-8", [
            (b"content-security-policy", PAGE_CSP.encode()), (b"x-content-type-options", b"nosniff"),
            (b"cache-control", b"no-store"), *headers])

    # --- /login and /logout -------------------------------------------------------------

    async def _login(self, scope, receive, send, path, headers) -> None:
        state, method, root = scope["state"], scope["method"], scope.get("root_path", "")
        if method in ("GET", "HEAD") and path == "/login":
            query = parse_login_form(scope.get("query_string", b""))[1]
            return await self._page(send, 200, login_page(root, safe_next(query)))
        if method not in ("GET", "HEAD", "POST"):
            return await _json(send, scope, 405, "method_not_allowed", "use GET or POST", [(b"allow", b"GET, POST")])
        secure = (state.get("forwarded_proto") or scope.get("scheme")) == "https"
        if path == "/logout":
            return await _answer(send, 303, b"", b"text/plain", [
                (b"location", f"{root}/login".encode()), session_header("", root, secure, 0)])
        if self.rate is not None:
            wait = self.rate.take(f"address:{state.get('client_address', '-')}")
            if wait:
                return await self._refuse(scope, send, None, 429, "rate_limited", "too many login attempts; wait",
                                          [(b"retry-after", str(max(1, math.ceil(wait))).encode())])
        if not same_site(headers, self._host(scope, headers)):
            return await _json(send, scope, 403, "cross_site", "log in from this site's own login page")
        body = await _read_body(receive, MAX_FORM_BYTES)
        if body is None:
            return await _json(send, scope, 413, "upload_too_large", "the login form is larger than it can be")
        token, next_path = parse_login_form(body)
        next_path = safe_next(next_path)
        name = self.store.match_api(token) if token else None
        if name is None:
            if self.metrics is not None:
                self.metrics.refused("unauthorized", "-")
            page = login_page(root, next_path, "That token was not accepted.", state.get("request_id", "-"))
            return await self._page(send, 401, page, [(b"www-authenticate", _REALM.encode())])
        state["token"] = name
        cookie = self.store.session_cookie(name)
        from .auth import SESSION_S

        await _answer(send, 303, b"", b"text/plain", [
            (b"location", f"{root}{next_path}".encode("latin-1")), session_header(cookie, root, secure, SESSION_S),
            (b"cache-control", b"no-store")])


async def _read_body(receive, limit: int) -> bytes | None:
    """The request body, or None past ``limit`` bytes."""
    body = b""
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            return body
        body += message.get("body", b"")
        if len(body) > limit:
            return None
        if not message.get("more_body", False):
            return body



def build_access(cfg, metrics=None):
    """(TokenStore or None, RateLimiter or None, JobLimiter or None, TrustedProxies) for a
    config; bad values are a UsageError naming the option."""
    from ..errors import UsageError
    from .auth import TokenStore
    from .limits import JobLimiter, RateLimiter, TrustedProxies

    try:
        trusted = TrustedProxies(cfg.trusted_proxies)
    except ValueError as exc:
        raise UsageError(f"trusted proxies: {exc}; give IP addresses or networks (a.b.c.d/n)",
                         option="trusted_proxies") from None

    if cfg.metrics_token is not None and not cfg.tokens_file:
        raise UsageError("a metrics token is a name in the tokens file: give the tokens file too", option="tokens")
    if cfg.rate is not None and not (0 < cfg.rate < math.inf):
        raise UsageError(f"rate: must be a positive number of requests per second, got {cfg.rate}", option="rate")
    if cfg.burst is not None and (cfg.rate is None or cfg.burst < 1):
        raise UsageError("burst: must be at least 1, and goes with a rate", option="burst")
    if cfg.per_client is not None and cfg.per_client < 1:
        raise UsageError(f"per-client jobs: must be at least 1, got {cfg.per_client}", option="per_client")
    store = TokenStore(cfg.tokens_file, cfg.metrics_token) if cfg.tokens_file else None
    rate = RateLimiter(cfg.rate, cfg.burst) if cfg.rate is not None else None
    jobs = JobLimiter(cfg.per_client) if cfg.per_client is not None else None
    return store, rate, jobs, trusted
