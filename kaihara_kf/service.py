"""The HTTP service: an ASGI app (FastAPI on uvicorn) over :mod:`kaihara_kf.pipeline`.

::

    POST /v1/summaries   multipart: motion (+ skeleton for .amc); count, scene, layout,
                         view, format=png|json, delta, gamma, fps, unit, up
                         -> image/png, or JSON {keyframes, features, camera, ...}
    POST /v1/keyframes   the same upload -> JSON keyframes (no rendering)
    GET  /v1/scenes      preset names the ``scene`` option accepts
    GET  /healthz        pool state; 503 when no render worker can run
    GET  /openapi.json   the OpenAPI document (``/docs`` renders it)

Every error is JSON ``{"error": code, "detail": one line}``; for a malformed file the
detail is the reader's ``file:line: ...`` message with the *client's* file name.

Design, briefly:

* The upload is parsed as it streams in (python-multipart's push parser) straight into a
  private per-request temporary folder under server-chosen names, counting bytes, so an
  oversized body is refused with 413 after at most one chunk past the limit, never
  spooled whole.
* Reading, analysis and rendering run in a pool of spawned worker processes, one job
  at a time each, so each keeps its own cached OSMesa renderer
  (:func:`kaihara_kf.rendering.get_renderer`). A job past the time limit, or a worker
  that dies (segfault in GL, ``os._exit``), costs only that request: the worker is
  killed and replaced, other requests carry on.
* Options are an allow-list of scalars: no option names a path on the server (scenes
  are preset names only; BVH ``mapping`` files are not offered).

FastAPI and uvicorn are imported inside :func:`create_app` / :func:`serve` only.
"""

import asyncio
import dataclasses
import math
import os
import re
import shutil
import signal
import socket
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any

__all__ = [
    "DEFAULT_MAX_UPLOAD_BYTES",
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_TIMEOUT_S",
    "MAX_COUNT",
    "ServiceConfig",
    "create_app",
    "serve",
    "scene_names",
]

DEFAULT_MAX_UPLOAD_BYTES = 50 * 1024 * 1024
DEFAULT_MAX_FRAMES = 100_000
DEFAULT_TIMEOUT_S = 120.0
#: Keyframes one request may ask for: a sheet of more poses is unreadable and slow.
MAX_COUNT = 64
#: Longest accepted value of a plain (non-file) form field, in bytes.
_MAX_FIELD_BYTES = 256
_MAX_PARTS = 32
_FILENAME_MAX = 128


@dataclass(frozen=True)
class ServiceConfig:
    """Limits and pool size of one service instance.

    workers : render worker processes (default: the CPU count).
    max_upload_bytes : largest request body; larger ones get 413 before they are read.
    max_frames : longest clip, in frames; longer ones get 413.
    timeout_s : wall-clock limit of one request once its upload is in (queueing for a
        worker included); past it the request gets 503 (still queued) or 504 (running,
        the worker is killed).
    upload_timeout_s : limit for receiving the upload itself (408 past it).
    max_queue : requests that may wait for a free worker while all are busy; more get
        503 at once (0: no waiting).
    test_hooks : let the ``_hook`` query option crash/stall a worker. Only the test suite
        sets it (``create_app(test_hooks=True)``); the CLI never does.
    """

    workers: int | None = None
    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES
    max_frames: int = DEFAULT_MAX_FRAMES
    timeout_s: float = DEFAULT_TIMEOUT_S
    upload_timeout_s: float = 60.0
    max_queue: int = 256
    test_hooks: bool = False

    def pool_size(self) -> int:
        return self.workers or os.cpu_count() or 1


# --- errors as responses -------------------------------------------------------

class ApiError(Exception):
    """An error answer: HTTP status, a short machine-readable code, one line of detail."""

    def __init__(self, status: int, error: str, detail: str, headers: dict | None = None):
        super().__init__(detail)
        self.status, self.error, self.detail = status, error, " ".join(str(detail).split())
        self.headers = headers or {}

    def body(self) -> dict:
        return {"error": self.error, "detail": self.detail}


def _error_json(status: int, error: str, detail: str, headers: dict | None = None):
    from fastapi.responses import JSONResponse

    return JSONResponse({"error": error, "detail": " ".join(str(detail).split())}, status_code=status,
                        headers=headers)


# --- scenes --------------------------------------------------------------------

def scene_names() -> tuple[str, ...]:
    """Preset names the ``scene`` option accepts (``scenes/*.toml`` stems)."""
    from .scenes import scene_names as _names

    return tuple(_names())


