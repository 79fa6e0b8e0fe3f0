"""Where SRC and OUT are: a local folder or a folder in object storage, behind one interface each.

The runner asks a source for its clips, each clip's identity (what its hash is
made from) and what to ship to a worker, and asks an output for its lock, its
last records, a journal, whether a clip's files exist, and to write the manifest
and the gallery. One class per kind of place:

=================  ====================================================================
:class:`LocalSrc`  a folder: :func:`.discover.discover`; identity = the files' bytes
                   (read and hashed here, then sent to the worker)
:class:`ObjectSrc` object storage: one listing; identity = ETag and size from the listing
                   (nothing read here); workers read the clips from the store
:class:`LocalOut`  a folder: flock, journal appended and fsynced, temporary files renamed
                   (:mod:`.outputs`), this process writes every clip's files
:class:`ObjectOut` object storage: a lease object, journal parts, workers write each
                   clip's files with the sidecar last (:mod:`.objects`)
=================  ====================================================================

Why the identities differ: on disk, reading a clip to hash it is cheap and a
content hash is exact (a copy or a touch changes nothing). In a store, hashing
would mean downloading the whole archive to the client on every run — the very
thing the store is there to avoid — while the ETag changes whenever an object is
rewritten and is in the listing already. An object rewritten with the same bytes
may get a new ETag (multipart uploads); that clip is then rendered again, never
wrongly skipped.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from ..content.search import INDEX_FILE, build_index, manifest_stamp, save_index
from ..errors import OutputError, UsageError
from .discover import ClipSource, Discovery, Unreadable, discover, discover_objects, read_bounded, too_big_message
from .manifest import JOURNAL, MANIFEST, Journal, previous_records, write_manifest
from .gallery import SIMILAR_CACHE
from .outputs import add_to_sidecar, sweep_parts, write_clip_files
from .storage import Location, StorageUnreadable, parse_location

if TYPE_CHECKING:
    from .objects import LeaseLock, PartJournal

__all__ = ["LocalSrc", "ObjectSrc", "LocalOut", "ObjectOut", "source_place", "output_place", "LOCK",
           "OUTPUT_SUFFIXES"]

LOCK = ".archive.lock"
#: The files a clip may have in OUT, by suffix after its stem (the sweep knows only these names).
OUTPUT_SUFFIXES = (".png", ".json", ".thumb.jpg", ".card.png", ".preview.webp")
#: Largest sidecar read back to add a clip's content tags to it (a sidecar is tens of kB).
MAX_SIDECAR_BYTES = 16 << 20


def source_place(src, storage_options: dict | None = None):
    place = parse_location(src, storage_options)
    if isinstance(place, Location):
        return ObjectSrc(place)
    if not place.is_dir():
        raise UsageError(f"{src}: not a folder (SRC must be the folder to walk)")
    return LocalSrc(Path(os.path.realpath(place)))


def output_place(out, storage_options: dict | None = None):
    place = parse_location(out, storage_options)
    if isinstance(place, Location):
        return ObjectOut(place)
    real = Path(os.path.realpath(place))
    if real.exists() and not real.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    return LocalOut(real)


# --- sources -------------------------------------------------------------------------

class LocalSrc:
    """SRC on disk (see the module docstring)."""

    identity_kind = "content"

    def __init__(self, path: Path):
        self.path = path
        self.name = path.name

    def __str__(self) -> str:
        return str(self.path)

    def same_as(self, out) -> bool:
        return isinstance(out, LocalOut) and out.path == self.path

    def discover(self, out, settings) -> Discovery:
        return discover(self.path, exclude=out.path if isinstance(out, LocalOut) else None, settings=settings)

    def identity(self, clip: ClipSource, limit: int) -> tuple[bytes, bytes | None]:
        return self.load(clip, limit)

    def load(self, clip: ClipSource, limit: int) -> tuple[bytes, bytes | None]:
        motion = read_bounded(Path(clip.motion), limit, clip.source)  # on disk: real paths
        skeleton = None
        if clip.skeleton is not None:
            skeleton = read_bounded(Path(clip.skeleton), limit, self.rel(clip.skeleton))
        return motion, skeleton

    def job_fields(self, clip: ClipSource) -> dict:
        return {}

    def rel(self, path) -> str:
        try:
            return Path(path).relative_to(self.path).as_posix()
        except ValueError:
            return str(path)

    def real(self) -> Path | None:
        return self.path


class ObjectSrc:
    """SRC in object storage (see the module docstring)."""

    identity_kind = "etag+size"

    def __init__(self, loc: Location):
        self.loc = loc
        self.name = loc.name

    def __str__(self) -> str:
        return self.loc.url()

    def same_as(self, out) -> bool:
        return isinstance(out, ObjectOut) and out.loc.protocol == self.loc.protocol and out.loc.root == self.loc.root

    def discover(self, out, settings) -> Discovery:
        exclude = out.loc.below(self.loc) if isinstance(out, ObjectOut) else None
        listing = self.loc.list_files()
        return discover_objects(self.loc, listing, exclude=exclude or None, settings=settings)

    def identity(self, clip: ClipSource, limit: int) -> tuple[bytes, bytes | None]:
        """ETag and size from the listing (an object the store gives no tag for is read and hashed)."""
        if clip.motion_size is not None and clip.motion_size > limit:
            raise Unreadable(too_big_message(clip.source, clip.motion_size, limit))
        motion = clip.motion_id.encode() if clip.motion_id else self._digest(str(clip.motion), limit, clip.source)
        skeleton = None
        if isinstance(clip.skeleton, str):
            skeleton = clip.skeleton_id.encode() if clip.skeleton_id else self._digest(clip.skeleton, limit,
                                                                                       clip.skeleton)
        elif clip.skeleton is not None:  # a local skeleton named on the command line
            skeleton = read_bounded(clip.skeleton, limit, str(clip.skeleton))
        return motion, skeleton

    def _digest(self, rel: str, limit: int, shown: str) -> bytes:
        try:
            return hashlib.sha256(self.loc.read(rel, limit, shown)).hexdigest().encode()
        except StorageUnreadable as exc:
            raise Unreadable(str(exc)) from None

    def load(self, clip: ClipSource, limit: int) -> tuple[None, bytes | None]:
        """Nothing of the clip's own: the worker reads it from the store; a local skeleton goes with it."""
        if clip.skeleton is not None and not isinstance(clip.skeleton, str):
            return None, read_bounded(clip.skeleton, limit, str(clip.skeleton))
        return None, None

    def job_fields(self, clip: ClipSource) -> dict:
        return {"source_store": self.loc, "motion_key": clip.motion,
                "skeleton_key": clip.skeleton if isinstance(clip.skeleton, str) else None}

    def rel(self, path) -> str:
        return path if isinstance(path, str) else str(path)

    def real(self) -> None:
        return None


