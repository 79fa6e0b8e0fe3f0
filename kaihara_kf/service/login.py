"""The browser's way in when the server has tokens: a login page and its session cookie.

A browser cannot be made to send ``Authorization: Bearer`` from a plain link or form,
so the upload page, ``/docs`` and ``/redoc`` answer a browser without a session with a
small login form (status 401, no JavaScript needed). Posting a token there sets the
session cookie (see :mod:`.auth`): ``HttpOnly`` (no script reads it), ``SameSite=Strict``
(no other site's page makes the browser send it), ``Secure`` over HTTPS, ``Path`` the
service's prefix. Against cross-site request forgery, a request authenticated by the
cookie that changes something (any method but GET/HEAD) must also come from this
site: ``Sec-Fetch-Site`` same-origin, or an ``Origin``/``Referer`` naming this host.
"""

from __future__ import annotations

from html import escape
from urllib.parse import parse_qs, urlsplit

__all__ = ["COOKIE", "login_page", "parse_login_form", "safe_next", "session_header", "same_site"]

COOKIE = "kaihara_kf_session"
MAX_FORM_BYTES = 8192

_STYLE = ("body{font:15px/1.45 system-ui,sans-serif;margin:3rem auto;max-width:28rem;padding:0 1rem;color:#222}"
          "h1{font-size:1.4rem} label{display:block;font-weight:600;margin:.6rem 0 .3rem}"
          "input{width:100%;font-size:1rem;padding:.3rem;box-sizing:border-box} button{margin-top:.8rem;font-size:1rem;"
          "padding:.4rem 1.2rem} .error{background:#fde8e8;border:1px solid #d33;padding:.6rem .8rem;"
          "border-radius:.3rem} small{color:#666}")


def login_page(root_path: str, next_path: str, error: str = "", request_id: str = "") -> str:
    """The login form; it posts the token to ``{root}/login`` and comes back to ``next_path``."""
    notice = (f'<p class="error" role="alert">{escape(error)} <small>(request {escape(request_id)})</small></p>'
              if error else "")
    return ('<!doctype html><html lang="en"><head><meta charset="utf-8">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f'<title>kaihara-kf: log in</title><style>{_STYLE}</style></head><body>'
            f'<h1>kaihara-kf</h1>{notice}<p>This server needs an access token. Programs send it as '
            '<code>Authorization: Bearer &lt;token&gt;</code>; a browser logs in once here.</p>'
            f'<form class="login" method="post" action="{escape(root_path)}/login">'
            '<label for="token">Access token</label>'
            '<input id="token" name="token" type="password" autocomplete="current-password" required autofocus>'
            f'<input type="hidden" name="next" value="{escape(next_path)}">'
            '<button type="submit">Log in</button></form>'
            '<p><small>The session lasts 12 hours, until the token is revoked, or until the server restarts.'
            '</small></p></body></html>')


def safe_next(value: str | None) -> str:
    """A local path to return to after logging in (never another site: ``//x`` is one)."""
    if not value or not value.startswith("/") or value.startswith(("//", "/\\")) or len(value) > 2000:
        return "/"
    if any(not ch.isprintable() or ch.isspace() for ch in value):
        return "/"
    return value


def parse_login_form(body: bytes) -> tuple[str, str]:
    """(token, next) from an ``application/x-www-form-urlencoded`` body."""
    fields = parse_qs(body.decode("utf-8", "replace"), keep_blank_values=True, max_num_fields=8)
    return (fields.get("token") or [""])[0].strip(), (fields.get("next") or ["/"])[0]


def session_header(value: str, root_path: str, secure: bool, max_age: int) -> tuple[bytes, bytes]:
    attrs = [f"{COOKIE}={value}", f"Path={root_path or ''}/", f"Max-Age={max_age}", "HttpOnly", "SameSite=Strict"]
    if secure:
        attrs.append("Secure")
    return b"set-cookie", "; ".join(attrs).encode("latin-1")


def cookie_value(headers) -> str | None:
    for name, value in headers:
        if name != b"cookie":
            continue
        for part in value.decode("latin-1").split(";"):
            key, _, val = part.strip().partition("=")
            if key == COOKIE and val:
                return val
    return None


def same_site(headers: dict[bytes, str], host: str | None) -> bool:
    """Whether a browser request comes from a page of this site (see the module doc)."""
    fetch_site = headers.get(b"sec-fetch-site")
    if fetch_site is not None:
        return fetch_site in ("same-origin", "none")
    for name in (b"origin", b"referer"):
        value = headers.get(name)
        if value:
            return value != "null" and host is not None and urlsplit(value).netloc.lower() == host.lower()
    return False
