"""What every covering method (``logical``, ``cover``, ``uniform``) does before and after choosing.

Before: the signal as ``(F, P, D)``, its centred prefix sums, and the warnings every method
gives (``delta``/``gamma`` asked of a method that does not use them; an adaptive count on a
clip where nothing moves, which is one keyframe). After: the :class:`~kaihara_kf.model.Selection`
with its ranking, its evenly spaced comparison row and its per-frame interpolation error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import Selection
from .count import STILL_M, is_still
from .interpolation import PrefixSums, centred_sums, interpolation_error
from .ranking import ranked
from .spacing import uniform_active

__all__ = ["Prepared", "prepare", "programme_warning", "selection_of"]


@dataclass(frozen=True)
class Prepared:
    """A request made ready for a covering method.

    Attributes
    ----------
    signal : (F, P, D) float64
        The request's signal with a point axis (a feature matrix gets ``D = 1``).
    sums : PrefixSums
        Centred prefix sums of ``signal`` over the active frames.
    warnings : tuple of str
    still : bool
        The count is adaptive and no point moves more than :data:`~.count.STILL_M` from its
        mean: one keyframe (``warnings`` says so).
    """

    signal: np.ndarray
    sums: PrefixSums
    warnings: tuple[str, ...]
    still: bool


def prepare(req) -> Prepared:
    signal = req.signal if req.signal.ndim == 3 else req.signal[:, :, None]
    warnings: tuple[str, ...] = ()
    if req.widths_given:
        warnings += (f"delta and gamma apply to the kaihara method only; method {req.method} does not use them",)
    sums = centred_sums(signal, req.active, req.weight)
    still = req.count is None and is_still(signal, req.active, sums)
    if still:  # the only thing to say about such a clip
        warnings = (f"no motion: every point stays within {STILL_M * 100:g} cm of its mean position; one keyframe",)
    return Prepared(signal=signal, sums=sums, warnings=warnings, still=still)


def programme_warning(method: str, count: int, limit: int) -> str:
    return f"{method}: {count} keyframes is more than the programme takes ({limit}); evenly spaced frames"


def selection_of(req, prep: Prepared, keys: np.ndarray, warnings: tuple[str, ...],
                 tiers: np.ndarray | None = None) -> Selection:
    """The :class:`Selection` of ``keys`` (``tiers``: the ranking's event tiers, :func:`.ranking.ranked`)."""
    return Selection(
        keyframes=keys,
        pick_order=ranked(prep.sums, keys, tiers),
        uniform=uniform_active(req.active, keys.size),
        score=interpolation_error(prep.signal, keys) * req.weight,
        delta=req.delta,
        gamma=req.gamma,
        auto_count=req.count is None,
        method=req.method,
        warnings=warnings,
    )
