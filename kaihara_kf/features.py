"""The 17 logical features (SPEC section 2, after Müller, Röder & Clausen 2005).

Each feature is a declarative :class:`FeatureSpec` — a name, a kind and the
landmarks it reads — evaluated in bulk over all frames. All values are metres.

Kinds
-----
distance      ‖a − b‖
front         signed distance of x to the plane through (a, b, c); the normal is
              (b − a) × (c − a) turned to point the way the body faces, so
              positive = in front
raised        signed distance of x to the plane through the thorax end whose
              normal is the thorax bone's direction; positive = above the chest
height        y of x above the estimated ground

"The way the body faces" is ``(lclavicle − root) × (rclavicle − root)``: with
+y up, the left clavicle on the body's left and a right-handed frame, this
points forward (CMU: +z at rest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import MappingError
from .model import FeatureMatrix, Poses

__all__ = ["FeatureSpec", "FEATURES", "FEATURE_NAMES", "compute_features", "estimate_ground", "facing_normals"]


@dataclass(frozen=True)
class FeatureSpec:
    name: str
    kind: str  # 'distance' | 'front' | 'raised' | 'height'
    points: tuple


FEATURES: tuple[FeatureSpec, ...] = (
    FeatureSpec("lhand_rhand_distance", "distance", ("lhand", "rhand")),
    FeatureSpec("head_lhand_distance", "distance", ("head", "lhand")),
    FeatureSpec("head_rhand_distance", "distance", ("head", "rhand")),
    FeatureSpec("lhand_ltoes_distance", "distance", ("lhand", "ltoes")),
    FeatureSpec("lhand_rtoes_distance", "distance", ("lhand", "rtoes")),
    FeatureSpec("rhand_ltoes_distance", "distance", ("rhand", "ltoes")),
    FeatureSpec("rhand_rtoes_distance", "distance", ("rhand", "rtoes")),
    FeatureSpec("lhand_front_of_body", "front", ("lhand", "root", "lclavicle", "rclavicle")),
    FeatureSpec("rhand_front_of_body", "front", ("rhand", "root", "lclavicle", "rclavicle")),
    FeatureSpec("lhand_above_chest", "raised", ("lhand", "thorax_start", "thorax")),
    FeatureSpec("rhand_above_chest", "raised", ("rhand", "thorax_start", "thorax")),
    FeatureSpec("ltoes_front_of_rleg", "front", ("ltoes", "root", "rhipjoint", "rfoot")),
    FeatureSpec("rtoes_front_of_lleg", "front", ("rtoes", "root", "lhipjoint", "lfoot")),
    FeatureSpec("lhand_height", "height", ("lhand",)),
    FeatureSpec("rhand_height", "height", ("rhand",)),
    FeatureSpec("lfoot_height", "height", ("lfoot",)),
    FeatureSpec("rfoot_height", "height", ("rfoot",)),
)

FEATURE_NAMES: tuple[str, ...] = tuple(f.name for f in FEATURES)

_EPS = 1e-12


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _EPS)


def facing_normals(poses: Poses) -> np.ndarray:
    """``(F, 3)`` unit vectors pointing the way the body faces."""
    root, lc, rc = poses.point("root"), poses.point("lclavicle"), poses.point("rclavicle")
    return _unit(np.cross(lc - root, rc - root))


def estimate_ground(poses: Poses) -> float:
    """Floor height (metres): a low percentile of each frame's lowest point.

    A jump lifts the lowest point only for its flight frames and a cartwheel
    still has hands or feet on the floor, so the 5th percentile over frames is
    the floor whenever most frames touch it, and ignores a few glitch frames.
    """
    lowest = poses.positions[:, :, 1].min(axis=1)
    return float(np.percentile(lowest, 5.0))


def _check_landmarks(poses: Poses) -> None:
    needed = sorted({p for spec in FEATURES for p in spec.points})
    missing = [p for p in needed if p not in poses.landmarks]
    if missing:
        raise MappingError(poses.source or None, None,
                           f"skeleton has no point for landmark(s) {', '.join(missing)}; "
                           "give a landmark mapping file", option="mapping")


def compute_features(poses: Poses) -> FeatureMatrix:
    """Evaluate :data:`FEATURES` for every frame.

    Parameters
    ----------
    poses : Poses
        ``positions`` (F, P, 3) metres, +y up.

    Returns
    -------
    FeatureMatrix
        ``values`` (F, 17) float64 metres, columns named by :data:`FEATURE_NAMES`.
    """
    _check_landmarks(poses)
    ground = estimate_ground(poses)
    facing = facing_normals(poses)
    columns = []
    for spec in FEATURES:
        pts = [poses.point(p) for p in spec.points]
        if spec.kind == "distance":
            col = np.linalg.norm(pts[0] - pts[1], axis=-1)
        elif spec.kind == "front":
            x, a, b, c = pts
            normal = _unit(np.cross(b - a, c - a))
            normal *= np.where(np.einsum("fi,fi->f", normal, facing) < 0, -1.0, 1.0)[:, None]
            col = np.einsum("fi,fi->f", x - a, normal)
        elif spec.kind == "raised":
            x, start, end = pts
            col = np.einsum("fi,fi->f", x - end, _unit(end - start))
        elif spec.kind == "height":
            col = pts[0][:, 1] - ground
        else:  # pragma: no cover - FEATURES is fixed
            raise ValueError(spec.kind)
        columns.append(col)
    return FeatureMatrix(values=np.column_stack(columns), names=FEATURE_NAMES, ground=ground)
