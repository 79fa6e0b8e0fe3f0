"""OUT in object storage: what stands in for flock, rename and append.

An object store has whole-object writes (a PUT is atomic: a reader sees the old
object or the new one), conditional writes, listings and deletes; no lock, no
rename, no append. So, for OUT at a :class:`~kaihara_kf.archive.storage.Location`:

**Lock: a lease object.** ``OUT/.archive.lock`` is created with a conditional put
(``If-None-Match: *``: exactly one of two racing runs creates it) and holds the
owner (a random id, host, pid) and when its lease ends (:data:`LEASE_S` from the
last renewal). A thread renews it every :data:`RENEW_S` with a put conditional on
the ETag it last wrote (``If-Match``), so a run that another run took over notices
at its next renewal. A run finding the lock stops (exit 2) unless the lease has
ended — or the holder is a process of this host that no longer runs (a ``kill -9``
here is resumed at once); taking over an ended lease is again conditional on the
ETag read, so two runs cannot both take it. Failure modes: after a ``kill -9`` on
another host the next run waits for the lease to end (at most :data:`LEASE_S` plus
:data:`CLOCK_SKEW_S`); a run stalled past its lease (a suspended laptop) can lose
the lock to another run and then stops at its next finished clip (exit 2), its
work so far journaled; clocks must agree within :data:`CLOCK_SKEW_S`. A store
without conditional puts (an S3-compatible server that ignores them) cannot make
two simultaneous starts exclusive: the lock then only stops a second run that
starts after the first is under way.

**The file group: the sidecar last.** A clip's files are written by the worker
straight to their names, each in one PUT: the old sidecar deleted first (from here
the clip counts as incomplete), then sheet, thumbnail, card and preview together,
then the sidecar. No temporary names exist, so none is left visible after a
success or a kill; a clip killed midway has no sidecar and no journal line and is
rendered again.

**Journal: parts.** Instead of appending, the runner writes its finished records
in parts, ``OUT/.manifest-journal/<start>-<run>-<n>.jsonl``, every
:data:`FLUSH_S` seconds or :data:`FLUSH_RECORDS` records. The next run reads the
manifest and then every part (a killed run's too, in name order, later wins) and,
once its own manifest is written, deletes the parts it read and its own: stale
parts are swept by the next run. On S3, multipart uploads left unfinished below
OUT by a killed run (a file over the one-PUT size) are aborted at the start of a
run.

**Up to date: ETag and size** (see :mod:`kaihara_kf.archive.runner`): from the
listing, without reading an object; outputs exist when the one listing of OUT at
the start has them.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
import uuid
from pathlib import Path

from ..errors import OutputError, UsageError
from .manifest import MANIFEST, ManifestRecord, read_records_text
from .storage import Location, describe_error

__all__ = ["LeaseLock", "PartJournal", "put_clip_files", "previous_object_records", "remove_parts",
           "ObjectFolder", "abort_stale_uploads", "LEASE_S", "RENEW_S", "CLOCK_SKEW_S", "JOURNAL_PARTS",
           "FLUSH_S", "FLUSH_RECORDS"]

#: How long a lock object holds without renewal; how often the holder renews it.
LEASE_S = 60.0
RENEW_S = 15.0
#: How far two machines' clocks may disagree for the lease's ending to be read right.
CLOCK_SKEW_S = 10.0
#: Folder (below OUT) of the journal's parts.
JOURNAL_PARTS = ".manifest-journal"
FLUSH_S = 5.0
FLUSH_RECORDS = 100


# --- the lock ------------------------------------------------------------------------

class LeaseLock:
    """``OUT/.archive.lock`` as a lease (see the module docstring); a context manager.

    :meth:`check` raises :class:`OutputError` once another run has taken the lock over.
    """

    def __init__(self, out: Location, name: str = ".archive.lock", *, lease_s: float = LEASE_S,
                 renew_s: float = RENEW_S):
        self.out, self.name = out, name
        self.lease_s, self.renew_s = lease_s, renew_s
        self.owner = uuid.uuid4().hex
        self.tag: str | None = None
        self.lost: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._renewed = time.monotonic()

    def _body(self) -> bytes:
        now = time.time()
        return json.dumps({"owner": self.owner, "host": socket.gethostname(), "pid": os.getpid(),
                           "renewed": round(now, 3), "expires": round(now + self.lease_s, 3),
                           "program": "kaihara-kf archive"}).encode()

    def __enter__(self) -> "LeaseLock":
        try:
            self.tag = self._etag(self.out.put(self.name, self._body(), mode="create"))
        except FileExistsError:
            self._take_over()
        except OSError as exc:
            raise OutputError(self.out.url(self.name), describe_error(exc, self.out)) from None
        self._renewed = time.monotonic()
        self._thread = threading.Thread(target=self._renew_loop, name="kaihara-archive-lease", daemon=True)
        self._thread.start()
        return self

    def _read(self) -> tuple[dict, str | None]:
        fs = self.out.fs()
        try:
            info = fs.info(self.out.key(self.name))
            data = json.loads(fs.cat_file(self.out.key(self.name)) or b"{}")
        except FileNotFoundError:
            return {}, None
        except (OSError, ValueError):
            return {"owner": None}, None  # unreadable or foreign: treated as held
        return (data if isinstance(data, dict) else {}), _raw_etag(info)

    def _take_over(self) -> None:
        holder, etag = self._read()
        if holder and not self._ended(holder):
            left = max(0.0, float(holder.get("expires") or 0) + CLOCK_SKEW_S - time.time())
            who = f" (host {holder.get('host')}, pid {holder.get('pid')})" if holder.get("host") else ""
            raise UsageError(f"{self.out.url()}: another archive run is writing this OUT{who}; wait for it, "
                             f"or for its lease to end (in {left:.0f} s, if it was killed), or choose another OUT")
        try:
            if etag and self.out.protocol in ("s3", "s3a"):
                self.tag = self._etag(self.out.put(self.name, self._body(), IfMatch=f'"{etag}"'))
            else:  # no conditional replace here: remove, then create exclusively
                self.out.remove(self.name)
                self.tag = self._etag(self.out.put(self.name, self._body(), mode="create"))
        except (FileExistsError, OSError):
            raise UsageError(f"{self.out.url()}: another archive run took this OUT's lock just now; "
                             f"wait for it or choose another OUT") from None

    def _ended(self, holder: dict) -> bool:
        """Whether the holder's lease is over: past its end, or a dead process of this host."""
        try:
            expires = float(holder["expires"])
        except (KeyError, TypeError, ValueError):
            return False
        if time.time() > expires + CLOCK_SKEW_S:
            return True
        if holder.get("host") == socket.gethostname() and isinstance(holder.get("pid"), int):
            try:
                os.kill(holder["pid"], 0)
            except ProcessLookupError:
                return True
            except PermissionError:
                return False
        return False

    def _etag(self, response) -> str | None:
        if isinstance(response, dict) and response.get("ETag"):
            return str(response["ETag"]).strip('"')
        try:
            return _raw_etag(self.out.fs().info(self.out.key(self.name)))
        except OSError:
            return None

    def _renew_loop(self) -> None:
        while not self._stop.wait(self.renew_s):
            self.renew()

    def renew(self) -> None:
        """Extend the lease (conditional on the ETag last written, where the store has that)."""
        if self.lost:
            return
        try:
            if self.tag and self.out.protocol in ("s3", "s3a"):
                self.tag = self._etag(self.out.put(self.name, self._body(), IfMatch=f'"{self.tag}"'))
            else:
                holder, _ = self._read()
                if holder.get("owner") != self.owner:
                    raise FileExistsError
                self.tag = self._etag(self.out.put(self.name, self._body()))
            self._renewed = time.monotonic()
        except (FileExistsError, OSError, OutputError):
            holder, _ = self._read()
            if holder.get("owner") != self.owner:
                self.lost = (f"{self.out.url(self.name)}: another archive run took this OUT over "
                             f"(this run had not renewed its lock for {time.monotonic() - self._renewed:.0f} s)")
            elif time.monotonic() - self._renewed > self.lease_s:
                self.lost = f"{self.out.url(self.name)}: could not renew this run's lock for {self.lease_s:g} s"

    def check(self) -> None:
        if self.lost:
            raise OutputError(self.out.url(self.name), self.lost.split(": ", 1)[-1] +
                              "; the clips finished so far are journaled, run again to finish")

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.renew_s + 5)
        if self.lost:
            return
        holder, _ = self._read()
        if holder.get("owner") == self.owner:
            try:
                self.out.remove(self.name)
            except OutputError:
                pass  # its lease ends by itself


