"""The body of one render worker process: a :class:`Job` in, a :class:`Result` out.

Workers are spawned processes (see :mod:`.pool`); everything here runs there, so a
crash in GL or a runaway job costs one process, never the server. The clip itself
is one call, :func:`kaihara_kf.pipeline.summarize_bytes` (or
:func:`~kaihara_kf.pipeline.analyze_bytes` for the keyframes alone), the same the
archive's workers make; results go through the one JSON encoder,
:func:`kaihara_kf.pipeline.jsonable`.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from typing import Any

from ..errors import KaiharaError
from ..options import describe
from ..pipeline import analyze_bytes, features_report, jsonable, keyframes_report, summarize_bytes
from ..render.backend import get_renderer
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
    #: the clip's content tags (kaihara_kf.content), for the PNG answer's header
    tags: tuple[str, ...] = ()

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
    # Make the GL context now, so a new worker's first request does not pay for it.
    # A failure here is not lost: the first job makes the renderer again and answers
    # with the error (503, render_unavailable).
    try:
        get_renderer()
    except (KaiharaError, ImportError, OSError):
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


def _error_result(exc: Exception) -> Result:
    if isinstance(exc, KaiharaError):
        # The option that would fix it, said as a field (fps=); one the service does not offer, left out.
        return Result.failure(exc.http_status, exc.outcome, describe(exc, "service"))
    return Result.failure(500, "internal_error", f"{type(exc).__name__}: {exc}"[:500])


def run_job(job: Job) -> Result:
    """Read, analyse and (for summaries) render one upload; every failure becomes a Result."""
    t0 = time.perf_counter()
    try:
        if job.hook:
            _run_hook(job.hook)
        sk = job.skeleton
        # Names in messages are the client's; max_frames is applied while parsing (a ReadLimitError, 413).
        upload: dict[str, Any] = dict(skeleton=None if sk is None else sk.data, skeleton_name=None if sk is None else sk.filename,
                      options=job.options, max_frames=job.max_frames)
        if job.op == "keyframes":
            report = jsonable(keyframes_report(analyze_bytes(job.motion.data, job.motion.filename, **upload)))
            return Result(ok=True, body=report, keyframes=_keys(report), tags=_tags(report),
                          seconds=time.perf_counter() - t0)
        summary = summarize_bytes(job.motion.data, job.motion.filename, **upload)
        # The CLI's sidecar (keyframe report, camera, scene, tiles) plus the features.
        body = jsonable({**summary.sidecar, "features": features_report(summary.analysis)})
        body.setdefault("camera", None)
        png: bytes | None
        keys, tags, png = _keys(body), _tags(body), bytes(summary.png)
        if job.op == "summary" and job.options.format == "png":
            body = None
        elif job.op == "summary":
            png = None
        return Result(ok=True, png=png, body=body, keyframes=keys, tags=tags, seconds=time.perf_counter() - t0)
    except Exception as exc:  # every failure becomes an answer; the worker lives on
        return _error_result(exc)


def _keys(report: dict) -> tuple[int, ...]:
    return tuple(int(k) for k in report["keyframes"])


def _tags(report: dict) -> tuple[str, ...]:
    return tuple(str(t) for t in (report.get("content") or {}).get("tags", ()))
