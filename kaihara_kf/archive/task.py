"""The work for one clip, as it runs on a Dask worker: bytes in, image and sidecar out.

:func:`render_task` never raises for a bad clip: every failure is a
:class:`ClipResult` with ``status='failed'``, a one-line ``error`` (an option that
would fix it said the archive's way: ``--fps or 'fps = ...' in kaihara.toml``) and
an ``error_kind`` that is the error class's own ``outcome`` attribute
(:mod:`kaihara_kf.errors`); whether the next run retries it is the class's
``retryable`` (the worker's side failed, e.g. no OpenGL: retry; the input's: not
until the files change).

The clip itself is one call, :func:`kaihara_kf.pipeline.summarize_bytes`, the same
the service's workers make. Pillow (the thumbnail) is imported inside the function
that uses it: heavy, and needed on workers only.
"""

from __future__ import annotations

import io
import os
import socket
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from .. import __version__
from ..errors import KaiharaError
from ..options import RequestOptions, describe
from ..content import content_report
from ..pipeline import analyze_bytes, jsonable, sidecar_json, summarize_bytes
from .settings import shown_options
from ..render.backend import get_renderer

if TYPE_CHECKING:
    from .storage import Location

__all__ = ["ClipJob", "ClipResult", "render_task", "summarise_bytes", "thumbnail", "THUMB_WIDTH"]

#: Thumbnails for the index are the sheet scaled down to this width (pixels).
THUMB_WIDTH = 360


@dataclass(frozen=True)
class ClipJob:
    """What a worker needs for one clip besides its bytes (picklable, no paths of this machine).

    source : the clip's path relative to SRC (goes into the sidecar).
    motion_name, skeleton_name : file names the readers' messages use (``02_01.amc:1187: ...``).
    hash : the clip's hash (see :func:`kaihara_kf.archive.clip_hash`).
    backend : render backend (osmesa, egl, fake) or None for the default.
    version : the client's kaihara_kf version; a worker of another version refuses.
    options : reader and selection options (command line and kaihara.toml).
    max_bytes : largest motion or skeleton read (the client checked it too).
    max_frames : longest clip read, or None for no bound.
    content_only : analyse only, for the clip's content (its images are up to date; see
        :func:`content_task`).
    source_store, motion_key, skeleton_key : SRC in object storage: where the worker reads
        the clip itself (the client sends no bytes); a skeleton named on the client's
        command line still comes as bytes.
    out_store, stem : OUT in object storage: the worker writes the clip's files there
        (``<stem>.png`` ..., the sidecar last) and returns none of their bytes.
    """

    source: str
    motion_name: str
    skeleton_name: str | None
    hash: str
    backend: str | None
    version: str
    options: RequestOptions = field(default_factory=RequestOptions)
    max_bytes: int | None = None
    max_frames: int | None = None
    content_only: bool = False
    source_store: Location | None = None  # storage.Location (its repr is the URL only: no credentials)
    motion_key: str | None = None
    skeleton_key: str | None = None
    out_store: Location | None = None
    stem: str | None = None


@dataclass(frozen=True)
class ClipResult:
    """What a worker returns for one clip.

    status : 'ok' or 'failed'; png, thumb (JPEG or None) and sidecar (JSON text) only when ok.
    error, error_kind, retry : see :class:`kaihara_kf.archive.manifest.ManifestRecord`.
    keyframes : (K,) frame numbers; the other fields are copied from the sidecar.
    content : the sidecar's ``content`` (tags, measures, descriptor); a ``content_only`` job
        returns it alone (no image, no sidecar).
    outputs : when the worker wrote the files itself (OUT in object storage), the manifest's
        ``outputs`` (key -> path relative to OUT), and png, thumb, extras are left empty.
    """

    hash: str
    status: str
    worker: str | None = None
    seconds: float | None = None
    cpu_seconds: float | None = None
    error: str | None = None
    error_kind: str | None = None
    retry: bool | None = None
    png: bytes | None = field(default=None, repr=False)
    thumb: bytes | None = field(default=None, repr=False)
    sidecar: str | None = field(default=None, repr=False)
    #: gallery extras: (file suffix, ``outputs`` key, bytes), written as ``<stem>.<suffix>``
    extras: tuple[tuple[str, str, bytes], ...] = field(default=(), repr=False)
    clip: str | None = None
    frames: int | None = None
    fps: float | None = None
    duration_s: float | None = None
    keyframes: tuple[int, ...] = ()
    warnings: tuple[str, ...] = ()
    content: dict | None = field(default=None, repr=False)
    content_only: bool = False
    outputs: dict = field(default_factory=dict)


