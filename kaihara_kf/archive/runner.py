"""``run_archive``: discover, hash, skip what is up to date, run the rest, write manifest and gallery."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from ..errors import OutputError, UsageError
from .discover import MAX_FILE_BYTES, ClipSource, Unreadable, discover, read_bounded
from .engine import DEFAULT_TIMEOUT_S, EngineInfo, run_jobs
from .gallery import INDEX, write_gallery
from .manifest import MANIFEST, Journal, ManifestRecord, previous_records, write_manifest
from .outputs import clip_outputs, sweep_parts, write_clip_files
from .progress import Progress
from .settings import root_settings
from .task import THUMB_WIDTH, ClipJob, ClipResult

__all__ = ["ArchiveResult", "ArchiveInterrupted", "run_archive", "clip_hash", "options_key", "LOCK",
           "ARCHIVE_FORMAT"]

LOCK = ".archive.lock"
#: Most frames a clip may have by default (about 2.3 hours at 120 fps; memory grows with it).
DEFAULT_MAX_FRAMES = 1_000_000
#: Bumped when the archive's own outputs change shape (part of every hash).
ARCHIVE_FORMAT = 2  # 2: card and preview beside each sheet (earlier archives re-render)


class ArchiveInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run; the message says how far it got (one line)."""


@dataclass
class ArchiveResult:
    """What a run did. ``exit_code``: 0 every clip ok/skipped, 3 some failed.

    records : one :class:`ManifestRecord` per clip, in SRC order.
    rendered : clips sent to the workers this run (ok or failed there).
    notes : what discovery left out, one line each.
    engine : the cluster used (None when nothing was rendered).
    """

    out: Path
    index: Path
    manifest: Path
    records: list = field(default_factory=list)
    rendered: int = 0
    seconds: float = 0.0
    engine: EngineInfo | None = None
    notes: tuple = ()

    def count(self, status: str) -> int:
        return sum(1 for r in self.records if r.status == status)

    @property
    def exit_code(self) -> int:
        return 3 if self.count("failed") else 0


# --- hashing --------------------------------------------------------------------

def options_key(scene, backend: str | None) -> dict:
    """Everything besides the input files and clip options that changes a clip's outputs."""
    from .. import __version__

    return {
        "version": __version__,
        "archive_format": ARCHIVE_FORMAT,
        # The resolved preset's values, so editing scenes/NAME.toml redoes the clips.
        "scene": scene.to_dict(),
        "backend": backend,
        "thumb_width": THUMB_WIDTH,
    }


def clip_hash(motion: bytes, skeleton: bytes | None, options: dict) -> str:
    """sha256 over motion bytes, skeleton bytes and the options (incl. program version)."""
    h = hashlib.sha256()
    # Length-prefixed parts, so no two different inputs concatenate the same.
    for part in (motion, skeleton or b"", json.dumps(options, sort_keys=True, default=str).encode()):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def _clip_options_key(clip: ClipSource, base: dict, mapping_digest) -> dict:
    opts = clip.settings.options.to_dict()
    if "mapping" in opts:  # the file's content, not its path
        opts["mapping"] = mapping_digest(opts["mapping"])
    return {**base, "clip_options": opts} if opts else base


# --- the run --------------------------------------------------------------------

