"""``uniform``: evenly spaced frames, and the covering count it shares with ``cover``."""

from __future__ import annotations

from ..model import Selection
from .common import prepare, programme_warning, selection_of
from .count import coverage_count, min_count
from .spacing import uniform_active

__all__ = ["covering_selection", "select"]


def covering_selection(req, choose, limit: int | None = None) -> Selection:
    """A :class:`Selection` by ``choose(sums, count)`` with the covering count (``cover``, ``uniform``).

    Beyond ``limit`` keyframes ``choose`` returns evenly spaced frames: a warning says so.
    """
    prep = prepare(req)
    active = req.active
    warnings = prep.warnings
    if req.count is None:
        if prep.still:
            k = 1
        else:
            lo_count = min_count(active.size, req.fps, req.cap)
            k = coverage_count(prep.signal, active, req.weight, lo_count, min(req.cap, active.size), prep.sums)
    else:
        k = min(req.count, active.size)
    if limit is not None and k > limit:
        warnings += (programme_warning(req.method, k, limit),)
    return selection_of(req, prep, choose(prep.sums, k), warnings)


def select(req) -> Selection:
    """Evenly spaced frames; adaptive count by the interpolation tolerance (:func:`.count.coverage_count`)."""
    return covering_selection(req, lambda sums, k: uniform_active(req.active, k))