def failed(hash_: str, error: str, kind: str, *, retry: bool, seconds: float | None = 0.0,
           worker: str | None = None) -> ClipResult:
    return ClipResult(hash=hash_, status="failed", error=_one_line(error), error_kind=kind, retry=retry,
                      seconds=seconds, worker=worker)


def _one_line(text) -> str:
    return " ".join(str(text).split())


def summarise_bytes(job: ClipJob, motion: bytes, skeleton: bytes | None, scene):
    """Read the clip from its bytes, analyse and render it: a :class:`kaihara_kf.pipeline.Summary`.

    The default ``work`` of :func:`render_task` (tests stand in for it).
    """
    return summarize_bytes(motion, job.motion_name, skeleton=skeleton, skeleton_name=job.skeleton_name,
                           options=job.options, scene=scene, renderer=get_renderer(job.backend),
                           max_bytes=job.max_bytes, max_frames=job.max_frames)


def render_task(job: ClipJob, motion: bytes, skeleton: bytes | None, scene: object = None,
                work: Callable | None = None) -> ClipResult:
    """Summarise one clip from its bytes; never raises for a bad clip.

    Runs in a Dask worker (or in-process for the benchmark baseline). ``scene`` is
    a resolved :class:`~kaihara_kf.render.scenes.Scene` (shipped whole: workers need no
    scene file); ``work`` stands in for :func:`summarise_bytes` in tests.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    worker = f"{socket.gethostname()}:{os.getpid()}"

    def seconds():
        return round(time.perf_counter() - t0, 4)

    if job.version != __version__:
        return failed(job.hash, f"worker runs kaihara_kf {__version__}, the client {job.version}: "
                                f"install the same version on every worker", "version_mismatch",
                      retry=True, worker=worker)
    try:
        motion, skeleton = _inputs(job, motion, skeleton)
        if job.content_only:
            return content_task(job, motion, skeleton, started=(t0, c0), worker=worker)
        summary = (work or summarise_bytes)(job, motion, skeleton, scene)
        sidecar = dict(summary.sidecar)
        sidecar["source"] = job.source  # the path under SRC, not the reader's
        sidecar["archive"] = {"hash": job.hash, "version": __version__}
        if job.options.to_dict():
            sidecar["archive"]["options"] = shown_options(job.options)
        png = bytes(summary.png)
        extras, extra_fields = gallery_extras(summary, job, scene)
        sidecar.update(extra_fields)
        result = ClipResult(
            hash=job.hash, status="ok", worker=worker,
            png=png, thumb=thumbnail(png, THUMB_WIDTH, getattr(summary, "rgb", None)), extras=extras,
            sidecar=sidecar_json(sidecar),  # as pipeline.write_summary writes it
            clip=sidecar.get("clip"), frames=sidecar.get("frames"), fps=sidecar.get("fps"),
            duration_s=sidecar.get("duration_s"),
            keyframes=tuple(int(k) for k in sidecar.get("keyframes", [])),
            warnings=tuple(str(w) for w in sidecar.get("warnings", [])),
            content=sidecar.get("content"),
        )
        if job.out_store is not None:
            result = _write_to_store(job, result)
        return replace(result, seconds=seconds(), cpu_seconds=round(time.process_time() - c0, 4))
    except _Failed as exc:
        return replace(exc.result, seconds=seconds(), worker=worker)
    except KaiharaError as exc:
        return failed(job.hash, describe(exc, "archive"), exc.outcome, retry=exc.retryable, seconds=seconds(),
                      worker=worker)
    except MemoryError:
        return failed(job.hash, f"{job.motion_name}: out of memory while rendering", "out_of_memory",
                      retry=True, seconds=seconds(), worker=worker)
    except Exception as exc:  # a bug on one clip must not stop the others
        if os.environ.get("KAIHARA_KF_DEBUG"):
            traceback.print_exc()  # to the worker's stderr
        return failed(job.hash, f"{job.motion_name}: internal error: {type(exc).__name__}: {exc}",
                      "internal_error", retry=True, seconds=seconds(), worker=worker)


def content_task(job: ClipJob, motion: bytes, skeleton: bytes | None, *, started: tuple[float, float],
                 worker: str) -> ClipResult:
    """The clip's content alone: read and analyse with the clip's options, no rendering.

    For a clip whose images are up to date but whose record lacks content (an archive
    made before tags existed, or under other rules): the same analysis as the
    render's, so tags and descriptor describe the frames the sheet shows.
    """
    t0, c0 = started
    analysis = analyze_bytes(motion, job.motion_name, skeleton=skeleton, skeleton_name=job.skeleton_name,
                             options=job.options, max_bytes=job.max_bytes, max_frames=job.max_frames)
    return ClipResult(hash=job.hash, status="ok", worker=worker, content=jsonable(content_report(analysis)),
                      content_only=True, seconds=round(time.perf_counter() - t0, 4),
                      cpu_seconds=round(time.process_time() - c0, 4))
class _Failed(Exception):
    """A clip that failed on the worker's side of storage (its result already made)."""

    def __init__(self, result: ClipResult):
        self.result = result


