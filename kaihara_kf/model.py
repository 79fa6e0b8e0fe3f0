"""The data that flows between stages: frozen dataclasses of numpy arrays.

Conventions everywhere downstream of :mod:`kaihara_kf.kinematics`:
positions are in **metres**, **+y is up**, frames are 0-based in file order.

A *point* is a place on the body whose position FK computes for every frame.
For ASF/AMC the points are ``root`` and the **end** of every bone (a CMU bone
name means its end away from the root); for BVH they are the joints and End
Sites. ``parents[p]`` is the point a limb segment runs from to reach ``p``.

``landmarks`` maps the canonical names the features use (:data:`LANDMARKS`) to
point indices, so features never look at format-specific names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

__all__ = [
    "LANDMARKS",
    "Skeleton",
    "Clip",
    "Poses",
    "FeatureMatrix",
    "Selection",
]

#: Points the 17 logical features need (``thorax_start`` is the thorax bone's start).
LANDMARKS: tuple[str, ...] = (
    "root",
    "head",
    "lhand",
    "rhand",
    "lfoot",
    "rfoot",
    "ltoes",
    "rtoes",
    "lclavicle",
    "rclavicle",
    "thorax",
    "thorax_start",
    "lhipjoint",
    "rhipjoint",
)


def frames_text(frames, limit: int = 6) -> str:
    """``[13, 40, 77, …, 329]``: at most ``limit`` frame numbers of ``frames``, for a short repr."""
    values = [int(f) for f in np.asarray(frames).ravel()[:limit + 1]]
    if len(values) > limit:
        return "[" + ", ".join(str(v) for v in values[:limit - 1]) + f", …, {int(np.asarray(frames).ravel()[-1])}]"
    return "[" + ", ".join(str(v) for v in values) + "]"


def _named(source: str) -> str:
    base = str(source).replace("\\", "/").rsplit("/", 1)[-1]
    return repr(base) + ", " if base else ""


# The result objects hold whole arrays: their reprs say what they are (shapes and a few
# numbers) in one line, so a notebook cell or a log line stays small.


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A kinematic tree, format-neutral.

    Attributes
    ----------
    names : tuple[str, ...], (P,)
        Point names; ``names[0]`` is the root.
    parents : (P,) int64
        Parent point index, ``-1`` for the root; ``parents[p] < p``.
    offsets : (P, 3) float64, file length units
        ASF convention: the bone vector ``direction * length`` in the global rest
        frame, rotated by the bone's *own* rotation. BVH convention: the joint's
        OFFSET in its parent's frame, rotated by the *parent's* rotation.
    axes : (P, 3, 3) float64
        Local frame ``C`` of each point's rotation (ASF ``axis``); identity for BVH.
        The local rotation is ``C @ M(dofs) @ C.T``.
    channels : tuple[tuple[str, ...], ...], (P,)
        Degrees of freedom of each point in the order their values appear in a
        frame and are applied: ``'rx' 'ry' 'rz' 'tx' 'ty' 'tz' 'l'``.
    convention : {'asf', 'bvh'}
        Which offset convention above applies.
    length_to_metres : float
        Multiply file lengths (offsets, root translation) by this to get metres.
    angle_to_radians : float
        Multiply channel angles by this to get radians.
    up : {'y', 'z'}
        The file's up axis; kinematics converts to +y up.
    root_offset : (3,) float64, file length units
        Rest position of the root (ASF ``position``), added to its translation.
    landmarks : Mapping[str, int]
        Canonical landmark name (:data:`LANDMARKS`) -> point index.
    source : str
        Path the skeleton came from (for messages).
    body : (P,) bool or None
        True for points of the drawn body (not a floor-level root node above the
        hips, face or eye joints, fingers beyond the hand); None means every point.
    """

    names: tuple
    parents: np.ndarray
    offsets: np.ndarray
    axes: np.ndarray
    channels: tuple
    convention: str
    length_to_metres: float
    angle_to_radians: float
    up: str = "y"
    root_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    landmarks: Mapping[str, int] = field(default_factory=dict)
    source: str = ""
    body: np.ndarray | None = None

    def __repr__(self) -> str:
        return (f"Skeleton({_named(self.source)}{self.n_points} points, {self.n_channels} channels, "
                f"{self.convention}, {len(self.landmarks)} landmarks)")

    @property
    def n_points(self) -> int:
        return len(self.names)

    @property
    def n_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def channel_slices(self) -> list[slice]:
        """Column range of each point's channels in :attr:`Clip.values`."""
        out, start = [], 0
        for chans in self.channels:
            out.append(slice(start, start + len(chans)))
            start += len(chans)
        return out


