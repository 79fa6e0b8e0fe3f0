"""``run_archive``: discover, hash, skip what is up to date, run the rest, write manifest and gallery."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from .. import __version__
from ..content import is_current
from ..errors import OutputError, UsageError
from ..io import formats_text
from ..options import ARCHIVE_MAX_FRAMES, BACKENDS, check_option
from ..render.scenes import load_scene
from .discover import MAX_FILE_BYTES, ClipSource, Unreadable
from .engine import DEFAULT_TIMEOUT_S, EngineInfo, run_jobs
from .manifest import ManifestRecord
from .outputs import clip_outputs
from .places import LOCK, LocalOut, LocalSrc, ObjectOut, ObjectSrc, output_place, source_place
from .progress import Progress, plural
from .settings import hashed_options, root_settings, shown_options
from .task import THUMB_WIDTH, ClipJob, ClipResult

__all__ = ["ArchiveResult", "ArchiveInterrupted", "run_archive", "clip_hash", "options_key", "LOCK",
           "ARCHIVE_FORMAT"]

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
    tagged : up-to-date clips whose content (tags, descriptor) was missing and was computed
        this run, without rendering.
    notes : what discovery left out, one line each.
    engine : the cluster used (None when nothing was rendered).
    """

    out: Path | str
    index: Path | str
    manifest: Path | str
    records: list = field(default_factory=list)
    rendered: int = 0
    seconds: float = 0.0
    engine: EngineInfo | None = None
    notes: tuple = ()
    tagged: int = 0

    def __repr__(self) -> str:
        return (f"ArchiveResult({str(self.out)!r}, {plural(len(self.records), 'clip')}: {self.count('ok')} rendered, "
                f"{self.count('skipped')} up to date, {self.count('failed')} failed, {self.seconds:.1f} s)")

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


def _clip_options_key(clip: ClipSource, base: dict) -> dict:
    opts = hashed_options(clip.settings.options)  # a mapping by its parsed content, not its path
    return {**base, "clip_options": opts} if opts else base


# --- the run --------------------------------------------------------------------

def run_archive(src: str | os.PathLike, out: str | os.PathLike, *, workers: int | None = None,
                scheduler: str | None = None, scene: str = "default", force: bool = False,
                backend: str | None = None, options: dict | None = None, timeout_s: float | None = None,
                max_bytes: int | None = None, max_frames: int | None = DEFAULT_MAX_FRAMES,
                progress: bool = True, progress_stream: TextIO | None = None,
                progress_interval: float = 10.0, work: Callable | None = None,
                storage_options: dict | None = None) -> ArchiveResult:
    """Summarise every clip under ``src`` into ``out``; see :mod:`kaihara_kf.archive`.

    src, out : local folders, or URLs of object storage (``s3://bucket/prefix``; see
        :mod:`kaihara_kf.archive.storage`); ``storage_options``: fsspec's options for them
        (endpoint, credentials, ...), never shown or recorded.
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
                       max_bytes=max_bytes, max_frames=max_frames, work=work, storage_options=storage_options)
    scene_obj = _resolve_scene(scene)
    found = run.src.discover(run.out, root_settings(options))
    clips = list(found.clips)
    say = _Say(progress_stream or sys.stderr, progress)
    for note in found.notes:
        say(f"note: {note}")
    if not clips:
        raise UsageError(f"{src}: no motion files ({formats_text()}) found")
    run.out.prepare()
    with run.out.lock() as lock:
        prev = run.out.previous()
        run.out.sweep(run.src, clips, prev)
        records, todo = _plan(run, clips, {} if force else prev, options_key(scene_obj, backend))
        to_tag = sum(1 for t in todo if t[3])
        engine = None
        try:  # from the line that says what is to do, a stop says how far the run got
            say(f"{plural(len(clips), 'clip')} under {run.src}, {len(todo) - to_tag} to render"
                + (f", {to_tag} up to date but for their content tags (analysed, not rendered)" if to_tag else ""))
            if todo:
                engine = _render(run, todo, records, scene_obj, say, progress_interval, total=len(clips), lock=lock)
        except KeyboardInterrupt:
            raise ArchiveInterrupted(f"after {len(records)} of {plural(len(clips), 'clip')}; "
                                     f"run the same command again to finish the rest") from None
        ordered = [records[c.source] for c in clips if c.source in records]
        lock.check()
        manifest, index = run.out.finish(ordered, run.src.name, scene)

    result = ArchiveResult(out=run.out.path if hasattr(run.out, "path") else str(run.out), index=index,
                           manifest=manifest, records=ordered, rendered=len(todo) - to_tag,
                           seconds=time.perf_counter() - t_start, engine=engine, notes=found.notes, tagged=to_tag)
    say(f"{plural(len(ordered), 'clip')}: {result.count('ok')} rendered, {result.count('skipped')} up to date, "
        f"{result.count('failed')} failed in {result.seconds:.1f} s")
    return result


@dataclass(frozen=True)
class _Run:
    """What one run was asked, checked: where SRC and OUT are, the cluster, the limits."""

    src: LocalSrc | ObjectSrc
    out: LocalOut | ObjectOut
    workers: int | None
    scheduler: str | None
    backend: str | None
    timeout_s: float
    max_bytes: int
    max_frames: int | None
    work: Callable | None

    @classmethod
    def checked(cls, src, out, *, workers, scheduler, backend, timeout_s, max_bytes, max_frames, work,
                storage_options=None) -> "_Run":
        """The arguments checked as the command line checks them (library callers get the same errors)."""
        if workers is not None and scheduler is not None:
            raise UsageError("workers (a local cluster) and scheduler (an existing cluster) exclude each "
                             "other: give one, not both")
        check_option("workers", workers)
        check_option("timeout", timeout_s)
        if backend is not None and backend not in BACKENDS:
            raise UsageError(f"backend '{backend}': unknown render backend; choose one of {', '.join(BACKENDS)}",
                             option="backend")
        src_p, out_p = source_place(src, storage_options), output_place(out, storage_options)
        if src_p.same_as(out_p):
            raise UsageError("OUT must differ from SRC")
        return cls(src=src_p, out=out_p, workers=workers, scheduler=scheduler, backend=backend,
                   timeout_s=DEFAULT_TIMEOUT_S if timeout_s is None else float(timeout_s),
                   max_bytes=MAX_FILE_BYTES if max_bytes is None else int(max_bytes),
                   max_frames=max_frames, work=work)

    def inputs(self, clip: ClipSource) -> tuple[bytes | None, bytes | None]:
        """What goes to the worker with the clip: its bytes (SRC on disk), or nothing (in a store)."""
        return self.src.load(clip, self.max_bytes)


class _Say:
    """The run's lines on stderr (``archive: ...``), each said once; silent without progress."""

    def __init__(self, stream: TextIO, on: bool):
        self.stream, self.on = stream, on
        self.said: set[str] = set()

    def __call__(self, line: str, *, once: bool = False) -> None:
        if not self.on or (once and line in self.said):
            return
        self.said.add(line)
        print(f"archive: {line}", file=self.stream, flush=True)


