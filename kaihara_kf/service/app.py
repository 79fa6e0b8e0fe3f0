"""Building the ASGI app: routes, OpenAPI, error handlers, offline docs, the outer layer.

FastAPI, Starlette, fastapi-offline and prometheus-client are imported inside
:func:`create_app` only, so ``import kaihara_kf.service`` loads none of them.
"""

from __future__ import annotations

from contextlib import asynccontextmanager
from dataclasses import dataclass, replace
from typing import Any

from ..io import FORMATS
from ..options import LAYOUTS, MAX_REQUEST_COUNT, option
from .config import ServiceConfig
from .options import form_schema, scene_names, upload_fields

__all__ = ["ServiceState", "create_app"]


@dataclass
class ServiceState:
    """What the handlers of one app share (on ``app.state.service``)."""

    config: ServiceConfig
    pool: Any
    metrics: Any
    scenes: tuple[str, ...]
    version: str
    page_choices: dict
    limits_text: str
    #: the tokens in use (:class:`.auth.TokenStore`), or None when the server has none
    tokens: Any = None


_ERROR_SCHEMA = {
    "type": "object",
    "required": ["error", "detail"],
    "properties": {"error": {"type": "string"}, "detail": {"type": "string"}, "request_id": {"type": "string"}},
}

_ERROR_TEXT = {
    400: "Malformed request (multipart framing)",
    408: "The upload did not arrive in time",
    413: "Upload over the size limit, or clip over the frame limit",
    415: "The body is not multipart/form-data",
    422: "Malformed motion/skeleton file, or a bad option (unknown scene, count out of range, ...)",
    500: "A worker crashed or an internal error (a bug; please report it)",
    503: "No worker free within the time limit, too many requests in flight, or rendering unavailable",
    504: "The request ran past the time limit and was cancelled",
}
_UPLOAD_ERRORS = (400, 408, 413, 415, 422, 500, 503, 504)


def _error_responses(*codes: int) -> dict:
    return {str(c): {"description": _ERROR_TEXT[c], "content": {"application/json": {"schema": _ERROR_SCHEMA}}}
            for c in codes}


