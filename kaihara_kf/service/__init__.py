"""The HTTP service: an ASGI app (FastAPI on uvicorn) over :mod:`kaihara_kf.pipeline`.

::

    POST /v1/summaries   multipart: motion (+ skeleton for .amc); the options of
                         kaihara_kf.options (count, method, delta, gamma, fps, unit, up,
                         scene, layout, view) and format=png|json
                         -> image/png, or JSON {keyframes, features, camera, ...}
    POST /v1/keyframes   the same upload -> JSON keyframes (no rendering)
    GET  /v1/scenes      preset names the ``scene`` option accepts
    GET  /healthz        pool state; 503 when no render worker can run (HEAD too); always open
    GET  /metrics        Prometheus text format
    GET  /               an upload form for browsers (POST / answers a page)
    GET  /docs, /redoc   API docs, served from assets installed with the package
    GET  /openapi.json   the OpenAPI document
    GET/POST /login      with tokens on: the browser's login form (sets a session cookie)

With a tokens file every route but ``/healthz`` needs ``Authorization: Bearer <token>``
(or the login's session cookie); ``/metrics`` is open unless a metrics token is named.

Every error is JSON ``{"error": code, "detail": one line, "request_id": id}``; for a
malformed file the detail is the reader's ``file:line: ...`` message with the
*client's* file name. Every answer carries ``X-Request-ID``.

Along its seams:

=============  =================================================================
config         :class:`ServiceConfig`, the limits
options        request options validated and documented from ``kaihara_kf.options``
upload         the multipart body, streamed and bounded, into bytes
worker         the worker process body: :class:`~.worker.Job` -> :class:`~.worker.Result`
pool           spawned worker processes, deadlines, crash replacement
app, routes    the FastAPI app and its handlers
pages          the HTML upload page
middleware     request ids, client address, access log, metrics, the in-flight cap
access         tokens, the per-client limits (401/403/429), /login and /logout
auth, login    the tokens file and constant-time matching; the browser's session cookie
limits         token buckets, jobs per client, trusted proxies (X-Forwarded-For)
metrics        Prometheus metrics
connections    head deadline, connection cap and JSON protocol answers, around uvicorn
flags          the ``serve`` command's access and TLS flags
server         :func:`serve`: socket, TLS, uvicorn, signals (SIGHUP: tokens), draining
=============  =================================================================

FastAPI, uvicorn and prometheus-client are imported inside :func:`create_app` /
:func:`serve` only.
"""

from .app import create_app
from .config import DEFAULT_MAX_FRAMES, DEFAULT_MAX_UPLOAD_BYTES, DEFAULT_TIMEOUT_S, MAX_COUNT, ServiceConfig
from .options import scene_names
from .server import bind_socket, serve

__all__ = [
    "DEFAULT_MAX_UPLOAD_BYTES",
    "DEFAULT_MAX_FRAMES",
    "DEFAULT_TIMEOUT_S",
    "MAX_COUNT",
    "ServiceConfig",
    "bind_socket",
    "create_app",
    "serve",
    "scene_names",
]
