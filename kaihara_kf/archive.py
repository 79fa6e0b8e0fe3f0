"""The archive runner: one summary per clip under a source tree, resumable, on Dask.

``run_archive(SRC, OUT)`` walks SRC for motions (every suffix in
:data:`kaihara_kf.io.MOTION_SUFFIXES`; an ``.amc`` brings its subject's ``.asf``),
renders a sheet, a JSON sidecar and a small thumbnail per clip into OUT,
mirroring SRC's folders, and writes ``OUT/manifest.jsonl`` (one record per clip)
and ``OUT/index.html`` (a static gallery that works from the file system).

How it stays cheap and safe:

* Each clip's **hash** is sha256 over the motion bytes, the skeleton bytes, the
  render options and ``kaihara_kf.__version__``. A clip whose previous record has
  the same hash, status ok and existing outputs is *skipped*; a clip that failed
  on bad input with the same hash is not retried (it would fail the same way).
  A run with nothing to do never starts Dask.
* Outputs are written atomically (temporary name, then rename) by this process,
  and each finished clip is appended to ``OUT/.manifest-journal.jsonl`` right
  after its files, so a run killed with ``kill -9`` loses at most the clips in
  flight; the next run finishes the rest. ``manifest.jsonl`` and ``index.html``
  are rewritten (atomically) at the end of every run.
* Workers get the clip's *bytes*, not its path, and return the image and
  sidecar, so an external Dask cluster needs no shared file system. A bad clip
  is a ``failed`` record with its one-line message; a worker that dies on a clip
  makes that clip ``failed`` (Dask's ``KilledWorker``) instead of a hang.
* ``OUT/.archive.lock`` (flock) keeps two runs from writing one OUT at once.
* Local workers are single-threaded processes, one per core, llvmpipe's threads
  shared out between them; each keeps one renderer (one GL context) for all its clips.

Dask, Pillow and the renderer are imported only inside the functions that need
them; importing this module costs nothing beyond the standard library.
"""

from __future__ import annotations

import hashlib
import html
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

from .errors import KaiharaError, UsageError
from .fsutil import atomic_write_bytes, atomic_write_text

__all__ = [
    "ClipSource",
    "ArchiveResult",
    "discover",
    "clip_hash",
    "run_archive",
    "render_index",
    "MANIFEST",
    "INDEX",
]

MANIFEST = "manifest.jsonl"
INDEX = "index.html"
JOURNAL = ".manifest-journal.jsonl"
LOCK = ".archive.lock"
#: Bumped when the archive's own outputs change shape (part of every hash).
ARCHIVE_FORMAT = 1
#: Thumbnails for the index are the sheet scaled down to this width (pixels).
THUMB_WIDTH = 360


# --- discovery ------------------------------------------------------------------

@dataclass(frozen=True)
class ClipSource:
    """One motion found under SRC.

    source : path relative to SRC, '/'-separated (the clip's identity in the manifest).
    motion : absolute path of the motion file.
    skeleton : absolute path of its skeleton (``.amc``), or None (``.bvh``, or not found).
    skeleton_error : why a needed skeleton is missing (then the clip fails without rendering).
    stem : output base name relative to OUT (``sub/02_01`` → ``sub/02_01.png`` ...).
    """

    source: str
    motion: Path
    skeleton: Path | None
    skeleton_error: str | None
    stem: str


def discover(src, exclude=None) -> list[ClipSource]:
    """Every motion under ``src`` (sorted), skipping hidden entries and ``exclude``."""
    from .io import MOTION_SUFFIXES

    src = Path(src).resolve()
    exclude = None if exclude is None else Path(exclude).resolve()
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(src):
        here = Path(dirpath)
        # Never descend into OUT when it sits inside SRC, nor into hidden folders.
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and (here / d) != exclude)
        for name in sorted(filenames):
            if not name.startswith(".") and Path(name).suffix.lower() in MOTION_SUFFIXES:
                found.append(here / name)
    # Two motions with one stem in one folder (02_01.amc + 02_01.bvh) keep their suffix.
    stems: dict[tuple, int] = {}
    for p in found:
        key = (p.parent, p.stem.lower())
        stems[key] = stems.get(key, 0) + 1
    clips = []
    for p in found:
        rel = p.relative_to(src)
        base = p.name if stems[(p.parent, p.stem.lower())] > 1 else p.stem
        skeleton, why = _companion(p)
        clips.append(ClipSource(
            source=rel.as_posix(),
            motion=p,
            skeleton=skeleton,
            skeleton_error=why,
            stem=(rel.parent / base).as_posix(),
        ))
    return clips


