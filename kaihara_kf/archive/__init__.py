"""The archive runner: one summary per clip under a source tree, resumable, on Dask.

``run_archive(SRC, OUT)`` walks SRC for motions (every format of :data:`kaihara_kf.io.FORMATS`;
one that needs a skeleton, e.g. ``.amc``, brings it by the table's companion rule),
renders a sheet, a JSON sidecar and a small thumbnail per clip into OUT,
mirroring SRC's folders, and writes ``OUT/manifest.jsonl`` (one record per clip)
and ``OUT/index.html`` (a static gallery that works from the file system), with
``OUT/search-index.npz`` for ``kaihara-kf search`` (:mod:`kaihara_kf.content`).

The package, along its seams:

======================  =========================================================
:mod:`.discover`        what under SRC is read (regular files inside SRC only, or a store's listing), bounded reads
:mod:`.settings`        command-line options and per-folder ``kaihara.toml`` (mappings parsed once, here)
:mod:`.task`            the worker's job: bytes in (``pipeline.summarize_bytes``), :class:`ClipResult` out
:mod:`.engine`          Dask: one clip per worker thread, retries alone, per-clip timeout, quiet stops
:mod:`.places`          SRC and OUT: a local folder or object storage, behind one interface each
:mod:`.storage`         fsspec locations (``s3://...``), bounded reads, secrets kept out of messages
:mod:`.objects`         OUT in object storage: lease lock, journal parts, the sidecar put last
:mod:`.outputs`         a clip's files as one group on disk; the sweep of a killed run's temp files
:mod:`.manifest`        :class:`ManifestRecord`, ``manifest.jsonl`` and its journal
:mod:`.progress`        the bar / plain progress lines
:mod:`.gallery`         ``index.html`` (:func:`write_gallery`, the one entry point)
:mod:`.runner`          :func:`run_archive`: hash, skip, run, store
======================  =========================================================

How it stays cheap and safe:

* Each clip's **hash** is sha256 over the motion bytes, the skeleton bytes (in
  object storage: their ETags and sizes, :mod:`.places`), the render options, the
  clip's reader/selection options and ``kaihara_kf.__version__``.
  A clip whose previous record has the same hash, status ok and existing outputs is
  *skipped*; a clip that failed on bad input with the same hash is not retried (it
  would fail the same way). A run with nothing to do never starts Dask. A skipped
  clip whose record lacks current content tags (an archive made before them) is
  analysed again for them alone (``ClipJob.content_only``), never re-rendered.
* OUT on disk: this process writes every output; each finished clip's files are
  written as a group (sidecar last) and then appended to
  ``OUT/.manifest-journal.jsonl``, so a run killed with ``kill -9`` loses at most
  the clips in flight; the next run removes its temporary files and finishes the
  rest. ``manifest.jsonl`` and ``index.html`` are rewritten (atomically) at the end
  of every run. OUT in object storage: the workers write each clip's files (sidecar
  last), the journal goes in parts (:mod:`.objects`).
* Workers get the clip's *bytes* (or, SRC in object storage, read it there), never a
  path of the client's machine: mappings travel parsed, the scene resolved, so an
  external Dask cluster needs no shared file system. A bad clip is a ``failed``
  record with its one-line message; a clip that kills its worker or runs past
  ``--timeout`` fails alone.
* ``OUT/.archive.lock`` (flock on disk, a lease object in a store) keeps two runs
  from writing one OUT at once.
* Local workers are single-threaded processes, one per core, llvmpipe's threads
  shared out between them; each keeps one renderer (one GL context) for all its clips.

Dask, Pillow and the renderer are imported only inside the functions that need
them (heavy, and optional extras); importing this package loads none of them.
"""

from __future__ import annotations

from ..errors import UsageError
from .discover import MAX_FILE_BYTES, ClipSource, Discovery, discover
from .engine import DEFAULT_TIMEOUT_S, EngineInfo, default_workers
from .gallery import INDEX, render_index, write_gallery
from .manifest import JOURNAL, MANIFEST, ManifestRecord
from .progress import Progress
from .runner import LOCK, ArchiveInterrupted, ArchiveResult, clip_hash, options_key, run_archive
from .settings import SETTINGS_FILE, ClipOptions, FolderSettings
from .task import ClipJob, ClipResult, render_task

__all__ = [
    "run_archive", "ArchiveResult", "ArchiveInterrupted",
    "discover", "ClipSource", "Discovery",
    "ManifestRecord", "ClipJob", "ClipResult", "ClipOptions", "FolderSettings",
    "render_task", "clip_hash", "options_key", "write_gallery", "render_index",
    "default_workers", "EngineInfo", "Progress",
    "MANIFEST", "INDEX", "JOURNAL", "LOCK", "SETTINGS_FILE", "DEFAULT_TIMEOUT_S", "MAX_FILE_BYTES",
    "UsageError",
]