def run_archive(src: str | os.PathLike, out: str | os.PathLike, *, workers: int | None = None,
                scheduler: str | None = None, scene: str = "default", force: bool = False,
                backend: str | None = None, options: dict | None = None, timeout_s: float | None = None,
                max_bytes: int | None = None, max_frames: int | None = DEFAULT_MAX_FRAMES,
                progress: bool = True, progress_stream: TextIO | None = None,
                progress_interval: float = 10.0, work: Callable | None = None) -> ArchiveResult:
    """Summarise every clip under ``src`` into ``out``; see :mod:`kaihara_kf.archive`.

    workers : local worker processes (default: one per core); ``scheduler``: the
        address of an existing Dask scheduler instead.
    backend : osmesa (default), egl or fake (no GL, for tests).
    options : reader/selection options for every clip (``{'unit': 'cm', 'skeleton': PATH, ...}``,
        names from :data:`kaihara_kf.archive.settings.KEYS`); ``kaihara.toml`` files override
        them per folder.
    timeout_s : per-clip time limit (default :data:`DEFAULT_TIMEOUT_S`).
    max_bytes : largest motion or skeleton file read (default 256 MiB).
    max_frames : most frames a clip may have (checked while parsing; None: no bound).
    work : for tests, a picklable stand-in for :func:`kaihara_kf.archive.task.summarise_bytes`.
    """
    t_start = time.perf_counter()
    src_p, out_p = Path(src), Path(out)
    if not src_p.is_dir():
        raise UsageError(f"{src}: not a folder (SRC must be the folder to walk)")
    if workers is not None and scheduler is not None:
        raise UsageError("give either --workers (local cluster) or --scheduler (existing cluster), not both")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    if timeout_s is not None and not (0 < timeout_s < float("inf")):
        raise UsageError(f"--timeout must be a positive number of seconds, got {timeout_s}")
    timeout_s = DEFAULT_TIMEOUT_S if timeout_s is None else float(timeout_s)
    max_bytes = MAX_FILE_BYTES if max_bytes is None else int(max_bytes)
    from ..render.backend import BACKENDS

    if backend is not None and backend not in BACKENDS:
        raise UsageError(f"unknown render backend '{backend}'; choose one of {', '.join(BACKENDS)}")
    src_p = Path(os.path.realpath(src_p))
    out_p = Path(os.path.realpath(out_p))
    if out_p == src_p:
        raise UsageError("OUT must differ from SRC")
    if out_p.exists() and not out_p.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    scene_obj = _resolve_scene(scene)
    found = discover(src_p, exclude=out_p, settings=root_settings(options))
    clips = list(found.clips)
    stream = progress_stream or sys.stderr
    if progress:
        for note in found.notes:
            print(f"archive: note: {note}", file=stream, flush=True)
    if not clips:
        from ..io import MOTION_SUFFIXES

        raise UsageError(f"{src}: no motion files ({', '.join(MOTION_SUFFIXES)}) found")

    try:
        out_p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create {out_p}: {exc.strerror or exc}") from None
    with _Lock(out_p / LOCK):
        prev = previous_records(out_p)
        _sweep(out_p, src_p, clips, prev)
        if force:
            prev = {}
        base_key = options_key(scene_obj, backend)
        mapping_digest = _digest_cache(max_bytes)
        records: dict[str, ManifestRecord] = {}
        todo: list[tuple[ClipSource, str, int]] = []
        for clip in clips:
            try:
                motion, skeleton = _read_inputs(clip, src_p, max_bytes)
            except Unreadable as exc:
                records[clip.source] = _record(clip, src_p, status="failed", error=str(exc),
                                               error_kind="unreadable", retry=True, seconds=0.0)
                continue
            digest = clip_hash(motion, skeleton, _clip_options_key(clip, base_key, mapping_digest))
            old = prev.get(clip.source)
            if _reusable(old, digest, out_p, timeout_s):
                records[clip.source] = old.carried()
            elif clip.skeleton_error:
                records[clip.source] = _record(clip, src_p, hash=digest, status="failed",
                                               error=clip.skeleton_error, error_kind="invalid_input",
                                               retry=False, seconds=0.0)
            else:
                todo.append((clip, digest, len(motion)))
            del motion, skeleton
        # Longest first: the big clips do not end up alone at the tail of the run.
        todo.sort(key=lambda t: (-t[2], t[0].source))

        if progress:
            print(f"archive: {len(clips)} clips under {src_p}, {len(todo)} to render",
                  file=stream, flush=True)
        bar = Progress(len(todo), stream, progress_interval) if progress and todo else None
        engine = None
        said: set[str] = set()
        try:
            if todo:
                from .. import __version__

                with Journal(out_p) as journal:
                    items = [(ClipJob(source=c.source, motion_name=c.motion_name,
                                      skeleton_name=None if c.skeleton is None else c.skeleton.name,
                                      hash=d, backend=backend, version=__version__,
                                      options=c.settings.options, max_bytes=max_bytes,
                                      max_frames=max_frames), c) for c, d, _ in todo]

                    def finished(clip: ClipSource, result: ClipResult) -> None:
                        rec = _store(clip, result, src_p, out_p, timeout_s)
                        records[clip.source] = rec
                        problem = journal.append(rec)
                        if problem and progress and problem not in said:
                            said.add(problem)
                            print(f"archive: warning: {problem}; a killed run would redo these clips",
                                  file=stream, flush=True)
                        if bar is not None:
                            bar.update(rec.status == "failed")

                    engine = run_jobs(items, finished, load=lambda c: _read_inputs(c, src_p, max_bytes),
                                      workers=workers, scheduler=scheduler, scene=scene_obj, work=work,
                                      timeout_s=timeout_s)
        except KeyboardInterrupt:
            if bar is not None:
                bar.close()
                bar = None
            raise ArchiveInterrupted(f"after {len(records)} of {len(clips)} clips; "
                                     f"run the same command again to finish the rest") from None
        finally:
            if bar is not None:
                bar.close()

        ordered = [records[c.source] for c in clips if c.source in records]
        try:
            manifest = write_manifest(out_p, ordered)
            index = write_gallery(out_p, [r.to_dict() for r in ordered], title=src_p.name, scene=scene)
        except OSError as exc:
            raise UsageError(f"cannot write {getattr(exc, 'filename', None) or out_p}: "
                             f"{exc.strerror or exc}") from None
        # The manifest now holds everything the journal did.
        (out_p / Journal(out_p).path.name).unlink(missing_ok=True)

    result = ArchiveResult(out=out_p, index=index, manifest=manifest, records=ordered,
                           rendered=len(todo), seconds=time.perf_counter() - t_start, engine=engine,
                           notes=found.notes)
    if progress:
        print(f"archive: {len(ordered)} clips: {result.count('ok')} rendered, "
              f"{result.count('skipped')} up to date, {result.count('failed')} failed "
              f"in {result.seconds:.1f} s", file=stream, flush=True)
    return result


