"""``kaihara``: SPEC section 3 exactly (Assa, Caspi & Cohen-Or 2005, as the paper uses it).

Smooth the feature curve with a truncated Gaussian over ``|i − p| ≤ δ``,
``C̄(p) = Σ C(i) w(p,i) / Σ w(p,i)``, ``w = exp(−|p − i|² / δ²)`` (the paper prints the
exponent without its minus sign: a typo); repeat: ``d(p) = ‖C(p) − C̄(p)‖``, the frame with
the largest ``d`` is a keyframe ``p_i``, pull the smooth curve onto the real one near it,
``C̄ ← α C + (1 − α) C̄`` with ``α = exp(−|p − p_i|² / γ²)``. δ and γ default to
:data:`DEFAULT_DELTA_S` / :data:`DEFAULT_GAMMA_S` seconds. The adaptive count stops when the
largest remaining deviation falls below :data:`STOP_FRACTION` of the features' range (the
diagonal of their bounding box), with at least ``MIN_COUNT`` and ``MIN_PER_SECOND`` per
second and at most the cap. ``pick_order`` is the loop's order; the score is d(p).
"""

from __future__ import annotations

import numpy as np

from ..model import Selection
from .count import min_count
from .spacing import uniform_active, uniform_frames

__all__ = ["DEFAULT_DELTA_S", "DEFAULT_GAMMA_S", "STOP_FRACTION", "smooth", "greedy_keyframes", "select"]

DEFAULT_DELTA_S = 0.15
DEFAULT_GAMMA_S = 0.10
STOP_FRACTION = 0.03
# exp(-x) is exactly 0.0 in float64 for x above this, so the pull-back leaves such frames unchanged.
_EXP_ZERO = 746.0
# Smoothing costing more multiply-adds than this runs by FFT (F log F instead of F × δ);
# below it the direct sum (the numbers the defaults have always given).
_DIRECT_WORK = 50_000_000


def smooth(values: np.ndarray, delta: float) -> np.ndarray:
    """Truncated-Gaussian smoothing along frames.

    Parameters
    ----------
    values : (F, D) float64
    delta : float, frames (> 0)

    Returns
    -------
    (F, D) float64 — weights renormalised at the clip's ends. The window is clamped to
    the clip; wide windows are applied by FFT so the cost does not grow with δ.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    half = int(min(np.floor(delta), max(n - 1, 0)))
    offsets = np.arange(-half, half + 1)
    kernel = np.exp(-(offsets.astype(np.float64) ** 2) / float(delta) ** 2)
    if n * (2 * half + 1) * values.shape[1] > _DIRECT_WORK:
        size = 1 << int(np.ceil(np.log2(n + 2 * half + 1)))
        fk = np.fft.rfft(kernel, size)
        num = np.fft.irfft(np.fft.rfft(values, size, axis=0) * fk[:, None], size, axis=0)[half:half + n]
        den = np.fft.irfft(np.fft.rfft(np.ones(n), size) * fk, size)[half:half + n]
        return num / den[:, None]
    padded = np.pad(values, ((half, half), (0, 0)))
    weight = np.pad(np.ones(n), (half, half))
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1, axis=0)  # (F, D, K)
    w_windows = np.lib.stride_tricks.sliding_window_view(weight, 2 * half + 1)  # (F, K)
    num = windows @ kernel
    den = w_windows @ kernel
    return num / den[:, None]


def greedy_keyframes(values: np.ndarray, smoothed: np.ndarray, gamma: float, count: int | None,
                     *, stop_below: float = 0.0, min_count: int = 1, max_count: int | None = None,
                     allowed: np.ndarray | None = None):
    """The greedy loop; returns ``(pick_order (K,) int64, initial deviation (F,))``.

    With ``count=None`` it stops once the largest deviation is below ``stop_below``
    (after at least ``min_count`` and at most ``max_count`` picks). ``allowed`` (F,)
    bool: frames that may be picked (default all). The pull-back is applied only where
    its weight is not exactly zero, which changes no bit of the result.
    """
    values = np.asarray(values, dtype=np.float64)
    current = np.array(smoothed, dtype=np.float64, copy=True)
    n = values.shape[0]
    pickable = np.arange(n) if allowed is None else np.flatnonzero(allowed)
    limit = min(n, pickable.size) if count is None else min(count, pickable.size)
    if count is None and max_count is not None:
        limit = min(limit, max_count)
    reach = int(np.ceil(float(gamma) * np.sqrt(_EXP_ZERO)))
    picks: list[int] = []
    chosen = np.zeros(n, dtype=bool)
    initial = np.linalg.norm(values - current, axis=1)
    deviation = initial.copy()
    masked = deviation if allowed is None else np.where(allowed, deviation, -np.inf)
    while len(picks) < limit:
        best = int(np.argmax(masked))
        if count is None and len(picks) >= min_count and masked[best] < stop_below:
            break
        if chosen[best]:  # every frame already matches: nothing left to explain
            remaining = pickable[~chosen[pickable]]
            best = int(remaining[np.argmax(deviation[remaining])])
        picks.append(best)
        chosen[best] = True
        lo, hi = max(0, best - reach), min(n, best + reach + 1)
        frames = np.arange(lo, hi, dtype=np.float64)
        alpha = np.exp(-((frames - best) ** 2) / float(gamma) ** 2)[:, None]
        current[lo:hi] = alpha * values[lo:hi] + (1.0 - alpha) * current[lo:hi]
        deviation[lo:hi] = np.linalg.norm(values[lo:hi] - current[lo:hi], axis=1)
        if allowed is not None:
            masked = np.where(allowed, deviation, -np.inf)
    return np.asarray(picks, dtype=np.int64), initial


def select(req) -> Selection:
    """The greedy loop on the feature curves (positions are not used)."""
    values, ignore = req.values, req.ignore
    n = values.shape[0]
    smoothed = smooth(values, req.delta)
    allowed = None if ignore is None else ~ignore
    active = values if allowed is None else values[allowed]
    n_active = active.shape[0]
    span = float(np.linalg.norm(active.max(axis=0) - active.min(axis=0)))
    picks, initial = greedy_keyframes(
        values, smoothed, req.gamma, req.count,
        stop_below=STOP_FRACTION * span,
        min_count=min_count(n_active, req.fps, req.cap),
        max_count=req.cap, allowed=allowed,
    )
    keyframes = np.sort(picks)
    uniform = uniform_frames(n, len(picks)) if allowed is None else uniform_active(np.flatnonzero(allowed), len(picks))
    return Selection(
        keyframes=keyframes,
        pick_order=picks,
        uniform=uniform,
        score=initial if allowed is None else np.where(allowed, initial, 0.0),
        delta=req.delta,
        gamma=req.gamma,
        auto_count=req.count is None,
        method="kaihara",
    )