def _plan(run: _Run, clips, prev: dict, base_key: dict):
    """Which clips are up to date (their records carried), fail before rendering, or are to render.

    Returns ``(records, todo)``; ``todo`` is ``(clip, hash, motion size, content only)``, longest
    first so the big clips do not end up alone at the tail of the run. An up-to-date clip whose
    record lacks current content (made before tags existed) keeps its images and record, and is
    analysed again for its content alone. A clip's identity is its bytes on disk, its ETag and
    size in object storage (:mod:`kaihara_kf.archive.places`).
    """
    if run.src.identity_kind != "content":
        base_key = {**base_key, "identity": run.src.identity_kind}
    records: dict[str, ManifestRecord] = {}
    todo: list[tuple[ClipSource, str, int, bool]] = []
    for clip in clips:
        try:
            motion, skeleton = run.src.identity(clip, run.max_bytes)
        except Unreadable as exc:
            records[clip.source] = _record(clip, run.src, status="failed", error=str(exc),
                                           error_kind="unreadable", retry=True, seconds=0.0)
            continue
        digest = clip_hash(motion, skeleton, _clip_options_key(clip, base_key))
        size = clip.motion_size if clip.motion_size is not None else len(motion)
        old = prev.get(clip.source)
        if old is not None and _reusable(old, digest, run.out, run.timeout_s):
            records[clip.source] = old.carried()
            if old.status in ("ok", "skipped") and not is_current(old.content):
                todo.append((clip, digest, size, True))
        elif clip.skeleton_error:
            records[clip.source] = _record(clip, run.src, hash=digest, status="failed",
                                           error=clip.skeleton_error, error_kind="invalid_input",
                                           retry=False, seconds=0.0)
        else:
            todo.append((clip, digest, size, False))
        del motion, skeleton
    todo.sort(key=lambda t: (-t[2], t[0].source))
    return records, todo


