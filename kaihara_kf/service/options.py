"""Request options: validated, and documented in OpenAPI, from :data:`kaihara_kf.options.OPTIONS`.

The service offers the table's read, select and render options whose ``shells``
include ``service``: not those that name files on the server (``skeleton`` is an
upload, ``mapping`` is not offered) nor the GL ``backend`` (the server's choice);
plus ``format`` (png|json) of ``/v1/summaries``. ``scene`` is narrowed to the
server's preset names and ``count`` to :data:`kaihara_kf.options.MAX_REQUEST_COUNT`.
Views are checked by the one view parser (:func:`kaihara_kf.options.parse_view`),
whose grammar the schema publishes as its pattern.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..errors import UsageError
from ..io import FORMATS as MOTION_FORMATS
from ..io import formats_text
from ..options import MAX_REQUEST_COUNT, OPTIONS, UNITS, VIEW_PATTERN, Option, RequestOptions, check_option, parse_view
from ..render.scenes import scene_names as _scene_names
from .apierror import ApiError

__all__ = ["JobOptions", "FORMATS", "option_names", "parse_options", "form_schema", "scene_names", "upload_fields"]

#: What ``/v1/summaries`` answers with (the ``format`` field): not motion formats.
FORMATS = ("png", "json")
_UNIT_PATTERN = rf"^(?:{'|'.join(UNITS)}|\d{{1,6}}(?:\.\d{{1,9}})?(?:[eE][+-]?\d{{1,3}})?)$"


def scene_names() -> tuple[str, ...]:
    """Preset names the ``scene`` option accepts (``scenes/*.toml`` stems)."""
    return tuple(_scene_names())


def _offered(op: str) -> tuple[Option, ...]:
    groups = ("read", "select", "render") if op == "summary" else ("read", "select")
    return tuple(o for o in OPTIONS if o.group in groups and "service" in o.shells)


def option_names(op: str) -> tuple[str, ...]:
    names = tuple(o.name for o in _offered(op))
    return names + (("format",) if op == "summary" else ())


@dataclass(frozen=True)
class JobOptions(RequestOptions):
    """The validated options of one request (``None``: the library's default), and the answer's ``format``."""

    format: str = "png"


def _check(name: str, text: str):
    try:
        return check_option(name, text)  # the message starts with the field's name, as a client sends it
    except UsageError as exc:
        raise ApiError(422, "invalid_option", str(exc)) from None


def parse_options(op: str, raw: dict[str, str], scenes: tuple[str, ...]) -> JobOptions:
    """Validate the option strings of one request (query and form merged)."""
    allowed = option_names(op)
    for key in raw:
        if key not in allowed:
            where = "/v1/summaries" if op == "summary" else "/v1/keyframes"
            raise ApiError(422, "unknown_option",
                           f"'{key[:40]}' is not an option of {where}; known: {', '.join(allowed)}")
    out: dict[str, Any] = {}
    for opt in _offered(op):
        if opt.name not in raw or opt.name in ("scene", "view"):
            continue
        out[opt.name] = _check(opt.name, raw[opt.name])
    if out.get("count") is not None and out["count"] > MAX_REQUEST_COUNT:
        raise ApiError(422, "invalid_option",
                       f"count: this server draws at most {MAX_REQUEST_COUNT} keyframes, got {out['count']}")
    if op == "summary":
        scene = raw.get("scene", "default")
        if scene not in scenes:
            raise ApiError(422, "unknown_scene",
                           f"scene '{scene[:40]}' is not a preset of this server; GET /v1/scenes lists them")
        out["scene"] = scene
        view = raw.get("view", "auto").strip().lower()
        try:
            parse_view(view)
        except UsageError as exc:
            raise ApiError(422, "invalid_option", str(exc)) from None
        out["view"] = view
        fmt = raw.get("format", "png")
        if fmt not in FORMATS:
            raise ApiError(422, "invalid_option", f"format: '{fmt[:40]}' is not one of {', '.join(FORMATS)}")
        out["format"] = fmt
    return JobOptions(**out)


def _property(opt: Option, scenes: tuple[str, ...]) -> dict:
    doc: dict[str, Any] = {"description": opt.help_text()}
    if opt.kind in ("int", "float"):
        doc["type"] = "integer" if opt.kind == "int" else "number"
        doc["minimum"] = opt.minimum
        doc["maximum"] = min(opt.maximum or MAX_REQUEST_COUNT, MAX_REQUEST_COUNT) if opt.name == "count" else opt.maximum
    elif opt.kind == "choice":
        doc.update(type="string", enum=list(opt.allowed() or ()))
    elif opt.kind == "bool":
        doc["type"] = "boolean"
    elif opt.kind == "unit":
        doc.update(type="string", pattern=_UNIT_PATTERN)
    elif opt.name == "scene":
        doc.update(type="string", enum=list(scenes), default="default",
                   description="render preset name (GET /v1/scenes)")
    elif opt.name == "view":
        doc.update(type="string", pattern=VIEW_PATTERN, default="auto")
    else:
        doc["type"] = "string"
    return doc


def upload_fields() -> dict:
    """What the upload's file fields accept, from :data:`kaihara_kf.io.FORMATS` (schema, form, docs).

    ``motion_accept`` / ``skeleton_accept``: suffixes as an HTML ``accept`` list;
    ``motion_text`` / ``skeleton_text`` / ``skeleton_for``: the same in words.
    """
    needing = [f for f in MOTION_FORMATS.values() if f.needs_skeleton]
    skeletons = list(dict.fromkeys(f.skeleton_suffix for f in needing if f.skeleton_suffix))
    return {
        "motion_accept": ",".join(MOTION_FORMATS), "motion_text": formats_text(" or "),
        "skeleton_accept": ",".join(skeletons), "skeleton_text": " or ".join(skeletons),
        "skeleton_for": " or ".join(f.suffix for f in needing),
    }


def form_schema(op: str, scenes: tuple[str, ...]) -> dict:
    """The multipart form's JSON schema: the files, then one property per offered option."""
    files = upload_fields()
    props: dict[str, Any] = {
        "motion": {"type": "string", "format": "binary",
                   "description": f"the motion file; its name must end in {files['motion_text']}"},
        "skeleton": {"type": "string", "format": "binary",
                     "description": f"the {files['skeleton_text']} skeleton (only with {files['skeleton_for']})"},
    }
    for opt in _offered(op):
        props[opt.name] = _property(opt, scenes)
    if op == "summary":
        props["format"] = {"type": "string", "enum": list(FORMATS), "default": "png"}
    return {"type": "object", "required": ["motion"], "properties": props, "additionalProperties": False}