def _resolve_scene(scene: str):
    """Load the preset here: a bad one is exit 2 before any work, and workers get it whole."""
    from ..render.scenes import load_scene

    return load_scene(scene)


def _read_inputs(clip: ClipSource, src: Path, limit: int) -> tuple[bytes, bytes | None]:
    motion = read_bounded(clip.motion, limit, clip.source)
    skeleton = None
    if clip.skeleton is not None:
        skeleton = read_bounded(clip.skeleton, limit, _rel(clip.skeleton, src))
    return motion, skeleton


def _digest_cache(limit: int):
    cache: dict[str, str] = {}

    def digest(path: str) -> str:
        if path not in cache:
            try:
                cache[path] = hashlib.sha256(read_bounded(Path(path), limit, path)).hexdigest()
            except Unreadable:
                cache[path] = "unreadable"
        return cache[path]

    return digest


def _reusable(rec: ManifestRecord | None, digest: str, out: Path, timeout_s: float) -> bool:
    if rec is None or rec.hash != digest:
        return False
    if rec.status in ("ok", "skipped"):
        return bool(rec.outputs) and all((out / p).is_file() for p in rec.outputs.values())
    if rec.error_kind == "timeout":  # would time out again unless given longer
        return rec.timeout_s is not None and timeout_s <= rec.timeout_s
    # Bad input fails the same way again; crashes and the workers' setup are retried.
    return not rec.retries


def _record(clip: ClipSource, src: Path, /, **fields) -> ManifestRecord:
    return ManifestRecord(source=clip.source,
                          skeleton=None if clip.skeleton is None else _rel(clip.skeleton, src),
                          options=_shown_options(clip, src), settings=clip.settings.files, **fields)


def _shown_options(clip: ClipSource, src: Path) -> dict:
    opts = clip.settings.options.to_dict()
    if "mapping" in opts:
        opts["mapping"] = _rel(Path(opts["mapping"]), src)
    return opts


def _rel(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def _store(clip: ClipSource, result: ClipResult, src: Path, out: Path, timeout_s: float) -> ManifestRecord:
    """Write a finished clip's files as one group and return its manifest record.

    An output that cannot be written fails this clip (naming the path), not the run.
    """
    common = dict(hash=result.hash, seconds=result.seconds, cpu_seconds=result.cpu_seconds,
                  worker=result.worker, timeout_s=timeout_s)
    if result.status != "ok":
        return _record(clip, src, status="failed", error=result.error, error_kind=result.error_kind,
                       retry=result.retry, **common)
    outputs = clip_outputs(clip.stem, result.thumb is not None)
    files = {outputs["sheet"]: result.png, outputs["json"]: result.sidecar.encode("utf-8")}
    if result.thumb is not None:
        files[outputs["thumb"]] = result.thumb
    for suffix, key, data in result.extras:
        outputs[key] = f"{clip.stem}.{suffix}"
        files[outputs[key]] = data
    try:
        write_clip_files(out, files, sidecar=outputs["json"])
    except OutputError as exc:  # "cannot write PATH: reason"
        return _record(clip, src, status="failed", error_kind=exc.outcome, retry=True,
                       error=f"{clip.motion_name}: {exc}", **common)
    return _record(clip, src, status="ok", clip=result.clip, frames=result.frames, fps=result.fps,
                   duration_s=result.duration_s, keyframes=result.keyframes, warnings=result.warnings,
                   outputs=outputs, **common)


def _sweep(out: Path, src: Path, clips, prev) -> None:
    """Temporary files of a killed run: only this runner's names, in its output folders."""
    from .manifest import JOURNAL

    names: dict[str, set[str]] = {"": {MANIFEST, INDEX, JOURNAL}}
    stems = [c.stem for c in clips]
    for rec in prev.values():
        stems.extend(p.rsplit(".", 1)[0] for p in rec.outputs.values() if isinstance(p, str))
    for stem in stems:
        folder, _, name = stem.rpartition("/")
        base = name.removesuffix(".thumb")
        names.setdefault(folder, set()).update({f"{base}.png", f"{base}.json", f"{base}.thumb.jpg",
                                                f"{base}.card.png", f"{base}.preview.webp"})
    sweep_parts(out, names, src)


class _Lock:
    """An exclusive lock on OUT, so two runs never write one archive at once."""

    def __init__(self, path: Path):
        self.path = path
        self.fh = None

    def __enter__(self):
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return self
        try:
            self.fh = open(self.path, "a")
        except OSError as exc:
            raise UsageError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            self.fh = None
            raise UsageError(f"{self.path.parent}: another archive run is writing this folder; "
                             f"wait for it or choose another OUT") from None
        return self

    def __exit__(self, *exc):
        if self.fh is not None:
            self.fh.close()  # closing releases the flock
