"""Bearer tokens: the tokens file, constant-time matching, browser sessions.

The tokens file has one named token per line (``#`` starts a comment)::

    ci:        3q2-Nl0QwVh1vJ8h2vZ0yJmTtB6dQ2Pp0cS1s3k4m5E
    archive:   sha256:9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08

A plain token is at least 16 characters with no white space; ``sha256:`` and 64 hex
digits is the SHA-256 of the token, so the file need not hold the secret itself. Both
are kept as digests: a presented token is hashed once and compared with
:func:`hmac.compare_digest` against every entry (no early exit), so the time taken
depends neither on the secrets' lengths nor on which entry matched. Names (never
tokens) appear in logs and metrics.

A browser logs in once (``/login``) and gets a session cookie
``name.expiry.signature``: an HMAC, under a key made at start-up, of the name, the
expiry and the token's digest. The cookie never holds the token, and it stops working
when the name leaves the file or its token changes (SIGHUP), or the server restarts.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import secrets
import sys
import time
from dataclasses import dataclass

from ..errors import KaiharaError, UsageError

__all__ = ["Tokens", "TokenStore", "parse_tokens", "load_tokens", "MIN_TOKEN_CHARS"]

MIN_TOKEN_CHARS = 16
#: Largest tokens file read: the "tokens" row of kaihara_kf.io.FILE_KINDS.
MAX_TOKENS_FILE_BYTES = 1 << 20
SESSION_S = 12 * 3600
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
_HASHED = re.compile(r"sha256:([0-9A-Fa-f]{64})")
_TOKEN = re.compile(r"[\x21-\x7e]+")  # printable ASCII, no white space: it travels in a header


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8", "surrogateescape")).digest()


@dataclass(frozen=True)
class Tokens:
    """Named token digests, as read from one version of the tokens file.

    entries : ((name, sha256 digest of the token), ...)
    """

    entries: tuple[tuple[str, bytes], ...]

    def match(self, presented: str, *, among=None) -> str | None:
        """The name whose token ``presented`` is (only names in ``among``, if given), or None."""
        digest = _digest(presented)
        found = None
        for name, stored in self.entries:
            hit = hmac.compare_digest(digest, stored)
            if hit and found is None and (among is None or name in among):
                found = name
        return found

    def digest_of(self, name: str) -> bytes | None:
        return next((d for n, d in self.entries if n == name), None)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.entries)


def _error(where: str, line: int | None, detail: str) -> UsageError:
    at = f"{where}:{line}" if line is not None else where
    return UsageError(f"tokens file {at}: {detail}", option="tokens")


def parse_tokens(text: str, where: str = "<tokens>") -> Tokens:
    """:class:`Tokens` from the file's text; a bad line is a UsageError naming it."""
    entries: list[tuple[str, bytes]] = []
    seen: dict[str, int] = {}
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, value = line.partition(":")
        name, value = name.strip(), value.strip()
        if not sep or not name:
            raise _error(where, number, "expected 'name: token' (or 'name: sha256:<64 hex digits>')")
        if not _NAME.fullmatch(name):
            raise _error(where, number, f"the name '{name[:40]}' is not 1-64 of A-Z a-z 0-9 . _ - "
                                        "(starting with a letter or digit)")
        if name in seen:
            raise _error(where, number, f"the name '{name}' is already on line {seen[name]}")
        hashed = _HASHED.fullmatch(value)
        if hashed:
            digest = bytes.fromhex(hashed.group(1))
        elif value.lower().startswith("sha256:"):
            raise _error(where, number, f"the hash of '{name}' is not 64 hex digits after 'sha256:'")
        elif not _TOKEN.fullmatch(value):
            raise _error(where, number, f"the token of '{name}' is empty or holds white space or non-ASCII")
        elif len(value) < MIN_TOKEN_CHARS:
            raise _error(where, number, f"the token of '{name}' is {len(value)} characters; use at least "
                                        f"{MIN_TOKEN_CHARS} (a random one: python -c \"import secrets; "
                                        "print(secrets.token_urlsafe(32))\")")
        else:
            digest = _digest(value)
        twin = next((n for n, d in entries if d == digest), None)
        if twin is not None:
            raise _error(where, number, f"'{name}' has the same token as '{twin}'; give each client its own")
        seen[name] = number
        entries.append((name, digest))
    if not entries:
        raise _error(where, None, "no tokens in it (one 'name: token' per line)")
    return Tokens(tuple(entries))