# --- options --------------------------------------------------------------------

_COMMON_OPTIONS = ("count", "delta", "gamma", "fps", "unit", "up")
_RENDER_OPTIONS = ("scene", "layout", "view", "format")
_LAYOUTS = ("grid", "strip", "overlay")
_FORMATS = ("png", "json")
_NUMBER = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)"
_VIEW_RE = re.compile(rf"^(?:auto|front|side|top|{_NUMBER},{_NUMBER})$")
_UNITS = ("m", "cm", "mm", "in")


def _opt_int(name: str, text: str, lo: int, hi: int) -> int:
    if not re.fullmatch(r"\s*\+?\d{1,9}\s*", text):
        raise ApiError(422, "invalid_option", f"{name}: expected a whole number from {lo} to {hi}, got '{text[:40]}'")
    value = int(text)
    if not lo <= value <= hi:
        raise ApiError(422, "invalid_option", f"{name}: must be from {lo} to {hi}, got {value}")
    return value


def _opt_float(name: str, text: str, hi: float) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0 < value <= hi):
        raise ApiError(422, "invalid_option", f"{name}: expected a number above 0 and at most {hi:g}, got '{text[:40]}'")
    return value


def _opt_choice(name: str, text: str, choices) -> str:
    if text not in choices:
        raise ApiError(422, "invalid_option", f"{name}: expected one of {', '.join(choices)}, got '{text[:40]}'")
    return text


def parse_options(op: str, raw: dict[str, str], scenes: tuple[str, ...]) -> dict:
    """Validate the option strings of one request into the job's keyword values."""
    allowed = _COMMON_OPTIONS + (_RENDER_OPTIONS if op == "summary" else ())
    for key in raw:
        if key not in allowed:
            where = "/v1/summaries" if op == "summary" else "/v1/keyframes"
            raise ApiError(422, "unknown_option",
                           f"'{key[:40]}' is not an option of {where}; known: {', '.join(allowed)}")
    out: dict[str, Any] = {}
    if "count" in raw:
        out["count"] = _opt_int("count", raw["count"], 1, MAX_COUNT)
    for key in ("delta", "gamma"):
        if key in raw:
            out[key] = _opt_float(key, raw[key], 1e5)
    if "fps" in raw:
        out["fps"] = _opt_float("fps", raw["fps"], 1e5)
    if "unit" in raw:
        text = raw["unit"]
        out["unit"] = text if text in _UNITS else _opt_float("unit", text, 1e6)
    if "up" in raw:
        out["up"] = _opt_choice("up", raw["up"], ("y", "z"))
    if op == "summary":
        scene = raw.get("scene", "default")
        if scene not in scenes:
            raise ApiError(422, "unknown_scene",
                           f"scene '{scene[:40]}' is not a preset of this server; GET /v1/scenes lists them")
        out["scene"] = scene
        if "layout" in raw:
            out["layout"] = _opt_choice("layout", raw["layout"], _LAYOUTS)
        view = raw.get("view", "auto")
        if not _VIEW_RE.match(view):
            raise ApiError(422, "invalid_option",
                           f"view: expected auto, front, side, top or AZ,EL in degrees, got '{view[:40]}'")
        out["view"] = view
        out["format"] = _opt_choice("format", raw.get("format", "png"), _FORMATS)
    return out


# --- the worker process ----------------------------------------------------------

def _worker_main(conn, warm: bool) -> None:
    """Loop of one worker process: receive a job dict, send back a result dict."""
    # Ctrl-C reaches the whole process group; the server decides when workers stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if warm:
        _warm_up()
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(_run_job(job))


def _warm_up() -> None:
    # Import the stages and make the GL context now, so a new worker's first request
    # does not pay for it; failures surface (as errors) at the first job instead.
    try:
        from . import pipeline  # noqa: F401
        from .features import compute_features  # noqa: F401
        from .kinematics import forward_kinematics  # noqa: F401
        from .rendering import get_renderer

        get_renderer()
    except Exception:
        pass


def _client_text(text: str, names: dict[str, str]) -> str:
    """Replace server temp paths, then server file names, with the client's names."""
    for server_path, client in names.items():
        text = text.replace(server_path, client)
    for server_path, client in names.items():
        text = re.sub(rf"(?<![\w.-]){re.escape(os.path.basename(server_path))}(?![\w.-])",
                      lambda _m, c=client: c, text)
    return text