# --- outputs -------------------------------------------------------------------------

class _Flock:
    """An exclusive lock on OUT, so two runs never write one archive at once."""

    def __init__(self, path: Path):
        self.path = path
        self.fh: TextIO | None = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return self
        try:
            self.fh = open(self.path, "a")
        except OSError as exc:
            raise OutputError(self.path, exc.strerror or str(exc)) from None
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            self.fh = None
            raise UsageError(f"{self.path.parent}: another archive run is writing this folder; "
                             f"wait for it or choose another OUT") from None
        return self

    def check(self) -> None:
        pass

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()  # closing releases the flock


def _output_names(clips, prev) -> dict[str, set[str]]:
    """Folder (relative to OUT) -> the file names this runner writes there."""
    names: dict[str, set[str]] = {"": {MANIFEST, "index.html", JOURNAL, INDEX_FILE, SIMILAR_CACHE}}
    stems = [c.stem for c in clips]
    for rec in prev.values():
        for path in rec.outputs.values():
            suffix = next((s for s in OUTPUT_SUFFIXES if isinstance(path, str) and path.endswith(s)), None)
            if suffix:
                stems.append(path[:-len(suffix)])
    for stem in stems:
        folder, _, name = stem.rpartition("/")
        names.setdefault(folder, set()).update(name + suffix for suffix in OUTPUT_SUFFIXES)
    return names