@dataclass(frozen=True, eq=False)
class Clip:
    """A skeleton plus its motion channels.

    Attributes
    ----------
    skeleton : Skeleton
    values : (F, C) float64
        Channel values per frame, columns in ``skeleton.channels`` order
        (angles in file units, translations in file length units).
    fps : float
        Frames per second (AMC carries none: 120 unless told).
    source : str
        Path of the motion file.
    warnings : tuple[str, ...]
        Non-fatal findings (e.g. a bone missing from some frames, held).
    """

    skeleton: Skeleton
    values: np.ndarray
    fps: float
    source: str = ""
    warnings: tuple = ()

    def __repr__(self) -> str:
        warned = f", {len(self.warnings)} warning{'' if len(self.warnings) == 1 else 's'}" if self.warnings else ""
        return (f"Clip({self.name!r}, {self.n_frames} frames at {float(self.fps):g} fps, "
                f"{self.skeleton.n_points} points{warned})")

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def name(self) -> str:
        base = self.source.replace("\\", "/").rsplit("/", 1)[-1]
        return base.rsplit(".", 1)[0] if "." in base else base


@dataclass(frozen=True, eq=False)
class Poses:
    """Point positions over time.

    Attributes
    ----------
    positions : (F, P, 3) float64, metres, +y up
    names : tuple[str, ...], (P,)
    parents : (P,) int64, -1 for the root
    landmarks : Mapping[str, int]
    fps : float
    source : str
    body : (P,) bool or None
        True for points that belong to the drawn body (not a floor-level root
        node, face or finger tips); None means every point.
    """

    positions: np.ndarray
    names: tuple
    parents: np.ndarray
    landmarks: Mapping[str, int]
    fps: float
    source: str = ""
    body: np.ndarray | None = None

    def __repr__(self) -> str:
        return f"Poses({_named(self.source)}positions {self.positions.shape}, {float(self.fps):g} fps)"

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    def point(self, landmark: str) -> np.ndarray:
        """``(F, 3)`` trajectory of a canonical landmark."""
        return self.positions[:, self.landmarks[landmark], :]


@dataclass(frozen=True, eq=False)
class FeatureMatrix:
    """The 17 logical features per frame.

    Attributes
    ----------
    values : (F, 17) float64, metres
    names : tuple[str, ...], (17,)
    ground : float
        Estimated floor height (y, metres) the height features are relative to.
    """

    values: np.ndarray
    names: tuple
    ground: float

    def __repr__(self) -> str:
        return f"FeatureMatrix(values {self.values.shape}, ground {float(self.ground):.3f} m)"

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]


@dataclass(frozen=True, eq=False)
class Selection:
    """Chosen keyframes and the evenly spaced baseline.

    Attributes
    ----------
    keyframes : (K,) int64
        Sorted 0-based frame indices.
    pick_order : (K,) int64
        The same frames, most important first (``kaihara``: the greedy loop's order;
        the other methods choose them together, so they are ranked by the interpolation
        error each one saves, ``logical``'s keyframes that show an event first:
        :func:`kaihara_kf.selection.importance_order`).
    uniform : (K,) int64
        Evenly spaced baseline of the same count.
    score : (F,) float64, metres
        What the method optimises, per frame (the sheet's score strip draws it; 0 on
        ignored frames). ``logical``, ``cover`` and ``uniform``: the error of linear
        interpolation between the keyframes — root-mean-square over points of the
        distance between each root-relative point and its interpolated position
        (``logical`` and ``cover`` minimise the sum of its squares, less a reward for
        keyframes at motion events / logical moments).
        ``kaihara``: the initial deviation ``d(p) = ||C(p) - C̄(p)||`` of the features
        from their smoothed curve.
    delta, gamma : float
        Smoothing and pull-back widths, in frames.
    auto_count : bool
        True when the count was chosen by the adaptive rule.
    method : str
        The selection method's name (:data:`kaihara_kf.selection.METHODS`).
    warnings : tuple[str, ...]
        One-line notes for the user (e.g. a clip with no motion got one keyframe).
    """

    keyframes: np.ndarray
    pick_order: np.ndarray
    uniform: np.ndarray
    score: np.ndarray
    delta: float
    gamma: float
    auto_count: bool
    method: str = "kaihara"
    warnings: tuple = ()

    def __repr__(self) -> str:
        how = "adaptive count" if self.auto_count else "count given"
        return (f"Selection({self.method}, {self.count} keyframe{'' if self.count == 1 else 's'} "
                f"{frames_text(self.keyframes)}, {how}, of {self.score.shape[0]} frames)")

    @property
    def count(self) -> int:
        return int(self.keyframes.shape[0])