def _error_result(exc: Exception, names: dict[str, str]) -> dict:
    from .errors import InputError, KaiharaError, RenderBackendError, SceneError

    if isinstance(exc, InputError):
        where = names.get(exc.path or "", os.path.basename(exc.path or "")) or "<input>"
        if exc.line is not None:
            where = f"{where}:{exc.line}"
        return {"ok": False, "status": 422, "error": "malformed_file",
                "detail": _client_text(f"{where}: {exc.detail}", names),
                "file": where.split(":")[0], "line": exc.line}
    if isinstance(exc, RenderBackendError):
        return {"ok": False, "status": 503, "error": "render_unavailable", "detail": _client_text(str(exc), names)}
    if isinstance(exc, SceneError):
        # A preset shipped with the server that does not validate: the server's fault.
        return {"ok": False, "status": 500, "error": "scene_invalid", "detail": str(exc)}
    if isinstance(exc, KaiharaError):
        return {"ok": False, "status": 422, "error": "invalid_input", "detail": _client_text(str(exc), names)}
    return {"ok": False, "status": 500, "error": "internal_error",
            "detail": _client_text(f"{type(exc).__name__}: {exc}", names)[:500]}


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


def _run_job(job: dict) -> dict:
    names: dict[str, str] = job["names"]
    try:
        from .pipeline import analyse, keyframes_report, load_clip

        if job.get("hook"):
            _run_hook(job["hook"])
        opts = job["options"]
        clip = load_clip(job["motion"], job.get("skeleton"), fps=opts.get("fps"), unit=opts.get("unit"),
                         up=opts.get("up"))
        motion_name = names[job["motion"]]
        if clip.n_frames > job["max_frames"]:
            return {"ok": False, "status": 413, "error": "too_many_frames",
                    "detail": f"{motion_name}: {clip.n_frames} frames; this server takes at most "
                              f"{job['max_frames']} frames per clip (split the clip)"}
        clip = _client_clip(clip, job, names)
        analysis = analyse(clip, count=opts.get("count"), delta=opts.get("delta"), gamma=opts.get("gamma"))
        report = keyframes_report(analysis)
        if job["op"] == "keyframes":
            return {"ok": True, "kind": "json", "body": _jsonable(report)}
        from .pipeline import render_analysis

        summary = render_analysis(analysis, scene=opts["scene"], layout=opts.get("layout"), view=opts["view"])
        if opts["format"] == "png":
            return {"ok": True, "kind": "png", "body": bytes(summary.png), "keyframes": report["keyframes"]}
        # The CLI's sidecar (keyframe report, camera, scene, tiles) plus the features.
        body = _jsonable(dict(summary.sidecar))
        body["features"] = _features_summary(analysis)
        body.setdefault("camera", None)
        return {"ok": True, "kind": "json", "body": _client_json(body, names)}
    except Exception as exc:  # every failure becomes an answer; the worker lives on
        return _error_result(exc, names)


def _client_clip(clip, job, names):
    """The clip as if read from the client's file names (they label sheets and reports)."""
    skel = clip.skeleton
    if job.get("skeleton") and hasattr(skel, "source"):
        skel = dataclasses.replace(skel, source=names[job["skeleton"]])
    warnings = tuple(_client_text(str(w), names) for w in clip.warnings)
    return dataclasses.replace(clip, skeleton=skel, source=names[job["motion"]], warnings=warnings)


def _client_json(value, names):
    if isinstance(value, str):
        return _client_text(value, names)
    if isinstance(value, dict):
        return {k: _client_json(v, names) for k, v in value.items()}
    if isinstance(value, list):
        return [_client_json(v, names) for v in value]
    return value


# --- the pool of workers -----------------------------------------------------------

class JobTimeout(Exception):
    pass


class WorkerCrashed(Exception):
    pass


class PoolBusy(Exception):
    pass


class _Worker:
    def __init__(self, ctx, warm: bool):
        parent, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, warm), daemon=True,
                                name="kaihara-kf-render")
        self.proc.start()
        child.close()  # so a dead worker reads as EOF here
        self.conn = parent

    def kill(self) -> None:
        try:
            self.proc.kill()
        except Exception:
            pass
        self.proc.join(timeout=10)
        self.conn.close()