class LocalOut:
    """OUT on disk (see the module docstring)."""

    worker_out = None

    def __init__(self, path: Path):
        self.path = path
        self.lock_guard: _Flock | None = None

    def __str__(self) -> str:
        return str(self.path)

    def prepare(self) -> None:
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(self.path, exc.strerror or str(exc)) from None

    def lock(self):
        self.lock_guard = _Flock(self.path / LOCK)
        return self.lock_guard

    def previous(self) -> dict:
        return previous_records(self.path)

    def sweep(self, src, clips, prev) -> None:
        """Temporary files of a killed run: only this runner's names, in its output folders."""
        sweep_parts(self.path, _output_names(clips, prev), src.real())

    def exists(self, rels) -> bool:
        return all((self.path / p).is_file() for p in rels)

    def journal(self):
        return Journal(self.path)

    def write_group(self, files: dict[str, bytes], sidecar: str) -> None:
        write_clip_files(self.path, files, sidecar=sidecar)

    def add_to_sidecar(self, rel: str, key: str, value) -> None:
        """Set ``key`` in an up-to-date clip's sidecar (its content tags), rewritten atomically."""
        add_to_sidecar(self.path, rel, key, value)

    def finish(self, ordered, title: str, scene: str):
        """The manifest, the search index and the gallery; then the journal goes (the manifest
        holds all it did)."""
        from .gallery import write_gallery

        manifest = write_manifest(self.path, ordered)
        # The search index (kaihara-kf search): the manifest's descriptors in one array.
        save_index(self.path / INDEX_FILE, build_index(r.to_dict() for r in ordered), manifest_stamp(manifest))
        try:
            index = write_gallery(self.path, [r.to_dict() for r in ordered], title=title, scene=scene)
        except OSError as exc:  # the gallery's reads of the clips' sidecars and images
            raise OutputError(getattr(exc, "filename", None) or self.path, exc.strerror or str(exc)) from None
        Journal(self.path).remove()
        return manifest, index


class ObjectOut:
    """OUT in object storage (see :mod:`.objects`)."""

    def __init__(self, loc: Location):
        self.loc = loc
        self.worker_out = loc
        self.listing: set[str] = set()
        self.parts: list[str] = []
        self.lock_guard: LeaseLock | None = None
        self._journal: PartJournal | None = None

    def __str__(self) -> str:
        return self.loc.url()

    def prepare(self) -> None:
        self.loc.fs()  # fsspec and the protocol's package load now: a missing one fails before any work

    def lock(self):
        from .objects import LeaseLock

        self.lock_guard = LeaseLock(self.loc, LOCK)
        return self.lock_guard

    def previous(self) -> dict:
        from .objects import previous_object_records

        listed = self.loc.list_files()  # once, under the lock: what this run starts from
        self.listing = set(listed)
        prev, self.parts = previous_object_records(self.loc, listed)
        return prev

    def sweep(self, src, clips, prev) -> None:
        from .objects import abort_stale_uploads

        abort_stale_uploads(self.loc, set().union(*_output_names(clips, prev).values()))

    def exists(self, rels) -> bool:
        return all(p in self.listing for p in rels)

    def journal(self):
        from .objects import PartJournal

        self._journal = PartJournal(self.loc)
        return self._journal

    def write_group(self, files: dict[str, bytes], sidecar: str) -> None:
        from .objects import put_clip_files

        put_clip_files(self.loc, files, sidecar)

    def add_to_sidecar(self, rel: str, key: str, value) -> None:
        """Set ``key`` in an up-to-date clip's sidecar: read, changed and put back whole."""
        import json

        from ..pipeline import sidecar_json

        try:
            side = json.loads(self.loc.read(rel, MAX_SIDECAR_BYTES, rel).decode("utf-8"))
        except Exception as exc:  # unreadable or not JSON: leave it, the next run tries again
            raise OutputError(self.loc.url(rel), f"cannot read the sidecar to add {key}: {exc}") from None
        if not isinstance(side, dict):
            raise OutputError(self.loc.url(rel), f"the sidecar is not a JSON object; {key} not added")
        side[key] = value
        self.loc.put(rel, sidecar_json(side).encode("utf-8"))

    def finish(self, ordered, title: str, scene: str):
        from .gallery import write_gallery
        from .manifest import MANIFEST
        from .objects import ObjectFolder, remove_parts

        self.loc.put(MANIFEST, "".join(r.to_json() + "\n" for r in ordered).encode("utf-8"))
        index = write_gallery(None, [r.to_dict() for r in ordered], title=title, scene=scene,
                              folder=ObjectFolder(self.loc))
        remove_parts(self.loc, self.parts + (self._journal.parts if self._journal else []))
        return self.loc.url(MANIFEST), index
