"""SRC and OUT as URLs of object storage (``s3://bucket/prefix``, ``gs://...``) through fsspec.

A plain path, or a ``file://`` URL, is a local folder and keeps every local rule
(:mod:`.discover`, :mod:`.outputs`); anything else with ``scheme://`` is a
:class:`Location`: a protocol, a root (``bucket/prefix``) and the fsspec storage
options, picklable, so a worker reads clips from and writes outputs to the store
itself. fsspec and the protocol's own package (``s3fs`` for ``s3://``: the
``s3`` extra) are imported only when a URL is given; a missing one is one line
saying what to install.

Credentials come from where the protocol's library looks (``AWS_ENDPOINT_URL``,
``AWS_ACCESS_KEY_ID``, ``~/.aws/config`` and ``credentials``, an instance role;
fsspec's own ``FSSPEC_S3_*`` variables and config files) and from the storage
options a caller gives. They are never shown: a :class:`Location`'s repr and
str name only the URL, a URL with credentials in it is refused, and every message
made from a storage library's error passes :func:`redact` (the options' values and
the secret variables of the environment replaced by ``***``).

What object storage lacks, and what stands in for it, is in :mod:`.objects`.
"""

from __future__ import annotations

import json
import os
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import OutputError, UsageError

__all__ = ["Location", "is_url", "parse_location", "parse_storage_options", "redact", "object_tag",
           "StorageUnreadable", "SECRET_ENV"]

_URL = re.compile(r"^(?P<protocol>[A-Za-z][A-Za-z0-9+.-]*)://(?P<rest>.*)$", re.S)
#: Environment variables whose values are secrets: never in a message, log or output.
SECRET_ENV = ("AWS_SECRET_ACCESS_KEY", "AWS_SESSION_TOKEN", "AWS_SECURITY_TOKEN", "AZURE_STORAGE_KEY",
              "AZURE_STORAGE_SAS_TOKEN", "AZURE_STORAGE_CONNECTION_STRING", "AZURE_CLIENT_SECRET")
#: Package to install per protocol, for the message when fsspec cannot load one.
_PACKAGES = {"s3": "s3fs", "s3a": "s3fs", "gs": "gcsfs", "gcs": "gcsfs", "az": "adlfs", "abfs": "adlfs",
             "abfss": "adlfs"}


class StorageUnreadable(Exception):
    """An object that cannot be read (one line naming it); :class:`.discover.Unreadable`'s twin."""


def is_url(text) -> bool:
    """Whether ``text`` is ``scheme://...`` (a ``file://`` URL counts; a plain path does not)."""
    return isinstance(text, str) and _URL.match(text) is not None


def parse_location(text, storage_options: dict | None = None) -> Path | "Location":
    """A local folder (a plain path or ``file://``) as a :class:`Path`, else a :class:`Location`.

    Raises :class:`UsageError` (exit 2) for a URL fsspec cannot open here: the
    missing package named, credentials in the URL, no bucket.
    """
    if isinstance(text, os.PathLike) or not is_url(text):
        return Path(text)
    m = _URL.match(text)
    assert m is not None  # is_url matched the same pattern
    protocol, rest = m.group("protocol").lower(), m.group("rest")
    if protocol == "file":
        from urllib.parse import unquote, urlsplit

        parts = urlsplit(text)
        if parts.netloc not in ("", "localhost"):
            raise UsageError(f"{text}: a file:// URL names a local path (file:///path); "
                             f"for another machine's files use object storage")
        return Path(unquote(parts.path))
    netloc = rest.split("/", 1)[0]
    if "@" in netloc:  # s3://KEY:SECRET@bucket: the secret would land in every message
        raise UsageError(f"{protocol}://...: credentials in the URL are not accepted; give them in the "
                         f"environment, the store's config files or the storage options")
    fs_class = _filesystem_class(protocol, text)
    root = fs_class._strip_protocol(text).rstrip("/")
    if not root.strip("/"):
        raise UsageError(f"{_shown_url(protocol, root)}: name a bucket (and a prefix): {protocol}://BUCKET/PREFIX")
    return Location(protocol=protocol, root=root, options=_freeze(storage_options or {}))