class WorkerPool:
    """Fixed number of worker processes; one job at a time each; dead ones replaced."""

    def __init__(self, size: int, *, max_queue: int, warm: bool = True):
        import multiprocessing

        # spawn, not fork: the server process has threads and an event loop, and GL
        # state must never be inherited.
        self._ctx = multiprocessing.get_context("spawn")
        self.size, self.max_queue, self._warm = size, max_queue, warm
        self._idle: asyncio.Queue | None = None
        self._all: set[_Worker] = set()
        self.busy = self.waiting = self.restarts = self.done = 0
        self.last_error: str | None = None

    async def start(self) -> None:
        self._idle = asyncio.Queue()
        for _ in range(self.size):
            self._spawn()

    def _spawn(self) -> None:
        try:
            worker = _Worker(self._ctx, self._warm)
        except Exception as exc:  # fork/exec failure: report via /healthz, retry on next use
            self.last_error = f"cannot start a worker process: {type(exc).__name__}: {exc}"
            return
        self._all.add(worker)
        self._idle.put_nowait(worker)

    async def _retire(self, worker: _Worker) -> None:
        self._all.discard(worker)
        await asyncio.to_thread(worker.kill)
        self.restarts += 1
        self._spawn()

    def alive(self) -> int:
        return sum(1 for w in self._all if w.proc.is_alive())

    async def run(self, job: dict, deadline: float) -> dict:
        loop = asyncio.get_running_loop()
        if len(self._all) < self.size:
            self._spawn()  # an earlier spawn failed; try again
        if self._idle.empty() and self.waiting >= self.max_queue:
            raise PoolBusy(f"{self.waiting} requests already wait for a worker")
        self.waiting += 1
        try:
            while True:
                worker = await asyncio.wait_for(self._idle.get(), max(0.0, deadline - loop.time()))
                if worker.proc.is_alive():
                    break
                await self._retire(worker)  # died while idle (killed from outside): replace it
        except (TimeoutError, asyncio.TimeoutError):
            raise PoolBusy("no worker became free within the time limit") from None
        finally:
            self.waiting -= 1
        self.busy += 1
        healthy = False
        try:
            readable = loop.create_future()
            fd = worker.conn.fileno()

            def _ready():
                if not readable.done():
                    readable.set_result(None)

            try:
                worker.conn.send(job)
            except OSError as exc:
                raise WorkerCrashed("the worker process had stopped") from exc
            loop.add_reader(fd, _ready)
            try:
                await asyncio.wait_for(readable, max(0.0, deadline - loop.time()))
            except (TimeoutError, asyncio.TimeoutError):
                raise JobTimeout() from None
            finally:
                loop.remove_reader(fd)
            try:
                result = worker.conn.recv()
            except (EOFError, OSError) as exc:
                await asyncio.to_thread(worker.proc.join, 5)
                code = worker.proc.exitcode
                how = f"signal {-code}" if code is not None and code < 0 else f"exit status {code}"
                raise WorkerCrashed(f"the worker process stopped ({how})") from exc
            healthy = True
            self.done += 1
            return result
        finally:
            self.busy -= 1
            if healthy:
                self._idle.put_nowait(worker)
            else:  # timed out, crashed, or the request was cancelled mid-job
                await self._retire(worker)

    async def close(self) -> None:
        workers, self._all = list(self._all), set()

        def _stop():
            for w in workers:
                try:
                    w.conn.send(None)
                except Exception:
                    pass
            for w in workers:
                w.proc.join(timeout=2)
                if w.proc.is_alive():
                    w.kill()
                else:
                    w.conn.close()

        await asyncio.to_thread(_stop)


# --- receiving the upload ------------------------------------------------------------

@dataclass
class _Part:
    name: str = ""
    filename: str | None = None
    data: bytearray = dataclasses.field(default_factory=bytearray)
    fh: Any = None
    path: str | None = None
    headers: list = dataclasses.field(default_factory=list)


def _safe_filename(raw: str) -> str:
    """The client's file name as shown back in messages: last path part, printable, short."""
    base = re.split(r"[\\/]", raw)[-1]
    base = "".join(ch for ch in base if ch.isprintable())
    return base[-_FILENAME_MAX:]