def _raw_etag(info: dict) -> str | None:
    tag = info.get("ETag") or info.get("etag")
    return str(tag).strip('"') if tag else None


# --- the file group -------------------------------------------------------------------

def put_clip_files(out: Location, files: dict[str, bytes], sidecar: str) -> None:
    """Write a clip's ``files`` (relative to OUT) with the sidecar last (see the module docstring).

    Raises :class:`OutputError` naming the URL that could not be written.
    """
    out.remove(sidecar)
    others = {out.key(rel): data for rel, data in files.items() if rel != sidecar}
    if others:
        try:
            out.fs().pipe(others)  # concurrent PUTs where the store's library is async (s3fs)
        except (OSError, ValueError) as exc:
            bad = getattr(exc, "filename", None) or next(iter(others))
            raise OutputError(_url_of(out, bad), describe_error(exc, out)) from None
    out.put(sidecar, files[sidecar])


def _url_of(out: Location, key: str) -> str:
    root = out.root.rstrip("/") + "/"
    return out.url(key[len(root):] if key.startswith(root) else key)


# --- the journal's parts -------------------------------------------------------------

class PartJournal:
    """The runner's journal on object storage: finished records in parts (see the module docstring)."""

    def __init__(self, out: Location, *, flush_s: float = FLUSH_S, flush_records: int = FLUSH_RECORDS):
        self.out = out
        self.prefix = f"{JOURNAL_PARTS}/{int(time.time() * 1000):015d}-{uuid.uuid4().hex[:12]}"
        self.flush_s, self.flush_records = flush_s, flush_records
        self.buffer: list[str] = []
        self.parts: list[str] = []
        self.last = time.monotonic()

    def __enter__(self) -> "PartJournal":
        return self

    def append(self, rec: ManifestRecord) -> str | None:
        """Buffer one record, writing a part when one is due; returns a problem (one line) or None."""
        self.buffer.append(rec.to_json())
        if len(self.buffer) >= self.flush_records or time.monotonic() - self.last >= self.flush_s:
            return self.flush()
        return None

    def flush(self) -> str | None:
        self.last = time.monotonic()
        if not self.buffer:
            return None
        rel = f"{self.prefix}-{len(self.parts):06d}.jsonl"
        try:
            self.out.put(rel, "".join(line + "\n" for line in self.buffer).encode("utf-8"))
        except OutputError as exc:
            return f"cannot write {exc}" if not str(exc).startswith("cannot write") else str(exc)
        self.parts.append(rel)
        self.buffer.clear()
        return None

    def __exit__(self, *exc) -> None:
        self.flush()


