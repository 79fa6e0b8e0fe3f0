"""What a clip's motion contains: content tags and a descriptor for query by example.

Computed from what the analysis already has (poses, the 17 features, the
calibration frames the selection left out), on the worker, in a few milliseconds
per clip:

>>> import kaihara_kf as kk
>>> from kaihara_kf.content import describe
>>> content = describe(kk.analyze_file(kk.sample_path("sample_02")))   # the sample jump
>>> "flight" in content.tags, content.descriptor.shape
(True, (36,))

* :mod:`.tags` — every tag with its definition and threshold (:data:`~.tags.TAGS`,
  :data:`~.tags.THRESHOLDS`), :func:`~.tags.compute_tags`;
* :mod:`.descriptor` — the fixed-length descriptor and why it looks as it does;
* :mod:`.search` — an archive's clips as a :class:`~.search.SearchIndex`, ranked by
  similarity and filtered by tags;
* :mod:`.contact` — the one definition of contact and flight (local floor, a foot low and
  slow, a ballistic flight) that the tags and the motion events (:mod:`kaihara_kf.events`) share;
* :mod:`.signals` — the per-frame signals the tags and the descriptor read (contacts, heading).

This package imports numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeGuard

import numpy as np

from .descriptor import DIMENSIONS, compute_descriptor
from .tags import MEASURES, TAG_NAMES, TAGS, THRESHOLDS, Tags, compute_tags, signals_of

__all__ = ["ClipContent", "describe", "content_report", "is_current", "CONTENT_FORMAT", "TAGS", "TAG_NAMES",
           "THRESHOLDS", "MEASURES", "DIMENSIONS", "Tags"]

#: Bumped when a tag's rule or the descriptor changes: an archive then recomputes every clip's
#: content on its next run (a quick analysis per clip, no rendering). 2: contact and flight are
#: the shared rule of :mod:`.contact` (hysteresis, flights only between two contacts).
CONTENT_FORMAT = 2


@dataclass(frozen=True, eq=False)
class ClipContent:
    """A clip's tags and descriptor.

    tags : :class:`~kaihara_kf.content.tags.Tags` (names and measures).
    descriptor : (DIMENSIONS,) float32.
    """

    tags: Tags
    descriptor: np.ndarray

    def to_dict(self) -> dict:
        """JSON form, as sidecars and manifest records carry it: the tags, the measures and
        ``descriptor`` (floats rounded to 5 decimals: the ranking does not see the rest)."""
        out = self.tags.to_dict()
        out["descriptor"] = [round(float(v), 5) for v in self.descriptor]
        out["format"] = CONTENT_FORMAT
        return out


def describe(analysis) -> ClipContent:
    """Tags and descriptor of a :class:`kaihara_kf.pipeline.Analysis` (calibration frames left out)."""
    from dataclasses import replace

    start = int(analysis.calibration_frames or 0)
    poses = analysis.poses
    if start:
        poses = replace(poses, positions=poses.positions[start:])
    with np.errstate(all="ignore"):  # a one-frame clip has no speeds: the measures say 0
        signals = signals_of(poses)
        tags = compute_tags(poses, signals=signals)
        vector = compute_descriptor(analysis.poses, analysis.features, signals, start=start)
    return ClipContent(tags=tags, descriptor=vector)


def is_current(content) -> TypeGuard[dict]:
    """Whether a ``content`` entry (of a sidecar or manifest record) was made by this version's rules."""
    return (isinstance(content, dict) and content.get("format") == CONTENT_FORMAT
            and isinstance(content.get("descriptor"), list) and len(content["descriptor"]) == DIMENSIONS
            and isinstance(content.get("tags"), list))


def content_report(analysis) -> dict:
    """``describe(analysis).to_dict()``: the ``content`` entry of a sidecar and of a manifest record."""
    return describe(analysis).to_dict()
