"""Reading one version of a motion: from a path, or from bytes (a git revision, an upload).

Both go through the readers' one table (:mod:`kaihara_kf.io`) and the pipeline's
stage checks (:func:`kaihara_kf.pipeline.check_clip`, :func:`~kaihara_kf.pipeline.run_kinematics`),
so a diff accepts and rejects exactly what ``render`` does, with the same messages.
"""

from __future__ import annotations

from dataclasses import dataclass

from .model import Version

__all__ = ["ReadSettings", "read_version", "read_version_bytes"]


@dataclass(frozen=True)
class ReadSettings:
    """The reader options a diff passes to both versions (``None``: the file's own or guessed)."""

    fps: float | None = None
    unit: str | float | None = None
    up: str | None = None
    mapping: str | None = None


def read_version(path, skeleton=None, settings: ReadSettings | None = None, *, label: str | None = None) -> Version:
    """Read ``path`` (and its skeleton: given, or found by the companion rule) into a :class:`Version`."""
    from ..pipeline import load_clip, run_kinematics

    s = settings or ReadSettings()
    clip = load_clip(path, skeleton, fps=s.fps, unit=s.unit, up=s.up, mapping=s.mapping)
    return Version(clip=clip, poses=run_kinematics(clip), label=label or str(path))


def read_version_bytes(data: bytes, name: str, *, skeleton: bytes | None = None, skeleton_name: str | None = None,
                       settings: ReadSettings | None = None, label: str | None = None) -> Version:
    """The same from bytes; ``name`` (its suffix picks the format) is what messages call the file."""
    import numpy as np

    from ..io import ReadOptions, read_motion_bytes
    from ..options import check_option
    from ..pipeline import check_clip, run_kinematics

    s = settings or ReadSettings()
    options = ReadOptions(fps=check_option("fps", s.fps), unit=s.unit, up=s.up, mapping=s.mapping)
    with np.errstate(all="ignore"):  # absurd values are reported by the stage checks
        clip = read_motion_bytes(data, name, skeleton=skeleton, skeleton_name=skeleton_name, options=options)
    clip = check_clip(clip)
    return Version(clip=clip, poses=run_kinematics(clip), label=label or name)
