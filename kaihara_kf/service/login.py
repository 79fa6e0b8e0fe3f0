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

from urllib.parse import parse_qs, urlsplit

from .. import templates

__all__ = ["COOKIE", "login_page", "parse_login_form", "safe_next", "session_header", "same_site"]

COOKIE = "kaihara_kf_session"
MAX_FORM_BYTES = 8192

def login_page(root_path: str, next_path: str, error: str = "", request_id: str = "") -> str:
    """The login form; it posts the token to ``{root}/login`` and comes back to ``next_path``."""
    return templates.render("service/login.html", root_path=root_path, next_path=next_path, error=error,
                            request_id=request_id)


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
