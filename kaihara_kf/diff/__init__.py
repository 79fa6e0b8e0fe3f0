"""What changed between two versions of a motion: alignment and comparison, as data.

::

    old, new = read_version("walk_v1.amc"), read_version("walk_v2.bvh")
    result = compare(old, new, tolerance=0.01)     # a MotionDiff
    result.exit_status                             # 0 same motion, 1 different
    result.ranges                                  # frames over the tolerance, joints, body parts

The stages, each a pure function on frozen dataclasses (:mod:`kaihara_kf.diff.model`):
:mod:`~kaihara_kf.diff.read` (both versions through the readers' table),
:mod:`~kaihara_kf.diff.align` (time, placement vs pose),
:mod:`~kaihara_kf.diff.match` (which point is which, across renames and formats),
:mod:`~kaihara_kf.diff.compare` (deviations, ranges, skeleton and timing changes).
On the result: :mod:`~kaihara_kf.diff.report` (JSON, Markdown),
:mod:`~kaihara_kf.diff.picture` (the ghost sheet, with :mod:`~kaihara_kf.diff.page` and
:mod:`~kaihara_kf.diff.plot`; needs the ``render`` extra), :mod:`~kaihara_kf.diff.batch`
(many clips against a base folder or git revision) and :mod:`~kaihara_kf.diff.command`
(the ``kaihara-kf diff`` shell).

Importing this package loads numpy only.
"""

from __future__ import annotations

from .compare import compare
from .model import (DEFAULT_TOLERANCE_M, PARTS, BoneTurn, ChangedRange, Correspondence, JointChange, LengthChange,
                    MotionDiff, PartChange, PlacementChange, PlacementFit, SkeletonChange, Timeline, TimingChange,
                    Version)
from .read import ReadSettings, read_version, read_version_bytes

__all__ = [
    "compare", "read_version", "read_version_bytes", "ReadSettings", "diff_files",
    "DEFAULT_TOLERANCE_M", "PARTS",
    "Version", "Timeline", "Correspondence", "MotionDiff", "ChangedRange", "JointChange", "PartChange",
    "BoneTurn", "LengthChange", "SkeletonChange", "PlacementChange", "PlacementFit", "TimingChange",
]


def diff_files(old, new, *, old_skeleton=None, new_skeleton=None, tolerance: float = DEFAULT_TOLERANCE_M,
               settings: ReadSettings | None = None) -> MotionDiff:
    """Read two motion files (any formats the readers take) and :func:`compare` them."""
    return compare(read_version(old, old_skeleton, settings), read_version(new, new_skeleton, settings),
                   tolerance=tolerance)