def _companion(motion: Path) -> tuple[Path | None, str | None]:
    """The skeleton file a motion needs, resolved by the reader's own rule."""
    if motion.suffix.lower() != ".amc":
        return None, None
    from .io.asfamc import find_skeleton, skeleton_candidates

    try:
        return find_skeleton(motion).resolve(), None
    except KaiharaError:
        names = [p.name for p in reversed(skeleton_candidates(motion))]
        return None, (f"{motion.name}: no skeleton: put {' or '.join(names)} "
                      f"in the same folder as the motion")


# --- hashing --------------------------------------------------------------------

def _options_key(scene, backend: str | None) -> dict:
    """Everything besides the input files that changes a clip's outputs."""
    from . import __version__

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
    for part in (motion, skeleton or b"", json.dumps(options, sort_keys=True).encode()):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def _read_inputs(clip: ClipSource) -> tuple[bytes, bytes | None]:
    try:
        motion = clip.motion.read_bytes()
        skeleton = None if clip.skeleton is None else clip.skeleton.read_bytes()
    except OSError as exc:
        raise _Unreadable(f"{clip.source}: cannot read: {exc.strerror or exc}") from None
    return motion, skeleton


class _Unreadable(Exception):
    pass


# --- the task that runs on a worker --------------------------------------------

@dataclass(frozen=True)
class _Task:
    """What a worker needs for one clip (picklable, no paths of this machine)."""

    source: str
    motion_name: str
    skeleton_name: str | None
    hash: str
    backend: str | None
    version: str


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def render_task(task: _Task, motion: bytes, skeleton: bytes | None, scene=None,
                summarize=None) -> dict:
    """Summarise one clip from its bytes; never raises for a bad clip.

    Runs in a Dask worker (or in-process for the benchmark baseline). The files
    go to a private temporary folder under their own names so that readers'
    messages name the user's file (``02_01.amc:1187: ...``). ``scene`` is a
    resolved :class:`~kaihara_kf.scenes.Scene` (shipped whole: workers need no
    scene file).
    """
    import socket
    import tempfile

    from . import __version__

    t0, c0 = time.perf_counter(), time.process_time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    base = {"hash": task.hash, "worker": worker}
    if task.version != __version__:
        return {**base, "status": "failed", "error_kind": "setup", "seconds": 0.0,
                "error": f"worker runs kaihara_kf {__version__}, the client {task.version}: "
                         f"install the same version on every worker"}
    try:
        if summarize is None:
            from .pipeline import summarize
        with tempfile.TemporaryDirectory(prefix="kaihara-kf-") as tmp:
            mpath = Path(tmp) / task.motion_name
            mpath.write_bytes(motion)
            spath = None
            if skeleton is not None:
                spath = Path(tmp) / task.skeleton_name
                spath.write_bytes(skeleton)
            summary = summarize(mpath, spath, scene=scene, backend=task.backend)
        sidecar = dict(summary.sidecar)
        sidecar["source"] = task.source  # not the temporary path
        sidecar["archive"] = {"hash": task.hash, "version": __version__}
        png = bytes(summary.png)
        return {
            **base,
            "status": "ok",
            "error": None,
            "png": png,
            "thumb": _thumbnail(png, THUMB_WIDTH),
            # as pipeline.write_summary writes it
            "sidecar": json.dumps(sidecar, indent=2, sort_keys=False, default=_json_default) + "\n",
            "clip": sidecar.get("clip"),
            "frames": sidecar.get("frames"),
            "fps": sidecar.get("fps"),
            "duration_s": sidecar.get("duration_s"),
            "keyframes": [int(k) for k in sidecar.get("keyframes", [])],
            "warnings": list(sidecar.get("warnings", [])),
            "seconds": round(time.perf_counter() - t0, 4),
            "cpu_seconds": round(time.process_time() - c0, 4),
        }
    except KaiharaError as exc:
        kind = "input"
        if type(exc).__name__ == "RenderBackendError":
            kind = "setup"  # the worker's GL, not the clip: retry next run
        return {**base, "status": "failed", "error_kind": kind, "error": str(exc),
                "seconds": round(time.perf_counter() - t0, 4)}
    except MemoryError:
        return {**base, "status": "failed", "error_kind": "internal",
                "error": f"{task.motion_name}: out of memory while rendering",
                "seconds": round(time.perf_counter() - t0, 4)}
    except Exception as exc:  # a bug on one clip must not stop the others
        if os.environ.get("KAIHARA_KF_DEBUG"):
            import traceback

            traceback.print_exc()  # to the worker's stderr
        return {**base, "status": "failed", "error_kind": "internal",
                "error": _one_line(f"{task.motion_name}: internal error: {type(exc).__name__}: {exc}"),
                "seconds": round(time.perf_counter() - t0, 4)}