async def _read_upload(request, cfg: ServiceConfig, tmpdir: str) -> tuple[dict, dict]:
    """Stream the multipart body into ``tmpdir``: returns (files by field, text fields)."""
    from python_multipart.exceptions import FormParserError
    from python_multipart.multipart import MultipartParser, parse_options_header
    from starlette.requests import ClientDisconnect

    limit_mb = cfg.max_upload_bytes / (1024 * 1024)
    def too_large():
        return ApiError(413, "upload_too_large", f"the upload is larger than this server's limit of {limit_mb:g} MB")

    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > cfg.max_upload_bytes:
        raise too_large()
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data":
        raise ApiError(415, "unsupported_media_type",
                       "send multipart/form-data with the motion file in the field 'motion' "
                       "(and the .asf in 'skeleton' for .amc)")
    boundary = params.get(b"boundary")
    if not boundary:
        raise ApiError(400, "bad_multipart", "the multipart Content-Type has no boundary")

    files: dict[str, _Part] = {}
    fields: dict[str, str] = {}
    state = {"part": None, "hname": b"", "hvalue": b"", "parts": 0}
    counter = {"n": 0}

    def on_part_begin():
        state["parts"] += 1
        if state["parts"] > _MAX_PARTS:
            raise ApiError(400, "bad_multipart", f"more than {_MAX_PARTS} parts in the upload")
        state["part"] = _Part()

    def on_header_field(data, start, end):
        state["hname"] += data[start:end]

    def on_header_value(data, start, end):
        state["hvalue"] += data[start:end]

    def on_header_end():
        state["part"].headers.append((state["hname"].lower(), state["hvalue"]))
        state["hname"], state["hvalue"] = b"", b""

    def on_headers_finished():
        part = state["part"]
        disposition = next((v for k, v in part.headers if k == b"content-disposition"), b"")
        _, opts = parse_options_header(disposition)
        if b"name" not in opts:
            raise ApiError(400, "bad_multipart", "a multipart part has no Content-Disposition name")
        part.name = opts[b"name"].decode("utf-8", "replace")
        if part.name in files or part.name in fields:
            raise ApiError(422, "duplicate_field", f"the field '{part.name[:40]}' is sent twice")
        if part.name in ("motion", "skeleton"):
            raw = opts.get(b"filename")
            part.filename = _safe_filename(raw.decode("utf-8", "replace")) if raw is not None else ""
            counter["n"] += 1
            # Server-chosen name; the client's name is kept only for messages.
            suffix = os.path.splitext(part.filename)[1].lower() if part.name == "motion" else ".asf"
            if not re.fullmatch(r"\.[a-z0-9]{1,8}", suffix or "."):
                suffix = ""
            part.path = os.path.join(tmpdir, f"{part.name}{suffix}")
            part.fh = open(part.path, "wb")
        elif b"filename" in opts:
            raise ApiError(422, "unknown_field",
                           f"the file field '{part.name[:40]}' is not accepted; send 'motion' and 'skeleton'")

    def on_part_data(data, start, end):
        part = state["part"]
        if part.fh is not None:
            part.fh.write(data[start:end])
        else:
            part.data += data[start:end]
            if len(part.data) > _MAX_FIELD_BYTES:
                raise ApiError(422, "invalid_option", f"the field '{part.name[:40]}' is longer than {_MAX_FIELD_BYTES} bytes")

    def on_part_end():
        part = state["part"]
        if part.fh is not None:
            part.fh.close()
            part.fh = None
            files[part.name] = part
        else:
            try:
                fields[part.name] = part.data.decode("utf-8").strip()
            except UnicodeDecodeError:
                raise ApiError(422, "invalid_option", f"the field '{part.name[:40]}' is not UTF-8 text") from None
        state["part"] = None

    callbacks = {
        "on_part_begin": on_part_begin, "on_header_field": on_header_field,
        "on_header_value": on_header_value, "on_header_end": on_header_end,
        "on_headers_finished": on_headers_finished, "on_part_data": on_part_data,
        "on_part_end": on_part_end,
    }
    try:
        parser = MultipartParser(boundary, callbacks, max_header_count=16, max_header_size=4096)
    except (FormParserError, ValueError) as exc:
        raise ApiError(400, "bad_multipart", f"malformed multipart body: {exc}") from None
    total = 0
    try:
        async with asyncio.timeout(cfg.upload_timeout_s):
            async for chunk in request.stream():
                total += len(chunk)
                if total > cfg.max_upload_bytes:
                    raise too_large()
                if chunk:
                    parser.write(chunk)
        parser.finalize()
    except FormParserError as exc:
        raise ApiError(400, "bad_multipart", f"malformed multipart body: {exc}") from None
    except ClientDisconnect:
        raise ApiError(400, "client_disconnected", "the client went away during the upload") from None
    except TimeoutError:
        raise ApiError(408, "upload_timeout",
                       f"the upload did not arrive within {cfg.upload_timeout_s:g} s") from None
    finally:
        part = state["part"]
        if part is not None and part.fh is not None:
            part.fh.close()
    if state["part"] is not None or (total and not (files or fields)):
        raise ApiError(400, "bad_multipart", "the multipart body ends before its closing boundary")
    return files, fields


