"""``uniform``: evenly spaced frames, and the covering count it shares with ``cover``."""

from __future__ import annotations

from ..model import Selection
from .count import STILL_M, coverage_count, is_still, min_count
from .interpolation import centred_sums, interpolation_error
from .ranking import ranked
from .spacing import uniform_active

__all__ = ["covering_selection", "select"]


def covering_selection(req, choose, limit: int | None = None) -> Selection:
    """A :class:`Selection` by ``choose(sums, count)`` with the covering count (``cover``, ``uniform``).

    Beyond ``limit`` keyframes ``choose`` returns evenly spaced frames: a warning says so.
    """
    signal = req.signal
    signal = signal if signal.ndim == 3 else signal[:, :, None]
    weight, active = req.weight, req.active
    warnings: tuple[str, ...] = ()
    if req.widths_given:
        warnings += (f"delta and gamma apply to the kaihara method only; method {req.method} does not use them",)
    sums = centred_sums(signal, active, weight)
    if req.count is None:
        if is_still(signal, active, sums):
            k = 1
            warnings = (f"no motion: every point stays within {STILL_M * 100:g} cm of its mean position; "
                        "one keyframe",)
        else:
            lo_count = min_count(active.size, req.fps, req.cap)
            k = coverage_count(signal, active, weight, lo_count, min(req.cap, active.size), sums)
    else:
        k = min(req.count, active.size)
    if limit is not None and k > limit:
        warnings += (f"{req.method}: {k} keyframes is more than the programme takes ({limit}); "
                     "evenly spaced frames",)
    keys = choose(sums, k)
    return Selection(
        keyframes=keys,
        pick_order=ranked(sums, keys),
        uniform=uniform_active(active, keys.size),
        score=interpolation_error(signal, keys) * weight,
        delta=req.delta,
        gamma=req.gamma,
        auto_count=req.count is None,
        method=req.method,
        warnings=warnings,
    )


def select(req) -> Selection:
    """Evenly spaced frames; adaptive count by the interpolation tolerance (:func:`.count.coverage_count`)."""
    return covering_selection(req, lambda sums, k: uniform_active(req.active, k))
