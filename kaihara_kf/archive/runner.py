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

from .. import __version__
from ..errors import OutputError, UsageError
from ..io import formats_text
from ..options import ARCHIVE_MAX_FRAMES, BACKENDS, check_option
from ..render.scenes import load_scene
from .discover import MAX_FILE_BYTES, ClipSource, Unreadable, discover, read_bounded
from .engine import DEFAULT_TIMEOUT_S, EngineInfo, run_jobs
from .gallery import INDEX, write_gallery
from .manifest import JOURNAL, MANIFEST, Journal, ManifestRecord, previous_records, write_manifest
from .outputs import clip_outputs, sweep_parts, write_clip_files
from .progress import Progress
from .settings import root_settings
from .task import THUMB_WIDTH, ClipJob, ClipResult

__all__ = ["ArchiveResult", "ArchiveInterrupted", "run_archive", "clip_hash", "options_key", "LOCK",
           "ARCHIVE_FORMAT"]

LOCK = ".archive.lock"
#: Most frames a clip may have by default (:data:`kaihara_kf.options.ARCHIVE_MAX_FRAMES`).
DEFAULT_MAX_FRAMES = ARCHIVE_MAX_FRAMES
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
    max_bytes : largest motion or skeleton file read (default :data:`MAX_FILE_BYTES`, 256 MiB).
    max_frames : most frames a clip may have (checked while parsing; None: no bound).
    work : for tests, a picklable stand-in for :func:`kaihara_kf.archive.task.summarise_bytes`.

    Raises :class:`ArchiveInterrupted` on Ctrl-C (and, from the CLI, SIGTERM), with how
    far the run got; :class:`~kaihara_kf.errors.OutputError` naming the path when OUT's
    own files (the journal, the manifest, the gallery) cannot be written.
    """
    t_start = time.perf_counter()
    run = _Run.checked(src, out, workers=workers, scheduler=scheduler, backend=backend, timeout_s=timeout_s,
                       max_bytes=max_bytes, max_frames=max_frames, work=work)
    scene_obj = _resolve_scene(scene)
    found = discover(run.src, exclude=run.out, settings=root_settings(options))
    clips = list(found.clips)
    say = _Say(progress_stream or sys.stderr, progress)
    for note in found.notes:
        say(f"note: {note}")
    if not clips:
        raise UsageError(f"{src}: no motion files ({formats_text()}) found")
    try:
        run.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(run.out, exc.strerror or str(exc)) from None
    with _Lock(run.out / LOCK):
        prev = previous_records(run.out)
        _sweep(run.out, run.src, clips, prev)
        records, todo = _plan(run, clips, {} if force else prev, options_key(scene_obj, backend))
        try:
            # The interrupt may come as soon as this line is out (a script waits for it): from
            # here on it is the run's own "interrupted after N of M" (it was a bare one before
            # _render's own handler was reached).
            say(f"{len(clips)} clips under {run.src}, {len(todo)} to render")
            engine = None
            if todo:
                engine = _render(run, todo, records, scene_obj, say, progress_interval, total=len(clips))
        except ArchiveInterrupted:
            raise
        except KeyboardInterrupt:
            raise _interrupted(records, len(clips)) from None
        ordered = [records[c.source] for c in clips if c.source in records]
        manifest, index = _write_index(run, ordered, scene)

    result = ArchiveResult(out=run.out, index=index, manifest=manifest, records=ordered,
                           rendered=len(todo), seconds=time.perf_counter() - t_start, engine=engine,
                           notes=found.notes)
    say(f"{len(ordered)} clips: {result.count('ok')} rendered, {result.count('skipped')} up to date, "
        f"{result.count('failed')} failed in {result.seconds:.1f} s")
    return result


@dataclass(frozen=True)
class _Run:
    """What one run was asked, checked: real paths of SRC and OUT, the cluster, the limits."""

    src: Path
    out: Path
    workers: int | None
    scheduler: str | None
    backend: str | None
    timeout_s: float
    max_bytes: int
    max_frames: int | None
    work: Callable | None

    @classmethod
    def checked(cls, src, out, *, workers, scheduler, backend, timeout_s, max_bytes, max_frames, work) -> "_Run":
        """The arguments checked as the command line checks them (library callers get the same errors)."""
        if not Path(src).is_dir():
            raise UsageError(f"{src}: not a folder (SRC must be the folder to walk)")
        if workers is not None and scheduler is not None:
            raise UsageError("workers (a local cluster) and scheduler (an existing cluster) exclude each "
                             "other: give one, not both")
        check_option("workers", workers)
        check_option("timeout", timeout_s)
        if backend is not None and backend not in BACKENDS:
            raise UsageError(f"backend '{backend}': unknown render backend; choose one of {', '.join(BACKENDS)}",
                             option="backend")
        src_p, out_p = Path(os.path.realpath(src)), Path(os.path.realpath(out))
        if out_p == src_p:
            raise UsageError("OUT must differ from SRC")
        if out_p.exists() and not out_p.is_dir():
            raise UsageError(f"{out}: exists and is not a folder")
        return cls(src=src_p, out=out_p, workers=workers, scheduler=scheduler, backend=backend,
                   timeout_s=DEFAULT_TIMEOUT_S if timeout_s is None else float(timeout_s),
                   max_bytes=MAX_FILE_BYTES if max_bytes is None else int(max_bytes),
                   max_frames=max_frames, work=work)

    def inputs(self, clip: ClipSource) -> tuple[bytes, bytes | None]:
        return _read_inputs(clip, self.src, self.max_bytes)


class _Say:
    """The run's lines on stderr (``archive: ...``), each said once; silent without progress."""

    def __init__(self, stream: TextIO, on: bool):
        self.stream, self.on, self.said = stream, on, set()

    def __call__(self, line: str, *, once: bool = False) -> None:
        if not self.on or (once and line in self.said):
            return
        self.said.add(line)
        print(f"archive: {line}", file=self.stream, flush=True)