def _upload_openapi(op: str, scenes: tuple[str, ...], cfg: ServiceConfig) -> dict:
    limit = f"at most {cfg.max_upload_bytes / 1048576:g} MB and {cfg.max_frames} frames"
    # Options are documented once, as form fields; the same names are accepted as query
    # parameters (documenting both would describe requests that contradict themselves).
    return {
        "description": f"Upload {limit}. Every option may instead be given as a query parameter of the "
                       "same name; a query parameter and a form field that disagree are refused (422).",
        "requestBody": {
            "required": True,
            "content": {"multipart/form-data": {
                "schema": form_schema(op, scenes),
                # Lets API fuzzers name the part so it reaches a reader (one that needs a skeleton).
                "encoding": {
                    name: {"contentType": "application/octet-stream", "headers": {"Content-Disposition": {
                        "schema": {"type": "string",
                                   "example": f'form-data; name="{name}"; filename="clip{suffix}"'}}}}
                    for name, suffix in _example_suffixes()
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


def _example_suffixes() -> tuple[tuple[str, str], ...]:
    fmt = next((f for f in FORMATS.values() if f.needs_skeleton), next(iter(FORMATS.values())))
    return (("motion", fmt.suffix),) + ((("skeleton", fmt.skeleton_suffix or ""),) if fmt.needs_skeleton else ())


def _formats_description() -> str:
    """``a .amc (+ .asf) or a .bvh``, from :data:`kaihara_kf.io.FORMATS`."""
    parts = [f"a {f.suffix}" + (f" (+ {f.skeleton_suffix})" if f.needs_skeleton else "") for f in FORMATS.values()]
    return ", ".join(parts[:-1]) + (" or " if len(parts) > 1 else "") + parts[-1]


def _page_choices(scenes) -> dict:
    return {"scene": scenes, "layout": LAYOUTS, "method": option("method").allowed(),
            "count_max": MAX_REQUEST_COUNT, **upload_fields()}


@asynccontextmanager
async def _lifespan(app):
    pool = app.state.service.pool
    await pool.start()
    try:
        yield
    finally:
        await pool.close()


def _add_routes(app, scenes, cfg) -> None:
    from . import routes

    upload = _upload_openapi("summary", scenes, cfg)
    app.add_api_route(
        "/v1/summaries", routes.summaries, methods=["POST"], openapi_extra=upload,
        summary="Render the keyframe summary of an uploaded clip",
        responses={200: {"description": "The contact sheet (format=png) or its JSON description (format=json)",
                         "content": {"image/png": {"schema": {"type": "string", "format": "binary"}},
                                     "application/json": {"schema": {"type": "object",
                                                                     "required": ["keyframes", "features"]}}}},
                   **_error_responses(*_UPLOAD_ERRORS)})
    app.add_api_route(
        "/v1/keyframes", routes.keyframes, methods=["POST"], openapi_extra=_upload_openapi("keyframes", scenes, cfg),
        summary="Logical keyframes of an uploaded clip (no rendering)",
        responses={200: {"description": "The keyframe report",
                         "content": {"application/json": {"schema": _KEYFRAMES_SCHEMA}}},
                   **_error_responses(*_UPLOAD_ERRORS)})
    app.add_api_route(
        "/v1/scenes", routes.list_scenes, methods=["GET"], summary="Render presets the 'scene' option accepts",
        responses={200: {"description": "Preset names", "content": {"application/json": {"schema": {
            "type": "object", "required": ["scenes", "default"],
            "properties": {"scenes": {"type": "array", "items": {"type": "string"}},
                           "default": {"type": "string"}}}}}}})
    # One route per method: FastAPI would give GET and HEAD of one route the same operation id.
    for method in ("GET", "HEAD"):
        app.add_api_route("/healthz", routes.healthz, methods=[method], operation_id=f"healthz_{method.lower()}",
                          summary="Liveness and worker pool state",
                          responses={200: {"description": "Healthy"}, **_error_responses(503)})
    app.add_api_route("/metrics", routes.metrics, methods=["GET"], summary="Prometheus metrics (text format)",
                      responses={200: {"description": "Prometheus text exposition",
                                       "content": {"text/plain": {"schema": {"type": "string"}}}}})
    # The upload page is for browsers, not part of the API document.
    app.add_api_route("/", routes.page_form, methods=["GET", "HEAD"], include_in_schema=False)
    app.add_api_route("/", routes.page_submit, methods=["POST"], include_in_schema=False)


def _add_error_handlers(app) -> None:
    from fastapi.exceptions import RequestValidationError
    from starlette.exceptions import HTTPException as StarletteHTTPException

    from . import routes
    from .apierror import ApiError

    app.add_exception_handler(ApiError, routes.api_error)
    app.add_exception_handler(StarletteHTTPException, routes.http_error)
    app.add_exception_handler(RequestValidationError, routes.validation_error)
    app.add_exception_handler(Exception, routes.internal_error)


def _document_security(app, metrics_token: bool) -> None:
    """With tokens on, the OpenAPI document says so (Swagger UI then offers 'Authorize')."""
    make = app.openapi

    def openapi():
        if app.openapi_schema is None:
            doc = make()
            doc.setdefault("components", {})["securitySchemes"] = {
                "bearer": {"type": "http", "scheme": "bearer", "description": "a token from the server's tokens file"}}
            doc["security"] = [{"bearer": []}]
            unauthorized = {"description": "No token, or one not accepted",
                            "content": {"application/json": {"schema": _ERROR_SCHEMA}}}
            for path, ops in doc["paths"].items():
                for op in ops.values():
                    if path == "/healthz" or (path == "/metrics" and not metrics_token):
                        op["security"] = []
                    else:
                        op.setdefault("responses", {})["401"] = unauthorized
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi


def create_app(config: ServiceConfig | None = None, **overrides):
    """The ASGI app. ``create_app(workers=2, max_frames=1000)`` overrides single limits.

    Returns the outer :class:`~.middleware.RequestContext` layer around the access layer
    (:class:`~.access.AccessControl`) around the FastAPI app (``.fastapi``); all share
    ``.state``. A bad tokens file or access setting is a UsageError here.
    """
    from fastapi_offline import FastAPIOffline

    from .. import __version__
    from .access import AccessControl, build_access
    from .metrics import Metrics
    from .middleware import RequestContext
    from .pool import WorkerPool

    cfg = replace(config or ServiceConfig(), **overrides)
    store, rate, jobs, trusted = build_access(cfg)  # first: a bad tokens file stops here, before any process starts
    scenes = scene_names()
    pool = WorkerPool(cfg.pool_size(), max_queue=cfg.max_queue)
    metrics = Metrics(pool)
    metrics.tokens_on = store is not None
    app = FastAPIOffline(
        title="kaihara-kf",
        version=__version__,
        summary="Logical keyframes of motion-capture clips, rendered headless",
        description=f"Upload {_formats_description()}; get its logical keyframes or a contact sheet. "
                    "Errors are JSON {error, detail, request_id}. A browser form is at /.",
        lifespan=_lifespan,
        # Swagger UI would otherwise ask a public validator about the document.
        swagger_ui_parameters={"validatorUrl": None},
    )
    limits = (f"Limits: {cfg.max_upload_bytes / 1048576:g} MB per upload, {cfg.max_frames} frames per clip, "
              f"{cfg.timeout_s:g} s per request.")
    app.state.service = ServiceState(cfg, pool, metrics, scenes, __version__, _page_choices(scenes), limits, store)
    _add_routes(app, scenes, cfg)
    _add_error_handlers(app)
    if store is not None:
        _document_security(app, cfg.metrics_token is not None)
    guarded = AccessControl(app, store=store, rate=rate, jobs=jobs, metrics=metrics)
    # Outermost, outside Starlette's own error layer, so even a 500 carries the request id.
    from .pages import DOCS_CSP

    docs = {path: {"Content-Security-Policy": DOCS_CSP} for path in ("/docs", "/redoc", "/docs/oauth2-redirect")}
    outer = RequestContext(guarded, metrics=metrics, max_concurrency=cfg.max_concurrency, log_format=cfg.log_format,
                           path_headers=docs, trusted_proxies=trusted)
    outer.state = app.state
    outer.fastapi = app
    return outer
