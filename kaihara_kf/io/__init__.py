"""Format readers, chosen by file suffix from one dispatch table.

Adding a format = one module exposing ``read(path, skeleton_path, options)``
returning a :class:`~kaihara_kf.model.Clip`, plus one entry in :data:`READERS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module
from pathlib import Path

from ..errors import UsageError

__all__ = ["ReadOptions", "READERS", "MOTION_SUFFIXES", "read_motion"]


@dataclass(frozen=True)
class ReadOptions:
    """Reader overrides; ``None`` means "use the file's or guess".

    fps : frames per second (AMC has none: 120 is CMU's rate).
    unit : 'm', 'cm', 'mm', 'in', 'cmu' (1/0.45 inch, CMU's own conversions) or a float
        (metres per file unit) — BVH only.
    up : 'y' or 'z' — BVH only.
    mapping : path of a TOML landmark mapping — BVH only.
    """

    fps: float | None = None
    unit: str | float | None = None
    up: str | None = None
    mapping: str | None = None


#: suffix -> "module:function"; modules are imported only when used.
READERS: dict[str, str] = {
    ".amc": "kaihara_kf.io.asfamc:read",
    ".bvh": "kaihara_kf.io.bvh:read",
}

MOTION_SUFFIXES: tuple[str, ...] = tuple(READERS)


def read_motion(motion, skeleton=None, options: ReadOptions | None = None):
    """Read a motion file (and its skeleton where the format needs one) into a Clip."""
    path = Path(motion)
    suffix = path.suffix.lower()
    if suffix not in READERS:
        known = ", ".join(sorted(READERS))
        raise UsageError(f"{path.name}: unknown motion format '{suffix or '(none)'}'; known: {known}")
    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    module_name, func_name = READERS[suffix].split(":")
    reader = getattr(import_module(module_name), func_name)
    return reader(path, None if skeleton is None else Path(skeleton), options or ReadOptions())