def previous_object_records(out: Location, listing: dict[str, dict]) -> tuple[dict, list[str]]:
    """The last runs' records per source (the manifest, then the journal's parts) and the parts read."""
    parts = sorted(rel for rel in listing if rel.startswith(JOURNAL_PARTS + "/") and rel.endswith(".jsonl"))
    wanted = ([MANIFEST] if MANIFEST in listing else []) + parts
    texts = _cat(out, wanted)
    prev: dict[str, ManifestRecord] = {}
    for rel in wanted:
        for rec in read_records_text(texts.get(rel) or ""):
            prev[rec.source] = rec
    return prev, parts


def remove_parts(out: Location, parts) -> None:
    """Delete journal parts (after the manifest that holds their records is written)."""
    keys = [out.key(rel) for rel in parts]
    if not keys:
        return
    try:
        out.fs().rm(keys)
    except (OSError, ValueError):
        for rel in parts:  # one by one: what cannot go now goes next run
            try:
                out.remove(rel)
            except OutputError:
                pass


def _cat(out: Location, rels: list[str]) -> dict[str, str | None]:
    """Texts of many objects at once (concurrent where the store's library is async)."""
    if not rels:
        return {}
    keys = {out.key(rel): rel for rel in rels}
    try:
        got = out.fs().cat(list(keys), on_error="return")
    except (OSError, ValueError):
        got = {}
    if not isinstance(got, dict):  # one path: fsspec answers with the bytes themselves
        got = {next(iter(keys)): got}
    texts = {}
    for key, rel in keys.items():
        data = _strip_key(got, key)
        texts[rel] = data.decode("utf-8", "replace") if isinstance(data, (bytes, bytearray)) else None
    return texts