def _filesystem_class(protocol: str, text: str):
    package = _PACKAGES.get(protocol)
    hint = "pip install 'kaihara_kf[s3]'" if package == "s3fs" else (
        f"pip install fsspec {package}" if package else "pip install fsspec and the package for this protocol")
    try:
        import fsspec  # optional: the s3 extra (the archive extra's Dask brings it too)
    except ImportError:
        raise UsageError(f"{protocol}:// URLs need fsspec and {package or 'its package'}: {hint}") from None
    try:
        return fsspec.get_filesystem_class(protocol)
    except ImportError:
        raise UsageError(f"{protocol}:// URLs need {package or 'the package fsspec names for it'}: {hint}") from None
    except ValueError:
        raise UsageError(f"{text.split('://')[0]}://: not a storage protocol fsspec knows; use a local path, "
                         f"file://, s3://, gs:// or another fsspec protocol") from None


def _freeze(options: dict) -> tuple:
    """Storage options as a sorted tuple of (key, JSON text): picklable, hashable, comparable."""
    return tuple(sorted((str(k), json.dumps(v, sort_keys=True, default=str)) for k, v in options.items()))


def _shown_url(protocol: str, root: str, rel: str = "") -> str:
    path = f"{root}/{rel}" if rel else root
    return f"{protocol}://{path.lstrip('/') if protocol != 'memory' else path}"


_FS_LOCK = threading.Lock()
_FS_CACHE: dict = {}


@dataclass(frozen=True)
class Location:
    """A folder in object storage: ``protocol``, ``root`` (``bucket/prefix``) and the storage options.

    Picklable (workers get it with each job). Its repr and str are the URL only:
    the options hold credentials.
    """

    protocol: str
    root: str
    options: tuple = field(default=(), repr=False)

    def __repr__(self) -> str:
        return f"Location({self.url()!r})"

    def __str__(self) -> str:  # messages name a location by its URL
        return self.url()

    @property
    def name(self) -> str:
        return self.root.rstrip("/").rsplit("/", 1)[-1] or self.protocol

    def url(self, rel: str = "") -> str:
        """The URL of ``rel`` (a '/'-separated path below the root)."""
        return _shown_url(self.protocol, self.root, rel)

    def key(self, rel: str = "") -> str:
        """``root/rel`` as the filesystem names it."""
        return f"{self.root}/{rel}" if rel else self.root

    def storage_options(self) -> dict:
        return {k: json.loads(v) for k, v in self.options}

    def fs(self):
        """The fsspec filesystem, one per process and options (fsspec caches instances too)."""
        token = (self.protocol, self.options)
        with _FS_LOCK:
            fs = _FS_CACHE.get(token)
            if fs is None:
                import fsspec

                fs = fsspec.filesystem(self.protocol, **self.storage_options())
                _FS_CACHE[token] = fs
        return fs

    def inside(self, other: "Location") -> bool:
        """Whether ``self`` is ``other`` or lies below it (same protocol)."""
        return self.protocol == other.protocol and (self.root == other.root
                                                    or self.root.startswith(other.root.rstrip("/") + "/"))

    def below(self, other: "Location") -> str | None:
        """``self``'s path relative to ``other`` when it lies inside it, else None."""
        if not self.inside(other):
            return None
        return self.root[len(other.root):].strip("/")

    # --- reads -------------------------------------------------------------------------

    def list_files(self) -> dict[str, dict]:
        """Every object below the root: ``{rel: info}`` (fsspec's info: size, ETag ...)."""
        fs = self.fs()
        try:
            fs.invalidate_cache(self.root)  # workers (other processes) wrote since: list afresh
            found = fs.find(self.root, detail=True, withdirs=False)
        except FileNotFoundError:
            return {}
        except OSError as exc:
            raise UsageError(f"{self.url()}: cannot list: {describe_error(exc, self)}") from None
        prefix = self.root.rstrip("/") + "/"
        out = {}
        for path, info in found.items():
            path = path.lstrip("/") if not self.root.startswith("/") else path
            if path.startswith(prefix) and info.get("type", "file") != "directory":
                out[path[len(prefix):]] = info
        return out

    def read(self, rel: str, limit: int | None, shown: str | None = None) -> bytes:
        """At most ``limit`` bytes of object ``rel`` in one request; :class:`StorageUnreadable` otherwise."""
        shown = shown or rel
        try:
            data = self.fs().cat_file(self.key(rel), start=0, end=None if limit is None else limit + 1)
        except FileNotFoundError:
            raise StorageUnreadable(f"{shown}: cannot read: no such object in {self.url()}") from None
        except (OSError, ValueError) as exc:
            raise StorageUnreadable(f"{shown}: cannot read from {self.url()}: {describe_error(exc, self)}") from None
        if limit is not None and len(data) > limit:
            from .discover import too_big_message

            raise StorageUnreadable(too_big_message(shown, len(data), limit))
        return bytes(data)

    # --- writes ------------------------------------------------------------------------

    def put(self, rel: str, data: bytes, **conditions) -> dict | None:
        """Write object ``rel`` whole (one PUT: readers see the old object or the new one).

        Raises :class:`OutputError` naming the URL. ``conditions`` go to the store
        (``mode="create"``: fail with :class:`FileExistsError` if it exists).
        """
        try:
            return self.fs().pipe_file(self.key(rel), bytes(data), **conditions)
        except FileExistsError:
            raise
        except (OSError, ValueError) as exc:
            if conditions:
                raise
            raise OutputError(self.url(rel), describe_error(exc, self)) from None

    def remove(self, rel: str) -> None:
        """Delete object ``rel`` (absent: nothing to do); :class:`OutputError` naming the URL."""
        try:
            self.fs().rm_file(self.key(rel))
        except FileNotFoundError:
            pass
        except (OSError, ValueError) as exc:
            raise OutputError(self.url(rel), describe_error(exc, self)) from None