def _inputs(job: ClipJob, motion: bytes | None, skeleton: bytes | None) -> tuple[bytes, bytes | None]:
    """The clip's bytes: sent with the job, or read here from SRC in object storage."""
    if job.source_store is None or motion is not None:
        assert motion is not None  # without a store the job carries the bytes
        return motion, skeleton
    from .storage import StorageUnreadable

    assert job.motion_key is not None  # set with source_store
    try:
        motion = job.source_store.read(job.motion_key, job.max_bytes, job.source)
        if skeleton is None and job.skeleton_key:
            skeleton = job.source_store.read(job.skeleton_key, job.max_bytes, job.skeleton_key)
    except StorageUnreadable as exc:
        raise _Failed(failed(job.hash, str(exc), "unreadable", retry=True)) from None
    except ImportError as exc:  # fsspec or the protocol's package missing on this worker
        raise _Failed(failed(job.hash, _storage_missing(job.source_store, exc), "storage_unavailable",
                             retry=True)) from None
    return motion, skeleton


def _write_to_store(job: ClipJob, result: ClipResult) -> ClipResult:
    """Write the clip's files to OUT in object storage, the sidecar last; the result without their bytes."""
    from ..errors import OutputError
    from .objects import put_clip_files
    from .outputs import clip_outputs

    assert job.out_store is not None and job.stem is not None  # a job for OUT in a store carries both
    assert result.png is not None and result.sidecar is not None  # an ok result carries both
    outputs = clip_outputs(job.stem, result.thumb is not None)
    files = {outputs["sheet"]: result.png}
    if result.thumb is not None:
        files[outputs["thumb"]] = result.thumb
    for suffix, key, data in result.extras:
        outputs[key] = f"{job.stem}.{suffix}"
        files[outputs[key]] = data
    files[outputs["json"]] = result.sidecar.encode("utf-8")
    try:
        put_clip_files(job.out_store, files, outputs["json"])
    except OutputError as exc:
        raise _Failed(failed(job.hash, f"{job.motion_name}: {exc}", exc.outcome, retry=True)) from None
    except ImportError as exc:
        raise _Failed(failed(job.hash, _storage_missing(job.out_store, exc), "storage_unavailable",
                             retry=True)) from None
    return replace(result, png=None, thumb=None, extras=(), outputs=outputs)


def _storage_missing(where, exc: ImportError) -> str:
    return (f"worker cannot open {where.protocol}:// storage ({getattr(exc, 'name', None) or exc} is not "
            f"installed): install kaihara_kf[s3] (or the protocol's fsspec package) on every worker")


def gallery_extras(summary, job: ClipJob, scene) -> tuple[tuple[tuple[str, str, bytes], ...], dict]:
    """The gallery's per-clip extras (card, animated preview), from :mod:`kaihara_kf.render.preview`.

    Returns ``(extras, sidecar_fields)``: ``extras`` as :attr:`ClipResult.extras`
    (suffix, ``outputs`` key, bytes); ``sidecar_fields`` ``{"card": {"frames": [...]}}``,
    the frames on the card in time order, for the clip's sidecar (the gallery reads
    them from there).
    """
    from ..render import preview
    from ..render.backend import get_renderer

    got = preview.clip_extras(summary.analysis, renderer=get_renderer(job.backend), scene=scene)
    extras = tuple((suffix, preview.EXTRA_OUTPUTS[suffix], bytes(data)) for suffix, data in got.files.items())
    return extras, {"card": {"frames": [int(f) for f in got.card_frames]}}


def thumbnail(png: bytes, width: int, rgb=None) -> bytes | None:
    """The sheet scaled to ``width`` as JPEG (None when the sheet is already that small).

    JPEG because a gallery of thousands of clips loads every thumbnail: a third
    to a fifth of the PNG's size at this scale. ``rgb``: the sheet's pixels
    ``(H, W, 3) uint8`` when the caller still has them (the PNG is lossless, so
    the JPEG is the same bytes; decoding is skipped).
    """
    from PIL import Image  # Pillow: the render extra, heavy, on workers only

    if rgb is not None:
        im = Image.fromarray(rgb, "RGB")
    else:
        with Image.open(io.BytesIO(png)) as opened:
            opened.load()
            im = opened.convert("RGB")
    if im.width <= width:
        return None
    height = max(1, round(im.height * width / im.width))
    small = im.resize((width, height), Image.Resampling.LANCZOS, reducing_gap=2.0)
    buf = io.BytesIO()
    small.save(buf, format="JPEG", quality=85, optimize=True)
    return buf.getvalue()
