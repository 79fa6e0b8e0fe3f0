"""What a diff is made of: frozen dataclasses of numpy arrays, shapes in each docstring.

Frames are NEW's frames (0-based) unless a field says otherwise; lengths are metres,
angles degrees. ``M`` is the number of matched points (body points with a counterpart
in the other version), ``T`` the number of compared moments (NEW's frames when NEW's
rate is not above OLD's; see :class:`Timeline`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import Clip, Poses
from ..options import DIFF_TOLERANCE_M

__all__ = [
    "Version", "Timeline", "Correspondence", "BodyFrames",
    "JointChange", "PartChange", "BoneTurn", "ChangedRange",
    "LengthChange", "SkeletonChange", "PlacementFit", "PlacementChange", "TimingChange",
    "MotionDiff", "PARTS", "DEFAULT_TOLERANCE_M",
]

#: Largest deviation that still counts as the same motion (metres): the option table's default.
DEFAULT_TOLERANCE_M = DIFF_TOLERANCE_M

#: Body parts, in the order reports list them.
PARTS: tuple[str, ...] = ("torso", "head", "left arm", "right arm", "left leg", "right leg")


@dataclass(frozen=True, eq=False)
class Version:
    """One side of a diff: the clip as read and its checked poses.

    label : how reports name it (a path, or ``REF:path`` for a git base).
    """

    clip: Clip
    poses: Poses
    label: str

    @property
    def n_frames(self) -> int:
        return self.poses.n_frames

    @property
    def fps(self) -> float:
        return float(self.clip.fps)

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps


@dataclass(frozen=True, eq=False)
class Timeline:
    """How OLD's frames line up with NEW's.

    Attributes
    ----------
    new_frames : (T,) float64
        NEW's (fractional) frame at each compared moment; the moments are evenly
        spaced at ``rate`` and whole frames of the version with the lower rate.
    old_frames : (T,) float64
        OLD's (fractional) frame at the same moment.
    rate : float
        Compared moments per second: the lower of the two frame rates.
    offset_s : float
        OLD time minus NEW time at the same pose (nonzero when frames were cut).
    searched : bool
        True when the offset was searched for (the versions' durations differ).
    """

    new_frames: np.ndarray
    old_frames: np.ndarray
    rate: float
    offset_s: float = 0.0
    searched: bool = False

    @property
    def n_frames(self) -> int:
        return int(self.new_frames.shape[0])

    @property
    def frames(self) -> np.ndarray:
        """(T,) int64: NEW's nearest whole frame at each compared moment (what reports show)."""
        return np.rint(self.new_frames).astype(np.int64)


@dataclass(frozen=True, eq=False)
class Correspondence:
    """Which body point of OLD is which of NEW.

    Attributes
    ----------
    old, new : (M,) int64
        Point indices into OLD's and NEW's poses, parents before children.
    parent : (M,) int64
        Index into these arrays of each point's nearest matched ancestor (-1: the root).
    part : tuple[str, ...], (M,)
        Body part of each point (:data:`PARTS`).
    method : {'names', 'structure', 'geometry'}
        How the points were matched: by name (same convention), by tree shape
        (same convention, bones renamed), or by pose geometry along the landmark
        chains (different conventions, e.g. an AMC and its BVH conversion).
    renamed : tuple[tuple[str, str], ...]
        ``(old name, new name)`` of matched points whose names differ.
    removed, added : tuple[str, ...]
        OLD points with no counterpart in NEW, and NEW points with none in OLD
        (body points at their own place only: a zero-length end site is neither).
    """

    old: np.ndarray
    new: np.ndarray
    parent: np.ndarray
    part: tuple
    method: str
    renamed: tuple = ()
    removed: tuple = ()
    added: tuple = ()

    @property
    def n_matched(self) -> int:
        return int(self.old.shape[0])


@dataclass(frozen=True, eq=False)
class BodyFrames:
    """Poses split into placement and pose.

    Attributes
    ----------
    root : (F, 3) float64, metres
        The root's path.
    yaw : (F,) float64, radians
        The body's facing: the pelvis's turn about the vertical.
    local : (F, P, 3) float64, metres
        Every point relative to the root, turned by ``-yaw`` (facing removed).
    """

    root: np.ndarray
    yaw: np.ndarray
    local: np.ndarray


@dataclass(frozen=True)
class JointChange:
    """A point's largest pose deviation. ``name`` is NEW's (``old_name`` OLD's)."""

    name: str
    old_name: str
    part: str
    peak_m: float
    frame: int


@dataclass(frozen=True)
class PartChange:
    """A body part's largest deviation and how many frames exceed the tolerance."""

    part: str
    peak_m: float
    frame: int
    frames_over: int


@dataclass(frozen=True)
class BoneTurn:
    """A bone whose direction changed more than its parent bone's did: where a change starts.

    ``bone`` is OLD's bone name (ASF: the bone ending at the point; BVH: the joint it
    starts at), ``turn_deg`` the peak of (own direction change − parent bone's).
    """

    bone: str
    part: str
    turn_deg: float
    frame: int


@dataclass(frozen=True)
class ChangedRange:
    """Consecutive NEW frames whose deviation exceeds the tolerance (inclusive)."""

    start: int
    end: int
    start_s: float
    end_s: float
    peak_m: float
    peak_frame: int
    joints: tuple = ()   # JointChange, most moved first
    parts: tuple = ()    # PartChange, most moved first
    bones: tuple = ()    # BoneTurn, largest first

    @property
    def n_frames(self) -> int:
        return self.end - self.start + 1


@dataclass(frozen=True)
class LengthChange:
    """A matched bone (segment between matched points) whose length changed."""

    bone: str
    new_bone: str
    part: str
    old_m: float
    new_m: float

    @property
    def change_m(self) -> float:
        return self.new_m - self.old_m


@dataclass(frozen=True)
class SkeletonChange:
    """Bones added, removed, renamed; bone lengths; how points were matched."""

    matched_by: str
    matched: int
    old_points: int
    new_points: int
    renamed: tuple = ()
    removed: tuple = ()
    added: tuple = ()
    lengths: tuple = ()          # LengthChange over the tolerance, largest first
    lengths_checked: int = 0

    @property
    def changed(self) -> bool:
        return bool(self.removed or self.added or self.lengths)


@dataclass(frozen=True)
class PlacementFit:
    """The turn, shift and scale that best carry OLD's root path onto NEW's.

    ``yaw_deg`` about the vertical, ``translation_m`` (x, y, z) after turning,
    ``scale`` of the similarity fit (1 when the path is not scaled),
    ``residual_m`` the largest root distance left after the rigid fit.
    """

    yaw_deg: float
    translation_m: tuple
    scale: float
    residual_m: float
    scaled_residual_m: float


@dataclass(frozen=True)
class PlacementChange:
    """Where the body is and which way it faces, compared.

    ``max_m``: the largest distance a point of OLD's pose moves when placed by NEW's
    root and facing instead of OLD's; ``root_max_m`` and ``facing_max_deg`` its parts.
    """

    max_m: float
    frame: int
    root_max_m: float
    facing_max_deg: float
    fit: PlacementFit
    ranges: tuple = ()  # ChangedRange (joints/parts empty)


@dataclass(frozen=True)
class TimingChange:
    """Frame counts, rates and durations, and how the versions were lined up."""

    old_frames: int
    new_frames: int
    old_fps: float
    new_fps: float
    old_duration_s: float
    new_duration_s: float
    offset_s: float
    compared_frames: int
    old_only_s: tuple = (0.0, 0.0)   # OLD seconds before / after the compared span
    new_only_s: tuple = (0.0, 0.0)   # NEW seconds before / after it

    @property
    def rate_changed(self) -> bool:
        return abs(self.old_fps - self.new_fps) > 1e-6 * max(self.old_fps, self.new_fps)

    @property
    def duration_changed(self) -> bool:
        slack = 1.0 / min(self.old_fps, self.new_fps)
        return abs(self.old_duration_s - self.new_duration_s) >= slack - 1e-9 or \
            any(t >= slack - 1e-9 for t in (*self.old_only_s, *self.new_only_s))


@dataclass(frozen=True, eq=False)
class MotionDiff:
    """Everything compared between OLD and NEW.

    Attributes
    ----------
    old, new : Version
    tolerance_m : float
    timeline : Timeline
    match : Correspondence
    pose_deviation : (T, M) float64, metres
        Per compared frame and matched point: the distance between OLD's point and
        NEW's, both relative to the root with the facing removed, NEW laid on OLD's
        bone lengths (so a retarget is a length change, not a pose change).
    raw_pose_deviation : (T,) float64, metres
        Per frame, the largest of the same without the length normalisation.
    placement_deviation : (T,) float64, metres
    root_offset : (T, 3) float64, metres — NEW's root minus OLD's
    facing_change_deg : (T,) float64 — NEW's facing minus OLD's, in (-180, 180]
    ranges : tuple[ChangedRange, ...] — pose ranges over the tolerance
    joints, parts : most moved first, over the whole clip
    placement, skeleton, timing : the other comparisons
    reasons : tuple[str, ...] — one line per difference; empty when the same
    """

    old: Version
    new: Version
    tolerance_m: float
    timeline: Timeline
    match: Correspondence
    pose_deviation: np.ndarray
    raw_pose_deviation: np.ndarray
    placement_deviation: np.ndarray
    root_offset: np.ndarray
    facing_change_deg: np.ndarray
    ranges: tuple
    joints: tuple
    parts: tuple
    placement: PlacementChange
    skeleton: SkeletonChange
    timing: TimingChange
    reasons: tuple = field(default=())

    @property
    def same(self) -> bool:
        return not self.reasons

    @property
    def exit_status(self) -> int:
        """Like ``diff``: 0 the same motion within the tolerance, 1 different."""
        return 0 if self.same else 1

    @property
    def pose_per_frame(self) -> np.ndarray:
        """(T,) float64, metres: the largest joint deviation of each compared frame."""
        dev = self.pose_deviation
        return dev.max(axis=1) if dev.size else np.zeros(dev.shape[0])
