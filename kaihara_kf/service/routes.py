"""The request handlers. Imported by :func:`.app.create_app` only (it loads Starlette).

Each handler finds the instance's :class:`~.app.ServiceState` on ``request.app.state``;
no handler is a closure.
"""

from __future__ import annotations

import asyncio

from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, Response

from .apierror import ApiError, one_line
from .options import parse_options
from .pages import PAGE_CSP, error_page, form_page, result_page
from .pool import JobTimeout, PoolBusy, WorkerCrashed
from .upload import Upload, check_files, read_upload
from .worker import Job, Result

__all__ = ["summaries", "keyframes", "page_form", "page_submit", "list_scenes", "healthz", "metrics",
           "error_response", "api_error", "http_error", "validation_error", "internal_error"]


def _state(request: Request):
    return request.app.state.service


def request_id(request: Request) -> str:
    return request.scope.get("state", {}).get("request_id", "-")


def error_response(request: Request, status: int, error: str, detail: str, headers: dict | None = None):
    body = {"error": error, "detail": one_line(detail), "request_id": request_id(request)}
    return JSONResponse(body, status_code=status, headers=headers)


# --- error handlers: every error is JSON with the request id ----------------------------

async def api_error(request: Request, exc: ApiError):
    return error_response(request, exc.status, exc.error, exc.detail, exc.headers)


async def http_error(request: Request, exc):
    code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
    return error_response(request, exc.status_code, code, str(exc.detail), getattr(exc, "headers", None))


async def validation_error(request: Request, exc):
    return error_response(request, 422, "invalid_request", "; ".join(str(e.get("msg", e)) for e in exc.errors())[:500])


async def internal_error(request: Request, exc: Exception):
    return error_response(request, 500, "internal_error", f"{type(exc).__name__} (a bug; report it with the request id)")


# --- uploads -------------------------------------------------------------------------

def _query_options(request: Request, test_hooks: bool) -> tuple[dict[str, str], str | None]:
    raw: dict[str, str] = {}
    for key, value in request.query_params.multi_items():
        if key == "_hook" and test_hooks:
            continue
        if key in raw:
            raise ApiError(422, "duplicate_field", f"the option '{key[:40]}' is given twice")
        raw[key] = value
    return raw, (request.query_params.get("_hook") if test_hooks else None)


def _without_blanks(upload: Upload) -> Upload:
    # A browser sends every form control: empty text fields and, for an unused file
    # input, a part with no file name and no bytes. For the page those mean "not given".
    files = {k: f for k, f in upload.files.items() if f.filename or f.data}
    return Upload(files, {k: v for k, v in upload.fields.items() if v != ""})


async def _run_upload(request: Request, op: str, seen: dict | None = None) -> Result:
    """Receive, validate and run one upload; ``seen`` gets the option strings as merged."""
    st = _state(request)
    cfg = st.config
    raw = {} if seen is None else seen
    try:
        query, hook = _query_options(request, cfg.test_hooks)
        raw.update(query)
        upload = await read_upload(request, cfg.max_upload_bytes, cfg.upload_timeout_s)
        if op == "page":
            upload = _without_blanks(upload)
        for key, value in upload.fields.items():
            if key in raw and raw[key] != value:
                raise ApiError(422, "duplicate_field",
                               f"the option '{key[:40]}' is given as a query and a form field with different values")
            raw[key] = value
        options = parse_options("keyframes" if op == "keyframes" else "summary", raw, st.scenes)
        motion, skeleton = check_files(upload.files)
        job = Job(op, motion, skeleton, options, cfg.max_frames, hook)
        result = await _run_job(st, job)
    except ApiError as exc:
        st.metrics.reject(exc.error)
        raise
    return result


async def _run_job(st, job: Job) -> Result:
    cfg = st.config
    loop = asyncio.get_running_loop()
    try:
        result = await st.pool.run(job, loop.time() + cfg.timeout_s)
    except PoolBusy as exc:
        raise ApiError(503, "busy", f"the server is busy ({exc}); retry later", {"Retry-After": "5"}) from None
    except JobTimeout:
        raise ApiError(504, "timeout",
                       f"the request ran past this server's limit of {cfg.timeout_s:g} s and was cancelled") from None
    except WorkerCrashed as exc:
        raise ApiError(500, "worker_crashed",
                       f"{exc} while working on {job.motion.filename}; the worker was replaced, the request "
                       "was not completed (retry; report the file if it keeps happening)") from None
    if not result.ok:
        raise ApiError(result.status, result.error, result.detail)
    st.metrics.render_time(job.op, result.seconds)
    return result


async def summaries(request: Request):
    result = await _run_upload(request, "summary")
    if result.png is not None:
        return Response(result.png, media_type="image/png",
                        headers={"X-Keyframes": ",".join(str(k) for k in result.keyframes),
                                 "X-Tags": ",".join(result.tags)})
    return JSONResponse(result.body)


async def keyframes(request: Request):
    result = await _run_upload(request, "keyframes")
    return JSONResponse(result.body)


# --- the upload page ------------------------------------------------------------------

def _html(text: str, status: int = 200) -> HTMLResponse:
    return HTMLResponse(text, status_code=status, headers={"Content-Security-Policy": PAGE_CSP,
                                                           "X-Content-Type-Options": "nosniff"})


async def page_form(request: Request):
    st = _state(request)
    return _html(form_page(st.page_choices, st.limits_text))


async def page_submit(request: Request):
    st = _state(request)
    values: dict[str, str] = {}
    try:
        result = await _run_upload(request, "page", values)
    except ApiError as exc:
        # The values the user chose come back in the form, so a fix is one change away.
        return _html(error_page(st.page_choices, st.limits_text, values, exc.error, exc.detail,
                                request_id(request)), exc.status)
    assert result.png is not None and result.body is not None  # a page job answers with both
    return _html(result_page(st.page_choices, st.limits_text, values, result.png, result.body, request_id(request)))


# --- small endpoints --------------------------------------------------------------------

async def list_scenes(request: Request):
    return {"scenes": list(_state(request).scenes), "default": "default"}


async def healthz(request: Request):
    st = _state(request)
    pool, cfg = st.pool, st.config
    alive = pool.alive()
    body = {"status": "ok" if alive else "unavailable", "version": st.version,
            "workers": {"size": pool.size, "alive": alive, "busy": pool.busy, "waiting": pool.waiting,
                        "restarts": pool.restarts, "done": pool.done},
            "limits": {"max_upload_bytes": cfg.max_upload_bytes, "max_frames": cfg.max_frames,
                       "timeout_s": cfg.timeout_s}}
    if not alive:
        body = {"error": "unavailable", "detail": pool.last_error or "no render worker is running",
                "request_id": request_id(request), **body}
    return JSONResponse(body, status_code=200 if alive else 503)


async def metrics(request: Request):
    data, ctype = _state(request).metrics.exposition()
    return Response(data, media_type=ctype)
