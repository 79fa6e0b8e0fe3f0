"""Render presets: ``scenes/*.toml`` loaded into a frozen :class:`Scene`.

A scene file has the tables ``[sheet] [tile] [figure] [lights] [floor] [camera]
[labels] [motion]``; every key is optional and a missing one takes the value of
``scenes/default.toml`` (the dataclass defaults below equal that file; a test
checks it). Unknown tables or keys and bad values raise
:class:`~kaihara_kf.errors.SceneError` naming the file and the key.

``load_scene("paper")`` reads ``scenes/paper.toml``; anything with a path
separator or a ``.toml`` suffix is read as a path, and so is any other name that
is not a preset but names something on disk (so a FIFO or a folder given by name
is said to be one). Files are read through :func:`kaihara_kf.io.read_bounded`.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import SceneError
from ..options import LAYOUTS, MAX_GHOSTS
from ..resources import scenes_dir

__all__ = ["Scene", "SheetStyle", "TileStyle", "FigureStyle", "LightStyle", "FloorStyle",
           "CameraStyle", "LabelStyle", "MotionStyle", "SCENES_DIR", "scene_names", "load_scene", "resolve_scene"]

#: Where the named presets live: the repository's ``scenes/``, shipped in the wheel
#: as package data (:func:`kaihara_kf.resources.scenes_dir`).
SCENES_DIR = scenes_dir()

FLOORS = ("shadow", "grid", "none")
#: ``motion.trails`` and ``motion.root_path``: always, never, or in the layouts where they
#: read best (:data:`kaihara_kf.render.cues.AUTO_TRAIL_LAYOUTS`, ``AUTO_PATH_LAYOUTS``).
AUTO_ON_OFF = ("auto", "on", "off")

RGB = tuple  # (r, g, b) ints 0..255


def _key(default, kind: str, *rule):
    """One scene key, declared once: its default (as in ``scenes/default.toml``) and its rule.

    kind : 'int' or 'float' (then the inclusive lo, hi), 'bool', 'colour', or 'choice'
    (then the allowed values).
    """
    return field(default=default, metadata={"rule": (kind, *rule)})


@dataclass(frozen=True)
class SheetStyle:
    layout: str = _key("grid", "choice", LAYOUTS)
    background: RGB = _key((0xF3, 0xF2, 0xEE), "colour")
    columns: int = _key(8, "int", 0, 64)
    padding: int = _key(10, "int", 0, 200)
    header: bool = _key(True, "bool")
    plot: bool = _key(True, "bool")
    plot_height: int = _key(132, "int", 24, 1000)
    uniform_row: bool = _key(True, "bool")


@dataclass(frozen=True)
class TileStyle:
    width: int = _key(176, "int", 16, 4096)
    height: int = _key(240, "int", 16, 4096)
    background: RGB = _key((0xFF, 0xFF, 0xFF), "colour")
    margin: float = _key(0.07, "float", 0.0, 0.4)
    #: Figures shorter than this (px) grow every tile by one factor (at most 2.5x); 0 = off.
    min_figure_height: int = _key(0, "int", 0, 4096)


@dataclass(frozen=True)
class FigureStyle:
    left: RGB = _key((0x2B, 0x6C, 0xC4), "colour")
    right: RGB = _key((0xE4, 0x6B, 0x28), "colour")
    centre: RGB = _key((0x8D, 0x8D, 0x8D), "colour")
    radius: float = _key(0.02, "float", 0.002, 0.2)
    joint_scale: float = _key(1.08, "float", 0.5, 4.0)
    head_scale: float = _key(0.058, "float", 0.0, 0.3)


@dataclass(frozen=True)
class LightStyle:
    ambient: float = _key(0.45, "float", 0.0, 1.0)
    key: float = _key(3.2, "float", 0.0, 50.0)
    fill: float = _key(1.4, "float", 0.0, 50.0)


@dataclass(frozen=True)
class FloorStyle:
    kind: str = _key("shadow", "choice", FLOORS)
    colour: RGB = _key((0, 0, 0), "colour")
    opacity: float = _key(0.28, "float", 0.0, 1.0)


@dataclass(frozen=True)
class CameraStyle:
    elevation: float = _key(14.0, "float", -89.0, 89.0)


@dataclass(frozen=True)
class LabelStyle:
    size: int = _key(13, "int", 6, 96)
    colour: RGB = _key((0x30, 0x30, 0x30), "colour")


@dataclass(frozen=True)
class MotionStyle:
    """Motion cues (:mod:`kaihara_kf.render.cues`): trails, the root path, ghosts."""

    trails: str = _key("auto", "choice", AUTO_ON_OFF)
    root_path: str = _key("auto", "choice", AUTO_ON_OFF)
    ghosts: int = _key(0, "int", 0, MAX_GHOSTS)


@dataclass(frozen=True)
class Scene:
    """One render preset. Colours are ``(r, g, b)`` ints; sizes in pixels."""

    name: str = "default"
    sheet: SheetStyle = field(default_factory=SheetStyle)
    tile: TileStyle = field(default_factory=TileStyle)
    figure: FigureStyle = field(default_factory=FigureStyle)
    lights: LightStyle = field(default_factory=LightStyle)
    floor: FloorStyle = field(default_factory=FloorStyle)
    camera: CameraStyle = field(default_factory=CameraStyle)
    labels: LabelStyle = field(default_factory=LabelStyle)
    motion: MotionStyle = field(default_factory=MotionStyle)

    def to_dict(self) -> dict:
        """JSON-able form (colours as ``#rrggbb``) for sidecars."""
        out: dict = {"name": self.name}
        for f in dataclasses.fields(self):
            if f.name == "name":
                continue
            table = getattr(self, f.name)
            out[f.name] = {k: (_hex(v) if _is_colour_key(f.name, k) else v)
                           for k, v in dataclasses.asdict(table).items()}
        return out


# --- validation -----------------------------------------------------------------

# The tables and their keys' rules, read from the dataclasses above (each key declared once).
_TABLES: dict[str, Any] = {f.name: f.default_factory for f in dataclasses.fields(Scene) if f.name != "name"}
_RULES = {f"{table}.{key.name}": key.metadata["rule"]
          for table, cls in _TABLES.items() for key in dataclasses.fields(cls)}

_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def _is_colour_key(table: str, key: str) -> bool:
    return _RULES.get(f"{table}.{key}", ("",))[0] == "colour"


def _hex(rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def _check(path, key: str, value):
    rule = _RULES[key]
    kind = rule[0]
    if kind == "bool":
        if not isinstance(value, bool):
            raise SceneError(path, key, f"expected true or false, got {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(path, key, f"expected a whole number, got {value!r}")
        if not rule[1] <= value <= rule[2]:
            raise SceneError(path, key, f"must be between {rule[1]} and {rule[2]}, got {value}")
        return value
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(path, key, f"expected a number, got {value!r}")
        value = float(value)
        if not rule[1] <= value <= rule[2]:  # also rejects nan
            raise SceneError(path, key, f"must be between {rule[1]:g} and {rule[2]:g}, got {value:g}")
        return value
    if kind == "colour":
        m = _HEX.match(value) if isinstance(value, str) else None
        if not m:
            raise SceneError(path, key, f"expected a colour like \"#3366cc\", got {value!r}")
        h = m.group(1)
        return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))
    choices = rule[1]
    if value not in choices:
        raise SceneError(path, key, f"expected one of {', '.join(choices)}, got {value!r}")
    return value


def scene_from_mapping(data: dict, *, path=None, name: str = "custom") -> Scene:
    """Validate a parsed TOML mapping into a :class:`Scene` (missing keys → defaults)."""
    tables = {}
    for tname, tvalue in data.items():
        if tname not in _TABLES:
            raise SceneError(path, tname, f"unknown table; known: {', '.join(_TABLES)}")
        if not isinstance(tvalue, dict):
            raise SceneError(path, tname, "expected a table like [" + tname + "]")
        cls = _TABLES[tname]
        known = [f.name for f in dataclasses.fields(cls)]
        values = {}
        for key, value in tvalue.items():
            if key not in known:
                raise SceneError(path, f"{tname}.{key}", f"unknown key; known in [{tname}]: {', '.join(known)}")
            values[key] = _check(path, f"{tname}.{key}", value)
        tables[tname] = cls(**values)
    return Scene(name=name, **tables)


def scene_names() -> list[str]:
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_scene(spec: str | Path) -> Scene:
    """A scene by preset name (``scenes/NAME.toml``) or by path."""
    import tomllib

    text = str(spec)
    if isinstance(spec, Path) or "/" in text or "\\" in text or text.endswith(".toml"):
        path = Path(spec)
        name = path.stem
    else:
        path = SCENES_DIR / f"{text}.toml"
        name = text
        if not path.is_file() and os.path.lexists(text):
            path, name = Path(text), Path(text).stem  # no such preset, but a path by that name: read it
        elif not path.is_file():
            raise SceneError(None, None, f"no scene named '{text}'; choose one of "
                             f"{', '.join(scene_names()) or '(none found)'} or give a path to a .toml file")
    from ..errors import InputError
    from ..io import PathError, read_bounded

    try:
        raw = read_bounded(path, "scene")  # regular files only, a few kB: not /dev/zero, not a FIFO
    except (PathError, InputError) as exc:
        raise SceneError(path, None, f"cannot read scene file: {exc.detail}", option="scene") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SceneError(path, None, f"not valid TOML: {exc}") from None
    return scene_from_mapping(data, path=path, name=name)


def resolve_scene(scene) -> Scene:
    """Accept a :class:`Scene`, a preset name or a path."""
    if isinstance(scene, Scene):
        return scene
    if scene is None:
        return load_scene("default")
    return load_scene(scene)