def _json_default(obj):
    # numpy scalars/arrays that slipped into a sidecar
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def _thumbnail(png: bytes, width: int) -> bytes | None:
    """The sheet scaled to ``width`` as JPEG (None when the sheet is already that small).

    JPEG because a gallery of thousands of clips loads every thumbnail: a third
    to a fifth of the PNG's size at this scale.
    """
    import io

    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        if im.width <= width:
            return None
        height = max(1, round(im.height * width / im.width))
        small = im.convert("RGB").resize((width, height), Image.Resampling.LANCZOS, reducing_gap=2.0)
    buf = io.BytesIO()
    small.save(buf, format="JPEG", quality=85, optimize=True)
    return buf.getvalue()


# --- manifest -------------------------------------------------------------------

def _read_jsonl(path: Path) -> list[dict]:
    """Records of a JSONL file; a torn last line (killed writer) is ignored."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return []
    except (OSError, UnicodeDecodeError):
        return []
    out = []
    for line in text.splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("source"), str):
            out.append(rec)
    return out


def _previous(out: Path) -> dict[str, dict]:
    prev = {}
    for rec in _read_jsonl(out / MANIFEST) + _read_jsonl(out / JOURNAL):
        prev[rec["source"]] = rec  # the journal (later) wins
    return prev


def _reusable(rec: dict | None, digest: str, out: Path) -> bool:
    if not rec or rec.get("hash") != digest:
        return False
    if rec.get("status") in ("ok", "skipped"):
        outputs = rec.get("outputs") or {}
        return bool(outputs) and all((out / p).is_file() for p in outputs.values())
    # Bad input fails the same way again; crashes and setup errors are retried.
    return rec.get("status") == "failed" and rec.get("error_kind") == "input"


_RECORD_KEYS = ("source", "skeleton", "hash", "status", "error", "error_kind", "clip", "frames",
                "fps", "duration_s", "keyframes", "outputs", "seconds", "cpu_seconds", "worker", "warnings")


def _record(found: ClipSource, src: Path, /, **fields) -> dict:
    rec = dict.fromkeys(_RECORD_KEYS)
    rec["source"] = found.source
    rec["skeleton"] = None if found.skeleton is None else _rel(found.skeleton, src)
    rec["keyframes"] = []
    rec["outputs"] = {}
    rec["warnings"] = []
    rec.update(fields)
    return rec


def _rel(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


# --- progress -------------------------------------------------------------------

class _Progress:
    """A bar (tqdm) on a terminal, else a plain line every ``interval`` seconds."""

    def __init__(self, total: int, stream=None, interval: float = 10.0, tty: bool | None = None):
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.interval = interval
        self.t0 = self.last = time.monotonic()
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.bar = None
        if (isatty() if tty is None else tty) and total:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total, unit="clip", file=self.stream, dynamic_ncols=True,
                                smoothing=0.1, desc="archive")

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += bool(failed)
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.failed} failed", refresh=False)
            self.bar.update(1)
            return
        now = time.monotonic()
        if now - self.last >= self.interval or self.done == self.total:
            self.last = now
            print(self.line(), file=self.stream, flush=True)

    def line(self) -> str:
        elapsed = max(time.monotonic() - self.t0, 1e-9)
        rate = self.done / elapsed
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        return (f"archive: {self.done}/{self.total} clips, {self.failed} failed, "
                f"{rate:.2f} clips/s, ETA {_duration(eta)}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _duration(seconds: float) -> str:
    if seconds == float("inf"):
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


# --- the run --------------------------------------------------------------------

@dataclass
class ArchiveResult:
    """What a run did. ``exit_code``: 0 every clip ok/skipped, 3 some failed.

    ``rendered``: clips sent to the workers this run (ok or failed there).
    ``engine``: workers, slots, start-up seconds and address of the Dask cluster used.
    """

    out: Path
    index: Path
    manifest: Path
    records: list = field(default_factory=list)
    rendered: int = 0
    seconds: float = 0.0
    engine: dict = field(default_factory=dict)

    def count(self, status: str) -> int:
        return sum(1 for r in self.records if r["status"] == status)

    @property
    def exit_code(self) -> int:
        return 3 if self.count("failed") else 0


def run_archive(src, out, *, workers: int | None = None, scheduler: str | None = None,
                scene: str = "default", force: bool = False, backend: str | None = None,
                progress: bool = True, progress_stream=None, progress_interval: float = 10.0,
                summarize=None) -> ArchiveResult:
    """Summarise every clip under ``src`` into ``out``; see the module docstring.

    ``workers``: local worker processes (default: one per core); ``scheduler``: the
    address of an existing Dask scheduler instead. ``backend``: osmesa (default),
    egl or fake (no GL, for tests); each worker process keeps its own renderer
    (the pipeline's per-process cache). ``summarize`` is for tests: a picklable
    stand-in for :func:`kaihara_kf.pipeline.summarize`.
    """
    t_start = time.perf_counter()
    src_p, out_p = Path(src), Path(out)
    if not src_p.is_dir():
        raise UsageError(f"{src}: not a folder (SRC must be the folder to walk)")
    if workers is not None and scheduler is not None:
        raise UsageError("give either --workers (local cluster) or --scheduler (existing cluster), not both")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    from .rendering import BACKENDS

    if backend is not None and backend not in BACKENDS:
        raise UsageError(f"unknown render backend '{backend}'; choose one of {', '.join(BACKENDS)}")
    src_p = src_p.resolve()
    out_p = out_p.resolve()
    if out_p == src_p:
        raise UsageError("OUT must differ from SRC")
    if out_p.exists() and not out_p.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    scene_obj = _resolve_scene(scene)
    clips = discover(src_p, exclude=out_p)
    if not clips:
        from .io import MOTION_SUFFIXES

        raise UsageError(f"{src}: no motion files ({', '.join(MOTION_SUFFIXES)}) found")

    out_p.mkdir(parents=True, exist_ok=True)
    with _Lock(out_p / LOCK):
        _remove_stale_parts(out_p)
        options = _options_key(scene_obj, backend)
        from . import __version__

        prev = {} if force else _previous(out_p)
        records: dict[str, dict] = {}
        todo: list[tuple[ClipSource, str, int]] = []
        for clip in clips:
            try:
                motion, skeleton = _read_inputs(clip)
            except _Unreadable as exc:
                records[clip.source] = _record(clip, src_p, status="failed", error=str(exc),
                                               error_kind="input", seconds=0.0)
                continue
            digest = clip_hash(motion, skeleton, options)
            old = prev.get(clip.source)
            if _reusable(old, digest, out_p):
                carried = {k: old.get(k) for k in _RECORD_KEYS}
                if carried["status"] == "ok":
                    carried["status"] = "skipped"
                carried["seconds"] = 0.0
                records[clip.source] = carried
            elif clip.skeleton_error:
                records[clip.source] = _record(clip, src_p, hash=digest, status="failed",
                                               error=clip.skeleton_error, error_kind="input",
                                               seconds=0.0)
            else:
                todo.append((clip, digest, len(motion)))
        # Longest first: the big clips do not end up alone at the tail of the run.
        todo.sort(key=lambda t: (-t[2], t[0].source))

        stream = progress_stream or sys.stderr
        if progress:
            print(f"archive: {len(clips)} clips under {src_p}, {len(todo)} to render",
                  file=stream, flush=True)
        bar = _Progress(len(todo), stream, progress_interval) if progress and todo else None
        engine: dict = {}
        journal = None
        try:
            if todo:
                journal = open(out_p / JOURNAL, "a", encoding="utf-8")
                tasks = [(_Task(source=c.source, motion_name=c.motion.name,
                                skeleton_name=None if c.skeleton is None else c.skeleton.name,
                                hash=d, backend=backend,
                                version=__version__), c) for c, d, _ in todo]

                def finished(clip: ClipSource, result: dict) -> None:
                    rec = _store(clip, result, src_p, out_p)
                    records[clip.source] = rec
                    journal.write(json.dumps(rec) + "\n")
                    journal.flush()
                    os.fsync(journal.fileno())
                    if bar is not None:
                        bar.update(rec["status"] == "failed")

                engine = _run_dask(tasks, finished, workers=workers, scheduler=scheduler,
                                   scene=scene_obj, summarize=summarize)
        except KeyboardInterrupt:
            if bar is not None:
                bar.close()
                bar = None
            if progress:
                print(f"archive: interrupted after {len(records)} of {len(clips)} clips; "
                      f"run the same command again to finish the rest", file=stream, flush=True)
            raise
        finally:
            if bar is not None:
                bar.close()
            if journal is not None:
                journal.close()

        ordered = [records[c.source] for c in clips if c.source in records]
        manifest = out_p / MANIFEST
        atomic_write_text(manifest, "".join(json.dumps(r) + "\n" for r in ordered))
        index = out_p / INDEX
        atomic_write_text(index, render_index(ordered, title=src_p.name, scene=scene, version=__version__))
        # The manifest now holds everything the journal did.
        (out_p / JOURNAL).unlink(missing_ok=True)

    result = ArchiveResult(out=out_p, index=index, manifest=manifest, records=ordered,
                           rendered=len(todo), seconds=time.perf_counter() - t_start, engine=engine)
    if progress:
        print(f"archive: {len(ordered)} clips: {result.count('ok')} rendered, "
              f"{result.count('skipped')} up to date, {result.count('failed')} failed "
              f"in {result.seconds:.1f} s", file=stream, flush=True)
    return result


def _resolve_scene(scene: str):
    """Load the preset here: a bad one is exit 2 before any work, and workers get it whole."""
    from .scenes import load_scene

    return load_scene(scene)


def _store(clip: ClipSource, result: dict, src: Path, out: Path) -> dict:
    """Write a finished clip's files (atomically) and return its manifest record."""
    fields = {k: result.get(k) for k in _RECORD_KEYS if k in result}
    if result.get("status") != "ok":
        return _record(clip, src, **fields)
    outputs = {"sheet": f"{clip.stem}.png", "json": f"{clip.stem}.json"}
    thumb = result.get("thumb")
    outputs["thumb"] = f"{clip.stem}.thumb.jpg" if thumb else outputs["sheet"]
    if thumb:
        atomic_write_bytes(out / outputs["thumb"], thumb)
    atomic_write_bytes(out / outputs["sheet"], result["png"])
    # The sidecar last: its presence means the clip's files are complete.
    atomic_write_text(out / outputs["json"], result["sidecar"])
    return _record(clip, src, outputs=outputs, **fields)


def _remove_stale_parts(out: Path) -> None:
    """Temporary files a killed run left behind (fsutil's ``.NAME.*.part``)."""
    for dirpath, _dirs, files in os.walk(out):
        for name in files:
            if name.startswith(".") and name.endswith(".part"):
                try:
                    os.unlink(os.path.join(dirpath, name))
                except OSError:
                    pass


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
        self.fh = open(self.path, "a")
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


# --- Dask -----------------------------------------------------------------------

def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _run_dask(tasks, finished, *, workers, scheduler, scene, summarize) -> dict:
    """Run ``tasks`` on a local or remote Dask cluster, calling ``finished`` per clip."""
    import logging

    try:
        import dask
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise UsageError("the archive command needs Dask: pip install 'kaihara_kf[archive]'") from None

    t0 = time.perf_counter()
    cluster = None
    # A clip that kills its worker is retried once elsewhere (the death may have been
    # a bystander's), then reported failed; Dask's default is 3 retries.
    settings = {"distributed.scheduler.allowed-failures": 1}
    with dask.config.set(settings):
        if scheduler:
            _probe(scheduler)
            try:
                client = Client(scheduler, timeout=10, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"cannot reach the Dask scheduler at {scheduler} ({_one_line(exc)}); "
                                 f"start one with `dask scheduler` or leave out --scheduler") from None
            try:
                client.wait_for_workers(1, timeout=60)
            except (OSError, TimeoutError):
                client.close()
                raise UsageError(f"the Dask scheduler at {scheduler} has no workers; "
                                 f"start some with `dask worker {scheduler}`") from None
        else:
            n = min(workers or default_workers(), len(tasks))
            env = {}
            # llvmpipe (OSMesa) starts one render thread per core in every worker: share
            # the cores out instead (one each by default; all of them for --workers 1).
            if "LP_NUM_THREADS" not in os.environ:
                env["LP_NUM_THREADS"] = str(max(1, default_workers() // n))
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=None, memory_limit=0,
                                   silence_logs=logging.ERROR, env=env)
            client = Client(cluster, set_as_default=False)
        try:
            info = client.scheduler_info()
            slots = sum(w.get("nthreads", 1) for w in info["workers"].values()) or 1
            t_ready = time.perf_counter()
            pending = list(reversed(tasks))  # pop() takes the longest first
            in_flight = {}
            ac = as_completed(loop=client.loop)
            window = max(4, 2 * slots)  # bounded: never all clips' bytes in memory

            def submit_next():
                task, clip = pending.pop()
                try:
                    motion, skeleton = _read_inputs(clip)
                except _Unreadable as exc:
                    finished(clip, {"status": "failed", "error": str(exc), "error_kind": "input",
                                    "hash": task.hash, "seconds": 0.0})
                    return
                fut = client.submit(render_task, task, motion, skeleton, scene, summarize, key=f"clip-{task.hash[:20]}-{len(pending)}",
                                    pure=False)
                in_flight[fut.key] = (task, clip)
                ac.add(fut)

            while pending and len(in_flight) < window:
                submit_next()
            while in_flight:
                fut = next(ac)
                task, clip = in_flight.pop(fut.key)
                try:
                    result = fut.result()
                except Exception as exc:  # KilledWorker, unpicklable worker state, ...
                    result = {"status": "failed", "hash": task.hash, "seconds": None,
                              "error_kind": "crash", "error": _crash_message(task, exc)}
                fut.release()
                finished(clip, result)
                while pending and len(in_flight) < window:
                    submit_next()
            return {"workers": len(info["workers"]), "slots": slots,
                    "startup_s": round(t_ready - t0, 3),
                    "address": info.get("address")}
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def _probe(address: str) -> None:
    """Refused connections fail now, not after Dask's 10 s of retries."""
    import socket

    scheme, _, rest = address.rpartition("://")
    if scheme not in ("", "tcp"):
        return  # tls://, ucx://, ...: let Dask handle them
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"--scheduler {address}: expected tcp://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
    except OSError as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {address} ({exc.strerror or exc}); "
                         f"start one with `dask scheduler` or leave out --scheduler") from None


def _crash_message(task: _Task, exc: BaseException) -> str:
    name = type(exc).__name__
    if name == "KilledWorker":
        return f"{task.motion_name}: the worker process died while rendering this clip (KilledWorker)"
    return _one_line(f"{task.motion_name}: the worker failed: {name}: {exc}")


# --- index page -----------------------------------------------------------------

_CSS = """
body{font:14px/1.4 system-ui,sans-serif;margin:1.5em;background:#fafafa;color:#222}
h1{font-size:1.4em;margin:0 0 .2em}h2{font-size:1.1em;margin:1.4em 0 .5em;border-bottom:1px solid #ddd}
.summary{color:#555;margin:0 0 1em}.summary b{color:#222}
#filter{font:inherit;padding:.3em .5em;width:20em;margin-bottom:.5em}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(240px,1fr));gap:12px}
figure.clip{margin:0;background:#fff;border:1px solid #ddd;border-radius:6px;overflow:hidden}
figure.clip img{display:block;width:100%;height:200px;object-fit:contain;background:#f3f2ee}
figure.clip img.broken{background:#fdd}
figcaption{padding:.4em .6em}.name{font-weight:600;word-break:break-all}
.meta{color:#666;font-size:.9em}.links a{margin-right:.8em}
table.failures{border-collapse:collapse;width:100%;background:#fff}
table.failures td{border:1px solid #e3c0c0;padding:.3em .5em;vertical-align:top}
table.failures td.msg{font-family:ui-monospace,monospace;white-space:pre-wrap;word-break:break-word}
.failed{color:#b00}
"""

# Filtering is optional sugar: the page is complete without JavaScript.
_JS = """
document.getElementById('filter').addEventListener('input', function (e) {
  var q = e.target.value.toLowerCase();
  document.querySelectorAll('figure.clip').forEach(function (f) {
    f.style.display = f.dataset.name.indexOf(q) >= 0 ? '' : 'none';
  });
});
"""


def _href(path: str) -> str:
    return html.escape(quote(path), quote=True)


def render_index(records: list[dict], *, title: str = "archive", scene: str = "default",
                 version: str = "") -> str:
    """The gallery page: relative links only, so it works opened from disk."""
    e = html.escape
    good = [r for r in records if r["status"] in ("ok", "skipped") and r.get("outputs")]
    bad = [r for r in records if r["status"] == "failed"]
    groups: dict[str, list[dict]] = {}
    for r in good:
        folder = r["source"].rsplit("/", 1)[0] if "/" in r["source"] else ""
        groups.setdefault(folder, []).append(r)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{e(title)} — kaihara-kf archive</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        f'<p class="summary"><b id="n-clips">{len(records)}</b> clips · '
        f'<b id="n-ok">{len(good)}</b> summarised · '
        f'<b id="n-failed" class="{"failed" if bad else ""}">{len(bad)}</b> failed · '
        f"scene {e(scene)} · kaihara-kf {e(version)}</p>",
    ]
    if bad:
        parts.append(f'<p><a href="#failures" class="failed">{len(bad)} failed clip(s) listed below</a></p>')
    parts.append('<input id="filter" type="search" placeholder="filter by name" aria-label="filter clips">')
    for folder in sorted(groups):
        if folder:
            parts.append(f"<h2>{e(folder)}/</h2>")
        parts.append('<div class="grid">')
        for r in groups[folder]:
            out = r["outputs"]
            name = r.get("clip") or r["source"].rsplit("/", 1)[-1]
            frames = r.get("frames")
            dur = r.get("duration_s")
            meta = []
            if frames is not None:
                meta.append(f"{int(frames)} frames")
            if dur is not None:
                meta.append(f"{float(dur):.2f} s")
            meta.append(f"{len(r.get('keyframes') or [])} keyframes")
            parts.append(
                f'<figure class="clip" data-name="{e(r["source"].lower(), quote=True)}">'
                f'<a href="{_href(out["sheet"])}"><img src="{_href(out.get("thumb", out["sheet"]))}" '
                f'alt="{e(name, quote=True)}" loading="lazy" onerror="this.classList.add(\'broken\')"></a>'
                f'<figcaption><div class="name" title="{e(r["source"], quote=True)}">{e(name)}</div>'
                f'<div class="meta">{" · ".join(meta)}</div>'
                f'<div class="links"><a href="{_href(out["sheet"])}">sheet</a>'
                f'<a href="{_href(out["json"])}">JSON</a></div></figcaption></figure>'
            )
        parts.append("</div>")
    if bad:
        parts.append(f'<h2 id="failures" class="failed">Failed ({len(bad)})</h2>')
        parts.append('<table class="failures"><tbody>')
        for r in bad:
            parts.append(f'<tr class="failure"><td class="src">{e(r["source"])}</td>'
                         f'<td class="msg">{e(r.get("error") or "unknown error")}</td></tr>')
        parts.append("</tbody></table>")
    parts.append(f"<script>{_JS}</script></body></html>")
    return "\n".join(parts) + "\n"
