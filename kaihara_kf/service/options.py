"""Request options: validated, and documented in OpenAPI, from :data:`kaihara_kf.options.OPTIONS`.

The service offers the table's options minus those that name files on the server
(``skeleton`` is an upload, ``mapping`` is not offered) and the GL ``backend`` (the
server's choice), plus ``format`` (png|json) of ``/v1/summaries``. ``scene`` is narrowed
to the server's preset names and ``count`` to :data:`~.config.MAX_COUNT`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from ..options import OPTIONS, UNITS, Option, check_option
from .apierror import ApiError
from .config import MAX_COUNT

__all__ = ["JobOptions", "FORMATS", "option_names", "parse_options", "form_schema", "scene_names"]

FORMATS = ("png", "json")
_NOT_OFFERED = {"skeleton", "mapping", "backend"}
_NUMBER = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)"
_VIEW_RE = re.compile(rf"^(?:auto|front|side|top|{_NUMBER},{_NUMBER})$")
_UNIT_PATTERN = rf"^(?:{'|'.join(UNITS)}|\d{{1,6}}(?:\.\d{{1,9}})?(?:[eE][+-]?\d{{1,3}})?)$"


def scene_names() -> tuple[str, ...]:
    """Preset names the ``scene`` option accepts (``scenes/*.toml`` stems)."""
    from ..render.scenes import scene_names as _names

    return tuple(_names())


def _offered(op: str) -> tuple[Option, ...]:
    groups = ("read", "select", "render") if op == "summary" else ("read", "select")
    return tuple(o for o in OPTIONS if o.group in groups and o.name not in _NOT_OFFERED)


def option_names(op: str) -> tuple[str, ...]:
    names = tuple(o.name for o in _offered(op))
    return names + (("format",) if op == "summary" else ())


@dataclass(frozen=True)
class JobOptions:
    """The validated options of one request (``None``: the library's default)."""

    fps: float | None = None
    unit: str | float | None = None
    up: str | None = None
    method: str | None = None
    count: int | None = None
    delta: float | None = None
    gamma: float | None = None
    scene: str = "default"
    layout: str | None = None
    view: str = "auto"
    trails: bool | None = None
    ghosts: int | None = None
    format: str = "png"

    def read_kwargs(self) -> dict:
        return {"fps": self.fps, "unit": self.unit, "up": self.up}

    def select_kwargs(self) -> dict:
        return {"count": self.count, "delta": self.delta, "gamma": self.gamma, "method": self.method}


def _check(name: str, text: str):
    from ..errors import UsageError

    try:
        return check_option(name, text, label=name)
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
    if out.get("count") is not None and out["count"] > MAX_COUNT:
        raise ApiError(422, "invalid_option",
                       f"count: this server draws at most {MAX_COUNT} keyframes, got {out['count']}")
    if op == "summary":
        scene = raw.get("scene", "default")
        if scene not in scenes:
            raise ApiError(422, "unknown_scene",
                           f"scene '{scene[:40]}' is not a preset of this server; GET /v1/scenes lists them")
        out["scene"] = scene
        view = raw.get("view", "auto").strip().lower()
        if not _VIEW_RE.match(view) or (view.count(",") and not -90 <= float(view.split(",")[1]) <= 90):
            raise ApiError(422, "invalid_option", f"view: expected auto, front, side, top or AZ,EL in degrees "
                                                  f"with EL from -90 to 90, got '{view[:40]}'")
        out["view"] = view
        fmt = raw.get("format", "png")
        if fmt not in FORMATS:
            raise ApiError(422, "invalid_option", f"format: '{fmt[:40]}' is not one of {', '.join(FORMATS)}")
        out["format"] = fmt
    return JobOptions(**out)


def _property(opt: Option, scenes: tuple[str, ...]) -> dict:
    doc: dict[str, Any] = {"description": opt.help}
    if opt.kind in ("int", "float"):
        doc["type"] = "integer" if opt.kind == "int" else "number"
        doc["minimum"] = opt.minimum
        doc["maximum"] = min(opt.maximum, MAX_COUNT) if opt.name == "count" else opt.maximum
    elif opt.kind == "choice":
        doc.update(type="string", enum=list(opt.allowed()))
    elif opt.kind == "bool":
        doc["type"] = "boolean"
    elif opt.kind == "unit":
        doc.update(type="string", pattern=_UNIT_PATTERN)
    elif opt.name == "scene":
        doc.update(type="string", enum=list(scenes), default="default",
                   description="render preset name (GET /v1/scenes)")
    elif opt.name == "view":
        doc.update(type="string", pattern=_VIEW_RE.pattern, default="auto")
    else:
        doc["type"] = "string"
    return doc


def form_schema(op: str, scenes: tuple[str, ...]) -> dict:
    """The multipart form's JSON schema: the files, then one property per offered option."""
    props: dict[str, Any] = {
        "motion": {"type": "string", "format": "binary",
                   "description": "the motion file; its name must end in .amc or .bvh"},
        "skeleton": {"type": "string", "format": "binary", "description": "the .asf skeleton (only with .amc)"},
    }
    for opt in _offered(op):
        props[opt.name] = _property(opt, scenes)
    if op == "summary":
        props["format"] = {"type": "string", "enum": list(FORMATS), "default": "png"}
    return {"type": "object", "required": ["motion"], "properties": props, "additionalProperties": False}