def _check_files(files: dict[str, _Part]) -> tuple[_Part, _Part | None]:
    from .io import MOTION_SUFFIXES

    motion = files.get("motion")
    if motion is None:
        raise ApiError(422, "missing_field",
                       "no field 'motion': upload the motion file (.amc or .bvh) as the multipart field 'motion'")
    suffix = os.path.splitext(motion.filename or "")[1].lower()
    if suffix not in MOTION_SUFFIXES:
        raise ApiError(422, "unknown_format",
                       f"motion: file name '{(motion.filename or '')[:60]}' does not end in a known motion "
                       f"suffix ({', '.join(MOTION_SUFFIXES)}); name the upload after its format")
    skeleton = files.get("skeleton")
    if suffix == ".amc" and skeleton is None:
        raise ApiError(422, "missing_field",
                       f"{motion.filename}: an .amc motion needs its skeleton: upload the .asf as the field 'skeleton'")
    if suffix != ".amc" and skeleton is not None:
        raise ApiError(422, "unknown_field", f"{motion.filename}: a {suffix} file carries its own skeleton; "
                       "send no 'skeleton' field")
    if skeleton is not None:
        sk_suffix = os.path.splitext(skeleton.filename or "")[1].lower()
        if sk_suffix != ".asf":
            raise ApiError(422, "unknown_format",
                           f"skeleton: file name '{(skeleton.filename or '')[:60]}' does not end in .asf")
    return motion, skeleton


# --- the app --------------------------------------------------------------------------

_ERROR_SCHEMA = {
    "type": "object",
    "required": ["error", "detail"],
    "properties": {"error": {"type": "string"}, "detail": {"type": "string"}},
}


def _error_responses(*codes: int) -> dict:
    text = {
        400: "Malformed request (multipart framing)",
        408: "The upload did not arrive in time",
        413: "Upload over the size limit, or clip over the frame limit",
        415: "The body is not multipart/form-data",
        422: "Malformed motion/skeleton file, or a bad option (unknown scene, count out of range, ...)",
        500: "A worker crashed or an internal error (a bug; please report it)",
        503: "No worker free within the time limit, or rendering unavailable",
        504: "The request ran past the time limit and was cancelled",
    }
    return {str(c): {"description": text[c], "content": {"application/json": {"schema": _ERROR_SCHEMA}}}
            for c in codes}


def _upload_openapi(op: str, scenes: tuple[str, ...], cfg: ServiceConfig) -> dict:
    props: dict[str, Any] = {
        "motion": {"type": "string", "format": "binary",
                   "description": "the motion file; its name must end in .amc or .bvh"},
        "skeleton": {"type": "string", "format": "binary", "description": "the .asf skeleton (only with .amc)"},
        "count": {"type": "integer", "minimum": 1, "maximum": MAX_COUNT,
                  "description": "number of keyframes (default: adaptive)"},
        "delta": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e5, "description": "smoothing width δ, frames"},
        "gamma": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e5, "description": "pull-back width γ, frames"},
        "fps": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e5, "description": "frame rate (AMC: 120)"},
        "unit": {"type": "string", "pattern": r"^(?:m|cm|mm|in|\d{1,6}(?:\.\d{1,9})?)$",
                 "description": "BVH length unit: m, cm, mm, in or metres per unit"},
        "up": {"type": "string", "enum": ["y", "z"], "description": "BVH up axis"},
    }
    if op == "summary":
        props.update({
            "scene": {"type": "string", "enum": list(scenes), "default": "default",
                      "description": "render preset name (GET /v1/scenes)"},
            "layout": {"type": "string", "enum": list(_LAYOUTS)},
            "view": {"type": "string", "pattern": _VIEW_RE.pattern, "default": "auto"},
            "format": {"type": "string", "enum": list(_FORMATS), "default": "png"},
        })
    limit = f"at most {cfg.max_upload_bytes / 1048576:g} MB and {cfg.max_frames} frames"
    # Options are documented once, as form fields; the same names are accepted as query
    # parameters (documenting both would describe requests that contradict themselves).
    return {
        "description": f"Upload {limit}. Every option may instead be given as a query parameter of the "
                       "same name; a query parameter and a form field that disagree are refused (422).",
        "requestBody": {
            "required": True,
            "content": {"multipart/form-data": {
                "schema": {"type": "object", "required": ["motion"], "properties": props,
                           "additionalProperties": False},
                # Lets API fuzzers name the part so it reaches the AMC reader.
                "encoding": {
                    "motion": {"contentType": "application/octet-stream", "headers": {"Content-Disposition": {
                        "schema": {"type": "string", "example": 'form-data; name="motion"; filename="clip.amc"'}}}},
                    "skeleton": {"contentType": "application/octet-stream", "headers": {"Content-Disposition": {
                        "schema": {"type": "string", "example": 'form-data; name="skeleton"; filename="clip.asf"'}}}},
                },
            }},
        },
    }


