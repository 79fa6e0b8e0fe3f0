"""One source for every user-facing option: its name, type, range, choices and help.

The CLI builds its arguments from :data:`OPTIONS`, the service validates query
and form fields and writes its OpenAPI schema from the same table, and the
readers, mapping files and archive folder settings (``kaihara.toml``) parse
units with :func:`parse_unit`. Adding an option = one :class:`Option` here.

Ranges are numeric sense, not taste: they keep input-dependent loops bounded
(a frame rate of 1e-200 would make the score plot's tick loop endless; a δ of
1e300 overflows the Gaussian) while accepting every real capture.

This module imports nothing heavy (no numpy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import UsageError

__all__ = [
    "UNITS", "UNIT_ALIASES", "UNIT_WORDS", "parse_unit",
    "UP_AXES", "LAYOUTS", "BACKENDS", "DEFAULT_BACKEND", "VIEW_PRESETS",
    "FPS_RANGE", "WIDTH_RANGE", "COUNT_RANGE", "MAX_GHOSTS", "METRES_PER_UNIT_RANGE",
    "Option", "OPTIONS", "option", "check_option",
]

# --- units -------------------------------------------------------------------

#: unit word -> metres per file unit. ``cmu`` is the CMU ASF length unit
#: (inches / 0.45) that CMU's own BVH conversions keep.
UNITS: dict[str, float] = {
    "m": 1.0,
    "dm": 0.1,
    "cm": 0.01,
    "mm": 0.001,
    "in": 0.0254,
    "cmu": 0.0254 / 0.45,
}
UNIT_ALIASES: dict[str, str] = {
    "metre": "m", "metres": "m", "meter": "m", "meters": "m",
    "decimetre": "dm", "decimetres": "dm", "decimeter": "dm", "decimeters": "dm",
    "centimetre": "cm", "centimetres": "cm", "centimeter": "cm", "centimeters": "cm",
    "millimetre": "mm", "millimetres": "mm", "millimeter": "mm", "millimeters": "mm",
    "inch": "in", "inches": "in", "asf": "cmu",
}
UNIT_WORDS: dict[str, str] = {
    "m": "metres", "dm": "decimetres", "cm": "centimetres", "mm": "millimetres", "in": "inches",
    "cmu": "CMU ASF units (1/0.45 inch)",
}
#: Metres per file unit a number may give (a micrometre to a kilometre).
METRES_PER_UNIT_RANGE = (1e-6, 1e3)

_UNIT_HELP = "m, dm, cm, mm, in, cmu (CMU ASF units, 1/0.45 inch) or metres per file unit, e.g. 0.01"


def parse_unit(value, *, name: str = "--unit") -> tuple[str, float]:
    """A unit word or number -> ``(label, metres per file unit)``; :class:`UsageError` otherwise."""
    if isinstance(value, bool):
        raise UsageError(f"{name} {value!r}: use {_UNIT_HELP}")
    if isinstance(value, (int, float)):
        factor = float(value)
    else:
        text = str(value).strip().lower()
        text = UNIT_ALIASES.get(text, text)
        if text in UNITS:
            return text, UNITS[text]
        try:
            factor = float(text)
        except ValueError:
            raise UsageError(f"{name} {str(value)[:40]!r}: use {_UNIT_HELP}") from None
    lo, hi = METRES_PER_UNIT_RANGE
    if not (math.isfinite(factor) and lo <= factor <= hi):
        raise UsageError(f"{name} {str(value)[:40]!r}: metres per file unit must be from {lo:g} to {hi:g}")
    return f"{factor:g} m/unit", factor


# --- small vocabularies ----------------------------------------------------------

UP_AXES: tuple[str, ...] = ("y", "z")
LAYOUTS: tuple[str, ...] = ("grid", "strip", "overlay", "card")
BACKENDS: tuple[str, ...] = ("osmesa", "egl")
DEFAULT_BACKEND = "osmesa"
VIEW_PRESETS: tuple[str, ...] = ("auto", "front", "side", "top")

#: Frames per second a clip may have (film at 1 fps to high-speed capture).
FPS_RANGE = (1.0, 10_000.0)
#: δ and γ, in frames.
WIDTH_RANGE = (0.5, 100_000.0)
#: Keyframe counts.
COUNT_RANGE = (1, 10_000)
#: Most ghosts (faded in-between poses) per tile or overlay gap.
MAX_GHOSTS = 8


# --- the option table --------------------------------------------------------------


@dataclass(frozen=True)
class Option:
    """One user-facing option.

    name : the Python keyword and service field (``delta``); the CLI flag is ``--name``.
    kind : 'int' | 'float' | 'str' | 'choice' | 'unit' | 'path' | 'bool'
    group : 'read' | 'select' | 'render' — which stage takes it.
    choices : allowed values for 'choice' (a callable returning them, for lazy tables).
    minimum, maximum : inclusive range for 'int' and 'float'.
    """

    name: str
    kind: str
    group: str
    help: str
    metavar: str | None = None
    choices: object = None
    minimum: float | None = None
    maximum: float | None = None
    default: object = None

    def allowed(self) -> tuple | None:
        c = self.choices
        return tuple(c() if callable(c) else c) if c is not None else None


def _methods() -> tuple[str, ...]:
    from .selection import METHODS

    return METHODS


OPTIONS: tuple[Option, ...] = (
    Option("skeleton", "path", "read", "skeleton for .amc (default: SS.asf beside SS_TT.amc)", "ASF"),
    Option("fps", "float", "read", "frame rate (AMC default 120)", "HZ", minimum=FPS_RANGE[0], maximum=FPS_RANGE[1]),
    Option("unit", "unit", "read", f"length unit: {_UNIT_HELP} (default: guessed)", "UNIT"),
    Option("up", "choice", "read", "up axis (default: detected)", choices=UP_AXES),
    Option("mapping", "path", "read", "TOML landmark mapping file for joint names it cannot resolve", "TOML"),
    Option("method", "choice", "select", "keyframe selection method", choices=_methods),
    Option("count", "int", "select", "number of keyframes (default: adaptive)", "N",
           minimum=COUNT_RANGE[0], maximum=COUNT_RANGE[1]),
    Option("delta", "float", "select", "smoothing width δ in frames", "F",
           minimum=WIDTH_RANGE[0], maximum=WIDTH_RANGE[1]),
    Option("gamma", "float", "select", "pull-back width γ in frames", "F",
           minimum=WIDTH_RANGE[0], maximum=WIDTH_RANGE[1]),
    Option("scene", "str", "render", "render preset: default, thumbnail, paper, card or a .toml file", "NAME|PATH",
           default="default"),
    Option("layout", "choice", "render", "grid: keyframes above evenly spaced frames; strip: one or two rows; "
           "overlay: one image along the path of travel; card: the 6 most important poses "
           "(default: the scene's)", choices=LAYOUTS),
    Option("view", "str", "render", "camera: auto (chosen from the motion), front, side, top or "
           "azimuth,elevation in degrees", "auto|front|side|top|AZ,EL", default="auto"),
    Option("backend", "choice", "render", f"offscreen OpenGL (default {DEFAULT_BACKEND})", choices=BACKENDS),
    # Motion cues (kaihara_kf.render.cues): None takes the scene's [motion] table.
    Option("trails", "bool", "render", "draw the paths of the hands and feet since the previous keyframe, and the "
           "root's path on the floor (default: the scene's, which draws them in the overlay and card layouts)"),
    Option("ghosts", "int", "render", "faded in-between poses per tile, or per gap in the overlay (default: the "
           "scene's, 0)", "N", minimum=0, maximum=MAX_GHOSTS),
)

_BY_NAME = {o.name: o for o in OPTIONS}


def option(name: str) -> Option:
    return _BY_NAME[name]


def check_option(name: str, value, *, label: str | None = None):
    """Convert and range-check one option value (text or Python); ``None`` passes through.

    ``label`` is how the message names the option (``--delta`` in the CLI, ``delta``
    in the service); the message is one line saying what is allowed.
    """
    if value is None:
        return None
    opt = _BY_NAME[name]
    label = label or name
    text = value if isinstance(value, str) else None
    if opt.kind == "int":
        try:
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise ValueError
            v = int(value.strip()) if text is not None else int(value)
        except (ValueError, TypeError, OverflowError):
            raise UsageError(f"{label}: expected a whole number, got '{str(value)[:40]}'") from None
        return _in_range(opt, label, v)
    if opt.kind == "float":
        try:
            if isinstance(value, bool):
                raise ValueError
            v = float(value)
        except (ValueError, TypeError, OverflowError):
            raise UsageError(f"{label}: expected a number, got '{str(value)[:40]}'") from None
        if not math.isfinite(v):
            raise UsageError(f"{label}: must be a finite number, got '{str(value)[:40]}'")
        return _in_range(opt, label, v)
    if opt.kind == "choice":
        allowed = opt.allowed()
        v = str(value).strip().lower()
        if v not in allowed:
            raise UsageError(f"{label}: '{str(value)[:40]}' is not one of {', '.join(allowed)}")
        return v
    if opt.kind == "unit":
        parse_unit(value, name=label)
        return value
    if opt.kind == "bool":
        v = _BOOLS.get(str(value).strip().lower()) if not isinstance(value, bool) else value
        if v is None:
            raise UsageError(f"{label}: expected true or false, got '{str(value)[:40]}'")
        return v
    return str(value)


_BOOLS = {"true": True, "1": True, "yes": True, "on": True, "false": False, "0": False, "no": False, "off": False}


def _in_range(opt: Option, label: str, v):
    lo, hi = opt.minimum, opt.maximum
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise UsageError(f"{label}: must be from {lo:g} to {hi:g}, got {v:g}")
    return v
