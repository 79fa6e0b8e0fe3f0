"""The upload page at ``/``: a plain HTML form, and the page of its answer.

Works without JavaScript (multipart POST to ``/``, the answer is a whole page); a few
lines of script (``static/service.js``) add a busy indicator and drag-and-drop. No
external URL: the sheet comes back inline as a ``data:`` URL, and the styles and the
script are inlined from ``kaihara_kf/static/``. The HTML is in
``kaihara_kf/templates/service/`` (Jinja2, every value escaped).
"""

from __future__ import annotations

import base64
import json

from .. import templates

__all__ = ["form_page", "result_page", "error_page", "PAGE_CSP", "DOCS_CSP"]

#: Inline styles and script only, images from data: URLs, nothing from elsewhere.
PAGE_CSP = ("default-src 'none'; img-src 'self' data:; style-src 'unsafe-inline'; "
            "script-src 'unsafe-inline'; form-action 'self'; base-uri 'none'; frame-ancestors 'none'")
#: For /docs and /redoc: their bundles come from this server; Redoc's bundle would still
#: fetch a logo from its vendor's CDN, which this policy stops in the browser.
DOCS_CSP = ("default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
            "script-src 'self' 'unsafe-inline' blob:; worker-src 'self' blob:; connect-src 'self'; "
            "font-src 'self' data:; base-uri 'none'; frame-ancestors 'none'")

_FIELDS = ("scene", "layout", "view", "count", "method")


def _values(values: dict | None) -> dict:
    """The form's previous values, each a string ("" when not given)."""
    values = values or {}
    return {k: str(values.get(k) or "") for k in _FIELDS}


def form_page(choices: dict, limits: str, values: dict | None = None, *, error: dict | None = None) -> str:
    """The upload form; ``error`` (``{"error", "detail", "request_id"}``) is shown above it."""
    return templates.render("service/form.html", choices=choices, limits=limits, values=_values(values),
                            error=error)


def error_page(choices: dict, limits: str, values: dict, error: str, detail: str, request_id: str) -> str:
    """The form again, with the error of the upload that failed."""
    return form_page(choices, limits, values, error={"error": error, "detail": detail, "request_id": request_id})


def result_page(choices: dict, limits: str, values: dict, png: bytes, body: dict, request_id: str) -> str:
    """The sheet inline, the keyframe table, the JSON, and the form again."""
    fps = float(body.get("fps") or 0) or None
    keyframes = [{"frame": int(k), "time": f"{(int(k) / fps) if fps else 0:.3f}"}
                 for k in body.get("keyframes", ())]
    return templates.render(
        "service/result.html", choices=choices, limits=limits, values=_values(values),
        clip=str(body.get("clip", "clip")), name=str(body.get("source") or body.get("clip") or "clip"),
        keyframes=keyframes, frames=int(body.get("frames", 0)), fps=fps or 0, request_id=request_id,
        sheet_src="data:image/png;base64," + base64.b64encode(png).decode("ascii"),
        json_text=json.dumps(body, indent=2))