def _strip_key(got: dict, key: str):
    if key in got:
        return got[key]
    for k, v in got.items():  # some filesystems answer with or without a leading '/' or protocol
        if str(k).lstrip("/").endswith(key.lstrip("/")):
            return v
    return None


def abort_stale_uploads(out: Location, names: set[str]) -> int:
    """S3: abort unfinished multipart uploads of this runner's file names below OUT; returns how many."""
    if out.protocol not in ("s3", "s3a"):
        return 0
    fs = out.fs()
    bucket, _, prefix = out.root.partition("/")
    try:
        uploads = fs.call_s3("list_multipart_uploads", Bucket=bucket, Prefix=prefix.rstrip("/") + "/" if prefix else "")
    except (OSError, ValueError, AttributeError, TypeError):
        return 0
    aborted = 0
    for up in uploads.get("Uploads", []) if isinstance(uploads, dict) else []:
        key = str(up.get("Key", ""))
        if key.rsplit("/", 1)[-1] not in names:
            continue
        try:
            fs.call_s3("abort_multipart_upload", Bucket=bucket, Key=key, UploadId=up["UploadId"])
            aborted += 1
        except (OSError, ValueError, KeyError):
            pass
    return aborted


# --- the gallery's files ---------------------------------------------------------------

class ObjectFolder:
    """What :func:`kaihara_kf.archive.gallery.write_gallery` reads and writes, in object storage."""

    def __init__(self, out: Location):
        self.out = out

    def heads(self, rels: list[str], n: int) -> dict[str, bytes | None]:
        """The first ``n`` bytes of each object (None where missing), concurrently."""
        rels = list(dict.fromkeys(rels))
        if not rels:
            return {}
        keys = [self.out.key(rel) for rel in rels]
        try:
            got = self.out.fs().cat_ranges(keys, [0] * len(keys), [n] * len(keys), on_error="return")
        except (OSError, ValueError):
            got = [None] * len(keys)
        return {rel: (bytes(g) if isinstance(g, (bytes, bytearray)) else None) for rel, g in zip(rels, got)}

    def texts(self, rels: list[str]) -> dict[str, str | None]:
        return _cat(self.out, list(dict.fromkeys(rels)))

    def write_text(self, rel: str, text: str) -> None:
        self.out.put(rel, text.encode("utf-8"))

    def where(self, rel: str) -> str:
        return self.out.url(rel)

    @property
    def name(self) -> str:
        return self.out.name


def local_path_or_url(out) -> str:
    return out.url() if isinstance(out, Location) else str(Path(out))