def object_tag(info: dict) -> str | None:
    """What identifies an object's content in a listing, without reading it.

    S3 (and S3-compatible stores): the ETag, which changes whenever the object is
    written; GCS: the MD5 or the generation; Azure: the etag. None when the store
    gives nothing of the kind (then the client hashes the bytes).
    """
    for key in ("ETag", "etag", "md5Hash", "generation", "content_md5"):
        value = info.get(key)
        if value:
            return f"{key}:{str(value).strip(chr(34))}"
    return None


def describe_error(exc: BaseException, where: Location | None = None) -> str:
    """A storage library's error as one line, with every secret taken out."""
    text = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
    text = " ".join((text or type(exc).__name__).split())
    if isinstance(exc, PermissionError):
        text = f"access denied ({text})" if "denied" not in text.lower() else text
    return redact(text, where)


def redact(text: str, where: Location | None = None) -> str:
    """``text`` with the storage options' values and the secret environment variables replaced by ``***``."""
    secrets = [os.environ.get(name) for name in SECRET_ENV]
    if where is not None:
        secrets += _values(where.storage_options())
    for secret in sorted({s for s in secrets if isinstance(s, str) and len(s) >= 4}, key=len, reverse=True):
        text = text.replace(secret, "***")
    return text


def _values(value) -> list:
    if isinstance(value, dict):
        return [v for item in value.values() for v in _values(item)]
    if isinstance(value, (list, tuple)):
        return [v for item in value for v in _values(item)]
    return [value] if isinstance(value, str) else []


def parse_storage_options(pairs) -> dict:
    """``["key=value", ...]`` as fsspec storage options.

    A value that reads as JSON is that (``true``, ``3``, ``{"a": 1}``), anything else
    text; a dotted key nests (``client_kwargs.region_name=eu-west-1``).
    """
    out: dict = {}
    for pair in pairs or ():
        key, sep, text = str(pair).partition("=")
        key = key.strip()
        if not sep or not key:
            # Not echoed: a value given without its key may be a secret.
            raise UsageError("storage_option: expected KEY=VALUE", option="storage_option")
        try:
            value = json.loads(text)
        except ValueError:
            value = text
        where = out
        *parents, last = key.split(".")
        for p in parents:
            nested = where.setdefault(p, {})
            if not isinstance(nested, dict):
                raise UsageError(f"storage_option: '{key}' sets inside '{p}', which has a value",
                                 option="storage_option")
            where = nested
        where[last] = value
    return out