def _plan(run: _Run, clips, prev: dict, base_key: dict):
    """Which clips are up to date (their records carried), fail before rendering, or are to render.

    Returns ``(records, todo)``; ``todo`` is ``(clip, hash, motion size)``, longest first so the
    big clips do not end up alone at the tail of the run.
    """
    mapping_digest = _digest_cache(run.max_bytes)
    records: dict[str, ManifestRecord] = {}
    todo: list[tuple[ClipSource, str, int]] = []
    for clip in clips:
        try:
            motion, skeleton = run.inputs(clip)
        except Unreadable as exc:
            records[clip.source] = _record(clip, run.src, status="failed", error=str(exc),
                                           error_kind="unreadable", retry=True, seconds=0.0)
            continue
        digest = clip_hash(motion, skeleton, _clip_options_key(clip, base_key, mapping_digest))
        old = prev.get(clip.source)
        if _reusable(old, digest, run.out, run.timeout_s):
            records[clip.source] = old.carried()
        elif clip.skeleton_error:
            records[clip.source] = _record(clip, run.src, hash=digest, status="failed",
                                           error=clip.skeleton_error, error_kind="invalid_input",
                                           retry=False, seconds=0.0)
        else:
            todo.append((clip, digest, len(motion)))
        del motion, skeleton
    todo.sort(key=lambda t: (-t[2], t[0].source))
    return records, todo


def _render(run: _Run, todo, records: dict, scene_obj, say: _Say, interval: float, *, total: int):
    """Run the clips to render on the cluster, storing and journaling each as it finishes."""
    bar = None
    try:
        bar = Progress(len(todo), say.stream, interval) if say.on else None
        items = [(ClipJob(source=c.source, motion_name=c.motion_name,
                          skeleton_name=None if c.skeleton is None else c.skeleton.name,
                          hash=d, backend=run.backend, version=__version__, options=c.settings.options,
                          max_bytes=run.max_bytes, max_frames=run.max_frames), c) for c, d, _ in todo]
        with Journal(run.out) as journal:
            def finished(clip: ClipSource, result: ClipResult) -> None:
                rec = _store(clip, result, run.src, run.out, run.timeout_s)
                records[clip.source] = rec
                problem = journal.append(rec)
                if problem:
                    say(f"warning: {problem}; a killed run would redo these clips", once=True)
                if bar is not None:
                    bar.update(rec.status == "failed")

            return run_jobs(items, finished, load=run.inputs, workers=run.workers, scheduler=run.scheduler,
                            scene=scene_obj, work=run.work, timeout_s=run.timeout_s)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
            bar = None
        raise _interrupted(records, total) from None
    finally:
        if bar is not None:
            bar.close()


def _interrupted(records: dict, total: int) -> ArchiveInterrupted:
    return ArchiveInterrupted(f"after {len(records)} of {total} clips; run the same command again to finish the rest")


def _write_index(run: _Run, ordered: list, scene) -> tuple[Path, Path]:
    """The manifest and the gallery; then the journal goes (the manifest holds all it did)."""
    manifest = write_manifest(run.out, ordered)
    try:
        index = write_gallery(run.out, [r.to_dict() for r in ordered], title=run.src.name, scene=scene)
    except OSError as exc:  # the gallery's reads of the clips' sidecars and images
        raise OutputError(getattr(exc, "filename", None) or run.out, exc.strerror or str(exc)) from None
    Journal(run.out).remove()
    return manifest, index


def _resolve_scene(scene: str):
    """Load the preset here: a bad one is exit 2 before any work, and workers get it whole."""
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
            raise OutputError(self.path, exc.strerror or str(exc)) from None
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