def _render(run: _Run, todo, records: dict, scene_obj, say: _Say, interval: float, *, total: int, lock):
    """Run the clips to render (or to analyse for their content) on the cluster, storing and
    journaling each as it finishes; a stop (KeyboardInterrupt) passes through, the bar closed."""
    bar = Progress(len(todo), say.stream, interval) if say.on else None
    items = [(ClipJob(source=c.source, motion_name=c.motion_name, skeleton_name=c.skeleton_name,
                      hash=d, backend=run.backend, version=__version__, options=c.settings.options,
                      max_bytes=run.max_bytes, max_frames=run.max_frames, stem=c.stem, content_only=only,
                      out_store=run.out.worker_out, **run.src.job_fields(c)), c) for c, d, _, only in todo]
    content_only = {c.source for c, _, _, only in todo if only}
    try:
        with run.out.journal() as journal:
            def finished(clip: ClipSource, result: ClipResult) -> None:
                if clip.source in content_only:  # its images are up to date: the record gains content
                    rec = _store_content(clip, result, records[clip.source], run, say)
                else:
                    rec = _store(clip, result, run)
                records[clip.source] = rec
                problem = journal.append(rec)
                if problem:
                    say(f"warning: {problem}; a killed run would redo these clips", once=True)
                if bar is not None:
                    bar.update(rec.status == "failed")
                lock.check()  # OUT in object storage: stop once another run took the lock over

            return run_jobs(items, finished, load=run.inputs, workers=run.workers, scheduler=run.scheduler,
                            scene=scene_obj, work=run.work, timeout_s=run.timeout_s)
    finally:
        if bar is not None:
            bar.close()


def _resolve_scene(scene: str):
    """Load the preset here: a bad one is exit 2 before any work, and workers get it whole."""
    return load_scene(scene)


def _read_inputs(clip: ClipSource, src: Path, limit: int) -> tuple[bytes, bytes | None]:
    """A clip's bytes from SRC on disk (the benchmark's serial loop reads them this way)."""
    return LocalSrc(src).load(clip, limit)


def _reusable(rec: ManifestRecord | None, digest: str, out, timeout_s: float) -> bool:
    if rec is None or rec.hash != digest:
        return False
    if rec.status in ("ok", "skipped"):
        return bool(rec.outputs) and out.exists(rec.outputs.values())
    if rec.error_kind == "timeout":  # would time out again unless given longer
        return rec.timeout_s is not None and timeout_s <= rec.timeout_s
    # Bad input fails the same way again; crashes and the workers' setup are retried.
    return not rec.retries


def _record(clip: ClipSource, src, /, **fields) -> ManifestRecord:
    opts = shown_options(clip.settings.options)
    if "mapping" in opts:
        opts["mapping"] = src.rel(opts["mapping"])
    return ManifestRecord(source=clip.source, skeleton=None if clip.skeleton is None else src.rel(clip.skeleton),
                          options=opts, settings=clip.settings.files, **fields)


def _store(clip: ClipSource, result: ClipResult, run: _Run) -> ManifestRecord:
    """A finished clip's manifest record, its files written as one group when the worker did not.

    An output that cannot be written fails this clip (naming the path), not the run.
    """
    common = dict(hash=result.hash, seconds=result.seconds, cpu_seconds=result.cpu_seconds,
                  worker=result.worker, timeout_s=run.timeout_s)
    if result.status != "ok":
        return _record(clip, run.src, status="failed", error=result.error, error_kind=result.error_kind,
                       retry=result.retry, **common)
    outputs = dict(result.outputs)
    if not outputs:  # the worker sent the files: write them here
        outputs = clip_outputs(clip.stem, result.thumb is not None)
        assert result.png is not None and result.sidecar is not None  # an ok result carries both
        files = {outputs["sheet"]: result.png, outputs["json"]: result.sidecar.encode("utf-8")}
        if result.thumb is not None:
            files[outputs["thumb"]] = result.thumb
        for suffix, key, data in result.extras:
            outputs[key] = f"{clip.stem}.{suffix}"
            files[outputs[key]] = data
        try:
            run.out.write_group(files, outputs["json"])
        except OutputError as exc:  # "cannot write PATH: reason"
            return _record(clip, run.src, status="failed", error_kind=exc.outcome, retry=True,
                           error=f"{clip.motion_name}: {exc}", **common)
    return _record(clip, run.src, status="ok", clip=result.clip, frames=result.frames, fps=result.fps,
                   duration_s=result.duration_s, keyframes=result.keyframes, warnings=result.warnings,
                   outputs=outputs, content=result.content or {}, **common)


def _store_content(clip: ClipSource, result: ClipResult, rec: ManifestRecord, run: _Run, say) -> ManifestRecord:
    """An up-to-date clip's record with the content a content-only job computed, also written into
    its sidecar. Its images stay; when the job failed or the sidecar cannot be written, the record
    stays as it was (the next run tries again) and one line says why."""
    if result.status != "ok" or not result.content:
        say(f"warning: {clip.source}: content tags not added: {result.error}")
        return rec
    try:
        run.out.add_to_sidecar(rec.outputs.get("json", ""), "content", result.content)
    except OutputError as exc:
        say(f"warning: {clip.source}: content tags not added: {exc}")
        return rec
    return replace(rec, content=result.content, seconds=result.seconds, cpu_seconds=result.cpu_seconds,
                   worker=result.worker)
