"""``kaihara-kf inspect``: what the reader and the resolver made of a motion file.

Landmark → point, how the landmarks were found (a naming family, a mapping
file or the skeleton's shape), length unit, up axis, frame rate, frame count,
calibration frames, which points are drawn as the body, and every warning.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .calibration import calibration_warning, detect_calibration_frames
from .errors import MappingError, UsageError
from .io import format_for
from .io.mapping import choose
from .kinematics import forward_kinematics
from .options import UNITS
from .pipeline import load_clip

__all__ = ["Inspection", "inspect_clip", "inspect_file", "format_inspection"]


@dataclass(frozen=True)
class Inspection:
    """What was resolved for one clip (all plain Python values; :meth:`to_dict` is JSON-able).

    landmarks : landmark -> point name.
    resolved_by : 'CMU BVH conversion', "the skeleton's shape", 'user mapping ...'.
    unit : a word from :data:`kaihara_kf.options.UNITS` or ``'<x> m/unit'``; metres_per_unit its factor.
    height_m : standing height of the body points (90th percentile over frames of the vertical extent).
    body_points / other_points : point names drawn as the body / not (floor root, face, fingers ...).
    """

    clip: str
    source: str
    format: str
    frames: int
    fps: float
    duration_s: float
    unit: str
    metres_per_unit: float
    up: str
    height_m: float
    resolved_by: str
    landmarks: dict
    calibration_frames: int
    body_points: tuple
    other_points: tuple
    warnings: tuple

    def __repr__(self) -> str:
        return (f"Inspection({self.clip!r}, {self.format}, {self.frames} frames at {self.fps:g} fps, "
                f"unit {self.unit}, up {self.up}, {len(self.landmarks)} landmarks by {self.resolved_by}, "
                f"{len(self.body_points)} body points)")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["body_points"], d["other_points"], d["warnings"] = (list(self.body_points), list(self.other_points),
                                                              list(self.warnings))
        return d


def _unit_label(factor: float) -> str:
    for word, value in UNITS.items():
        if abs(value - factor) <= 1e-12 * max(value, factor):
            return word
    return f"{factor:g} m/unit"


def _resolved_by(clip, mapping) -> str:
    if mapping:
        return f"user mapping {mapping}"
    sk = clip.skeleton
    # The rest pose as the reader saw it: a BVH reader zeroes the OFFSET on translated
    # axes, so put frame 0's translation back there.
    offsets = np.array(sk.offsets, dtype=np.float64)
    for p, (chans, sl) in enumerate(zip(sk.channels, sk.channel_slices())):
        for i, c in enumerate(chans):
            if c[0] == "t" and sk.convention == "bvh":
                offsets[p, "xyz".index(c[1])] = clip.values[0, sl.start + i]
    rest = np.zeros((sk.n_points, 3))
    for p in range(1, sk.n_points):
        rest[p] = rest[sk.parents[p]] + offsets[p]
    families = ("cmu-asf",) if sk.convention == "asf" else ("mixamo", "cmu-asf-joints", "cmu-bvh")
    try:
        found = choose(sk.names, sk.parents, rest, families)
    except MappingError:
        return "the skeleton's shape"
    if found.landmarks == dict(sk.landmarks):
        return found.description
    return "the skeleton's shape"


def inspect_clip(clip, *, mapping=None) -> Inspection:
    """Resolve everything for a read :class:`~kaihara_kf.model.Clip` (runs kinematics once)."""
    sk = clip.skeleton
    poses = forward_kinematics(clip)
    body = poses.body if poses.body is not None else np.ones(sk.n_points, dtype=bool)
    heights = poses.positions[:, body, 1]
    height = float(np.percentile(heights.max(axis=1) - heights.min(axis=1), 90))
    calibration = detect_calibration_frames(clip, poses)
    warnings = list(clip.warnings)
    if calibration:
        warnings.append(calibration_warning(clip.name, calibration))
    fmt = _format_label(clip)
    return Inspection(
        clip=clip.name, source=str(clip.source), format=fmt, frames=clip.n_frames, fps=float(clip.fps),
        duration_s=round(clip.n_frames / clip.fps, 6), unit=_unit_label(sk.length_to_metres),
        metres_per_unit=float(sk.length_to_metres), up=sk.up, height_m=round(height, 4),
        resolved_by=_resolved_by(clip, mapping),
        landmarks={k: sk.names[v] for k, v in sk.landmarks.items()},
        calibration_frames=int(calibration),
        body_points=tuple(n for n, b in zip(sk.names, body) if b),
        other_points=tuple(n for n, b in zip(sk.names, body) if not b),
        warnings=tuple(warnings),
    )


def inspect_file(motion, skeleton=None, *, fps=None, unit=None, up=None, mapping=None) -> Inspection:
    """Read ``motion`` (and its skeleton) with the usual options and inspect it."""
    clip = load_clip(motion, skeleton, fps=fps, unit=unit, up=up, mapping=mapping)
    return inspect_clip(clip, mapping=mapping)


def _format_label(clip) -> str:
    """The format's short name from :data:`kaihara_kf.io.FORMATS` (by the source's suffix)."""
    try:
        fmt = format_for(clip.source or "")
    except UsageError:  # a clip built in memory: no file name
        return clip.skeleton.convention.upper()
    return fmt.label or fmt.suffix.lstrip(".").upper()


def format_inspection(info: Inspection, max_names: int = 12) -> str:
    """Human-readable report, one fact per line."""
    def names(seq):
        shown = ", ".join(seq[:max_names])
        return shown + (f", ... ({len(seq)})" if len(seq) > max_names else "")

    lines = [
        f"{info.clip}: {info.format}, {info.frames} frames at {info.fps:g} fps ({info.duration_s:g} s)",
        f"  unit: {info.unit} ({info.metres_per_unit:g} m per file unit); up: {info.up}; "
        f"height {info.height_m:.2f} m",
        f"  landmarks by {info.resolved_by}:",
    ]
    lines += [f"    {lm:13s} {name}" for lm, name in info.landmarks.items()]
    lines.append(f"  calibration frames: {info.calibration_frames}")
    lines.append(f"  body points: {len(info.body_points)} of {len(info.body_points) + len(info.other_points)}")
    if info.other_points:
        lines.append(f"  not drawn: {names(list(info.other_points))}")
    if info.warnings:
        lines.append("  warnings:")
        lines += [f"    {w}" for w in info.warnings]
    return "\n".join(lines)
