"""The body of one render worker process: a :class:`Job` in, a :class:`Result` out.

Workers are spawned processes (see :mod:`.pool`); everything here runs there, so a
crash in GL or a runaway job costs one process, never the server.
"""

from __future__ import annotations

import math
import os
import signal
import time
from dataclasses import dataclass

from .options import JobOptions
from .upload import UploadedFile

__all__ = ["Job", "Result", "worker_main", "run_job"]


@dataclass(frozen=True)
class Job:
    """One request's work.

    op : 'keyframes' (report only), 'summary' (png or json by ``options.format``) or
        'page' (png and json, for the upload page).
    """

    op: str
    motion: UploadedFile
    skeleton: UploadedFile | None
    options: JobOptions
    max_frames: int
    hook: str | None = None


@dataclass(frozen=True)
class Result:
    """A job's answer. ``ok``: ``png`` and/or ``body`` (JSON-able); else status/error/detail."""

    ok: bool
    status: int = 200
    error: str = ""
    detail: str = ""
    png: bytes | None = None
    body: dict | None = None
    keyframes: tuple[int, ...] = ()
    seconds: float = 0.0

    @classmethod
    def failure(cls, status: int, error: str, detail: str) -> "Result":
        return cls(ok=False, status=status, error=error, detail=" ".join(str(detail).split()))


def worker_main(conn, warm: bool) -> None:
    """Loop of one worker process: receive a :class:`Job`, send back a :class:`Result`."""
    # Ctrl-C and SIGTERM reach the whole process group; the server decides when workers
    # stop (after the requests in flight are answered).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if warm:
        _warm_up()
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(run_job(job))


def _warm_up() -> None:
    # Import the stages and make the GL context now, so a new worker's first request
    # does not pay for it; failures surface (as errors) at the first job instead.
    try:
        from .. import pipeline  # noqa: F401
        from ..features import compute_features  # noqa: F401
        from ..kinematics import forward_kinematics  # noqa: F401
        from ..render.backend import get_renderer

        get_renderer()
    except Exception:
        pass


def _run_hook(hook: str) -> None:
    """Test-only misbehaviour; jobs carry a hook only from an app built with test_hooks."""
    if hook == "exit":
        os._exit(3)
    if hook == "segv":
        os.kill(os.getpid(), signal.SIGSEGV)
    if hook.startswith("sleep:"):
        time.sleep(float(hook.split(":", 1)[1]))
    if hook == "raise":
        raise RuntimeError("test hook")


def _features_summary(analysis) -> dict:
    feats = analysis.features
    v = feats.values
    mins, maxs, means = v.min(axis=0), v.max(axis=0), v.mean(axis=0)
    return {
        "ground_m": round(float(feats.ground), 6),
        "units": "m",
        "features": {
            name: {"min": round(float(lo), 6), "max": round(float(hi), 6), "mean": round(float(mu), 6)}
            for name, lo, hi, mu in zip(feats.names, mins, maxs, means)
        },
    }


def _jsonable(value):
    """Sidecar values made JSON-safe (numpy scalars/arrays to Python)."""
    import numpy as np

    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _error_result(exc: Exception) -> Result:
    from ..errors import KaiharaError

    if isinstance(exc, KaiharaError):
        return Result.failure(exc.http_status, exc.outcome, str(exc))
    return Result.failure(500, "internal_error", f"{type(exc).__name__}: {exc}"[:500])


def run_job(job: Job) -> Result:
    """Read, analyse and (for summaries) render one upload; every failure becomes a Result."""
    t0 = time.perf_counter()
    try:
        if job.hook:
            _run_hook(job.hook)
        clip = _read(job)  # max_frames is applied while parsing (a ReadLimitError, 413)
        from ..pipeline import analyze, keyframes_report

        opts = job.options
        analysis = analyze(clip, **opts.select_kwargs())
        report = _jsonable(keyframes_report(analysis))
        keys = tuple(int(k) for k in report["keyframes"])
        if job.op == "keyframes":
            return Result(ok=True, body=report, keyframes=keys, seconds=time.perf_counter() - t0)
        from ..pipeline import render_analysis

        summary = render_analysis(analysis, scene=opts.scene, layout=opts.layout, view=opts.view, trails=opts.trails,
                                  ghosts=opts.ghosts)
        # The CLI's sidecar (keyframe report, camera, scene, tiles) plus the features.
        body = _jsonable(dict(summary.sidecar))
        body["features"] = _features_summary(analysis)
        body.setdefault("camera", None)
        png = bytes(summary.png)
        if job.op == "summary" and opts.format == "png":
            body = None
        elif job.op == "summary":
            png = None
        return Result(ok=True, png=png, body=body, keyframes=keys, seconds=time.perf_counter() - t0)
    except Exception as exc:  # every failure becomes an answer; the worker lives on
        return _error_result(exc)


def _read(job: Job):
    """The clip of an upload, straight from its bytes; names in messages are the client's."""
    from ..io import ReadOptions, read_motion_bytes

    sk = job.skeleton
    options = ReadOptions(**job.options.read_kwargs(), max_frames=job.max_frames)
    return read_motion_bytes(job.motion.data, job.motion.filename, skeleton=None if sk is None else sk.data,
                             skeleton_name=None if sk is None else sk.filename, options=options)