def load_tokens(path) -> Tokens:
    """Read and parse the tokens file at ``path`` (bounded, regular files only)."""
    from ..io._text import PathError, decode_line, read_bounded, strip_bom

    where = str(path)
    try:
        data = read_bounded(path, "tokens", error=lambda p, line, detail, option=None: _error(where, line, detail))
    except PathError as exc:  # missing, a FIFO, a device, a folder: said as such
        raise UsageError(f"tokens file {exc}", option="tokens") from None
    except KaiharaError as exc:  # over the size limit
        raise _error(where, None, exc.detail if hasattr(exc, "detail") else str(exc)) from None
    return parse_tokens(decode_line(strip_bom(data)), where)


def readable_by_others(path) -> bool:
    try:
        return bool(os.stat(path).st_mode & 0o077)
    except OSError:
        return False


class TokenStore:
    """The tokens in use, re-read on demand; the session key of this process.

    metrics_name : the entry that alone opens ``/metrics`` (and opens nothing else), or None.
    """

    def __init__(self, path, metrics_name: str | None = None):
        self.path = str(path)
        self.metrics_name = metrics_name
        self._key = secrets.token_bytes(32)
        self.tokens = self._load()
        if readable_by_others(self.path):
            print(f"kaihara-kf: warning: tokens file {self.path} can be read by other users; "
                  "make it readable by the service's user only (mode 600)", file=sys.stderr)

    def _load(self) -> Tokens:
        tokens = load_tokens(self.path)
        if self.metrics_name is not None and tokens.digest_of(self.metrics_name) is None:
            raise UsageError(f"tokens file {self.path}: no entry named '{self.metrics_name}' (the metrics token)",
                             option="metrics_token")
        return tokens

    def reload(self) -> str:
        """Re-read the file; on any error keep the tokens in use. Returns a line to log."""
        try:
            new = self._load()
        except KaiharaError as exc:
            return f"kaihara-kf: warning: {exc}; keeping the {len(self.tokens.entries)} tokens in use"
        old = set(self.tokens.names)
        self.tokens = new  # one assignment: a request in flight sees the old or the new set whole
        added, removed = sorted(set(new.names) - old), sorted(old - set(new.names))
        change = "; ".join(part for part in (f"added {', '.join(added)}" if added else "",
                                             f"removed {', '.join(removed)}" if removed else "") if part)
        return f"kaihara-kf: tokens file re-read: {len(new.entries)} tokens" + (f" ({change})" if change else "")

    # --- matching ---------------------------------------------------------------------

    def api_names(self) -> set[str]:
        return {n for n in self.tokens.names if n != self.metrics_name}

    def match_api(self, presented: str) -> str | None:
        return self.tokens.match(presented, among=self.api_names())

    def match_metrics(self, presented: str) -> str | None:
        return self.tokens.match(presented, among={self.metrics_name})

    # --- browser sessions -------------------------------------------------------------

    def _signature(self, name: str, expiry: int, digest: bytes) -> str:
        return hmac.new(self._key, f"{name}.{expiry}".encode() + digest, hashlib.sha256).hexdigest()

    def session_cookie(self, name: str, now: float | None = None) -> str:
        expiry = int(now if now is not None else time.time()) + SESSION_S
        return f"{name}.{expiry}.{self._signature(name, expiry, self.tokens.digest_of(name) or b'')}"

    def session_name(self, value: str, now: float | None = None) -> str | None:
        """The token name a session cookie stands for, if it is still good."""
        head, _, signature = value.rpartition(".")
        name, _, expiry_text = head.rpartition(".")
        if not expiry_text.isdigit() or name not in self.api_names():
            return None
        expiry = int(expiry_text)
        if expiry < (now if now is not None else time.time()):
            return None
        digest = self.tokens.digest_of(name)
        if digest is None or not hmac.compare_digest(signature, self._signature(name, expiry, digest)):
            return None
        return name