_KEYFRAMES_SCHEMA = {
    "type": "object",
    "required": ["clip", "frames", "fps", "keyframes"],
    "properties": {
        "clip": {"type": "string"},
        "frames": {"type": "integer"},
        "fps": {"type": "number"},
        "keyframes": {"type": "array", "items": {"type": "integer"}},
    },
}


def create_app(config: ServiceConfig | None = None, **overrides):
    """The ASGI app. ``create_app(workers=2, max_frames=1000)`` overrides single limits."""
    from contextlib import asynccontextmanager

    from fastapi import FastAPI, Request
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import JSONResponse, Response
    from starlette.exceptions import HTTPException as StarletteHTTPException

    from . import __version__

    cfg = dataclasses.replace(config or ServiceConfig(), **overrides)
    scenes = scene_names()
    pool = WorkerPool(cfg.pool_size(), max_queue=cfg.max_queue)

    @asynccontextmanager
    async def lifespan(app):
        await pool.start()
        try:
            yield
        finally:
            await pool.close()

    app = FastAPI(
        title="kaihara-kf",
        version=__version__,
        summary="Logical keyframes of motion-capture clips, rendered headless",
        description="Upload a CMU .amc (+ .asf) or a .bvh; get its logical keyframes or a contact sheet. "
                    "Errors are JSON {error, detail}.",
        lifespan=lifespan,
    )
    app.state.config = cfg
    app.state.pool = pool

    @app.exception_handler(ApiError)
    async def _api_error(request, exc: ApiError):
        return _error_json(exc.status, exc.error, exc.detail, exc.headers)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request, exc):
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return _error_json(exc.status_code, code, str(exc.detail), getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request, exc):
        return _error_json(422, "invalid_request", "; ".join(str(e.get("msg", e)) for e in exc.errors())[:500])

    async def _handle(request: Request, op: str):
        raw: dict[str, str] = {}
        for key, value in request.query_params.multi_items():
            if key == "_hook" and cfg.test_hooks:
                continue
            if key in raw:
                raise ApiError(422, "duplicate_field", f"the option '{key[:40]}' is given twice")
            raw[key] = value
        hook = request.query_params.get("_hook") if cfg.test_hooks else None
        tmpdir = tempfile.mkdtemp(prefix="kaihara-kf-req-")  # mode 0700: private to this server
        try:
            files, fields = await _read_upload(request, cfg, tmpdir)
            for key, value in fields.items():
                if key in raw and raw[key] != value:
                    raise ApiError(422, "duplicate_field",
                                   f"the option '{key[:40]}' is given as a query and a form field with different values")
                raw[key] = value
            options = parse_options(op, raw, scenes)
            motion, skeleton = _check_files(files)
            names = {motion.path: motion.filename}
            if skeleton is not None:
                names[skeleton.path] = skeleton.filename
            job = {"op": op, "motion": motion.path, "skeleton": skeleton.path if skeleton else None,
                   "names": names, "options": options, "max_frames": cfg.max_frames, "hook": hook}
            loop = asyncio.get_running_loop()
            try:
                result = await pool.run(job, loop.time() + cfg.timeout_s)
            except PoolBusy as exc:
                raise ApiError(503, "busy", f"the server is busy ({exc}); retry later",
                               {"Retry-After": "5"}) from None
            except JobTimeout:
                raise ApiError(504, "timeout",
                               f"the request ran past this server's limit of {cfg.timeout_s:g} s and was cancelled")
            except WorkerCrashed as exc:
                raise ApiError(500, "worker_crashed",
                               f"{exc} while working on {motion.filename}; the worker was replaced, the request "
                               "was not completed (retry; report the file if it keeps happening)")
        finally:
            await asyncio.to_thread(shutil.rmtree, tmpdir, True)
        if not result["ok"]:
            return _error_json(result["status"], result["error"], result["detail"])
        if result["kind"] == "png":
            return Response(result["body"], media_type="image/png",
                            headers={"X-Keyframes": ",".join(str(k) for k in result["keyframes"])})
        return JSONResponse(result["body"])

    @app.post("/v1/summaries", summary="Render the keyframe summary of an uploaded clip",
              openapi_extra=_upload_openapi("summary", scenes, cfg),
              responses={200: {"description": "The contact sheet (format=png) or its JSON description (format=json)",
                               "content": {"image/png": {"schema": {"type": "string", "format": "binary"}},
                                           "application/json": {"schema": {"type": "object",
                                                                           "required": ["keyframes", "features"]}}}},
                         **_error_responses(400, 408, 413, 415, 422, 500, 503, 504)})
    async def summaries(request: Request):
        return await _handle(request, "summary")

    @app.post("/v1/keyframes", summary="Logical keyframes of an uploaded clip (no rendering)",
              openapi_extra=_upload_openapi("keyframes", scenes, cfg),
              responses={200: {"description": "The keyframe report",
                               "content": {"application/json": {"schema": _KEYFRAMES_SCHEMA}}},
                         **_error_responses(400, 408, 413, 415, 422, 500, 503, 504)})
    async def keyframes(request: Request):
        return await _handle(request, "keyframes")

    @app.get("/v1/scenes", summary="Render presets the 'scene' option accepts",
             responses={200: {"description": "Preset names", "content": {"application/json": {"schema": {
                 "type": "object", "required": ["scenes", "default"],
                 "properties": {"scenes": {"type": "array", "items": {"type": "string"}},
                                "default": {"type": "string"}}}}}}})
    async def list_scenes():
        return {"scenes": list(scenes), "default": "default"}

    @app.get("/healthz", summary="Liveness and worker pool state",
             responses={200: {"description": "Healthy"}, **_error_responses(503)})
    async def healthz():
        alive = pool.alive()
        body = {"status": "ok" if alive else "unavailable", "version": __version__,
                "workers": {"size": pool.size, "alive": alive, "busy": pool.busy, "waiting": pool.waiting,
                            "restarts": pool.restarts, "done": pool.done},
                "limits": {"max_upload_bytes": cfg.max_upload_bytes, "max_frames": cfg.max_frames,
                           "timeout_s": cfg.timeout_s}}
        if not alive:
            body = {"error": "unavailable", "detail": pool.last_error or "no render worker is running", **body}
        return JSONResponse(body, status_code=200 if alive else 503)

    return app


# --- running it ------------------------------------------------------------------------

def _is_loopback(host: str) -> bool:
    import ipaddress

    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening socket, or a one-line UsageError saying why not."""
    from .errors import UsageError

    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(2048)
    except OSError as exc:
        raise UsageError(f"cannot listen on {host}:{port}: {exc.strerror or exc}; "
                         "choose another --port or --host") from None
    sock.set_inheritable(True)
    return sock


def serve(host: str = "127.0.0.1", port: int = 8000, config: ServiceConfig | None = None, *,
          sock: socket.socket | None = None, log_level: str = "info", **overrides) -> int:
    """Run the service until interrupted (uvicorn, one event loop, the worker pool)."""
    try:
        import uvicorn
    except ImportError:
        from .errors import UsageError

        raise UsageError("the service needs its extra: pip install 'kaihara_kf[service]'") from None
    if sock is None:
        sock = bind_socket(host, port)
    if not _is_loopback(host):
        print(f"kaihara-kf: warning: listening on {host}:{port}, beyond this machine; the service has "
              "no authentication, so put it behind a proxy that has", file=sys.stderr)
    app = create_app(config, **overrides)
    server = uvicorn.Server(uvicorn.Config(app, log_level=log_level, timeout_graceful_shutdown=10,
                                           h11_max_incomplete_event_size=64 * 1024))
    # uvicorn shuts down gracefully on SIGINT/SIGTERM, then re-raises the signal; that
    # is a normal stop for a server, so it ends with status 0 rather than "interrupted".
    previous = signal.signal(signal.SIGTERM, _sigterm_to_keyboard_interrupt)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        sock.close()
    return 0


def _sigterm_to_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt
