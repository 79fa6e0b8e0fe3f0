"""``cover``: the covering programme of 0.2.0 (kept by name; the default is now ``logical``).

A dynamic programme over keyframe sets that minimises the squared error of linearly
interpolating the root-relative point positions between the keyframes, less a reward for
each *logical moment* within ±:data:`MOMENT_WINDOW_S` of a keyframe: a frame where one of
the logical features changes its truth value (:func:`logical_moments`). The reward's weight
is the one of :data:`REWARD_STEPS` that hits the most moments while the mean point error
stays within :data:`ERROR_BUDGET` × that of evenly spaced frames of the same count (none
does: the choice no worse than evenly spaced frames that hits the most moments, evenly
spaced frames included). Hard constraints: the gap and end bounds of :mod:`.count`, no two
keyframes closer than :data:`.programme.MIN_SEPARATION_S`.
Candidates: a grid of :data:`GRID_PER_SPACING` per even spacing plus the frames where most
moments lie within the window (at most :data:`PEAKS_PER_SPACING` per spacing). The
mean-error checks look at every frame up to :data:`CHECK_FRAMES` frames, evenly spaced
frames beyond. Adaptive count: :func:`.count.coverage_count`.
"""

from __future__ import annotations

import numpy as np

from ..features import FEATURE_NAMES
from ..model import Selection
from .count import MAX_END_SPACINGS, MAX_GAP_SPACINGS
from .interpolation import PrefixSums, centred_sums, mean_point_error, sse_of
from .programme import GRID_PER_SPACING, MAX_PROGRAMME_COUNT, band_table, banded_dp, min_separation
from .spacing import uniform_active
from .uniform import covering_selection

__all__ = ["ERROR_BUDGET", "REWARD_STEPS", "MOMENT_WINDOW_S",
           "PASS_M", "CONTACT_ON_M", "CONTACT_OFF_M", "CONTACT_REACH_M", "PEAKS_PER_SPACING", "CHECK_FRAMES",
           "logical_moments", "cover_keyframes", "select"]

#: The moment reward may cost at most this fraction of evenly spaced frames' mean point error.
ERROR_BUDGET = 0.9
#: Reward weights tried, per keyframe, relative to evenly spaced frames' squared error.
REWARD_STEPS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
MOMENT_WINDOW_S = 0.1
#: A front/back or above/below feature must cross ±this (metres) to count as a change.
PASS_M = 0.03
#: A hand or foot is on the floor below its lowest height + ON, off above + OFF (metres) ...
CONTACT_ON_M, CONTACT_OFF_M = 0.04, 0.07
#: ... for limbs whose 5th-percentile height is below this (others never touch the floor).
CONTACT_REACH_M = 0.2
#: At most this many moment-density peaks per even spacing join the candidates (CMU clips
#: have far fewer); bounds the banded span table on very long clips.
PEAKS_PER_SPACING = 32
#: The mean-error checks look at every frame up to this many, evenly spaced frames beyond.
CHECK_FRAMES = 100_000

_SIGNED = ("lhand_front_of_body", "rhand_front_of_body", "lhand_above_chest", "rhand_above_chest",
           "ltoes_front_of_rleg", "rtoes_front_of_lleg")
_HEIGHTS = ("lhand_height", "rhand_height", "lfoot_height", "rfoot_height")


def _flips(signal: np.ndarray, low: float, high: float) -> np.ndarray:
    """Frames where the state 'below' (on under ``low``, off above ``high``) changes."""
    n = signal.size
    decided = np.where(signal < low, 1, np.where(signal > high, 0, -1))
    last = np.maximum.accumulate(np.where(decided >= 0, np.arange(n), -1))
    state = decided[last[last >= 0]]
    return np.flatnonzero(np.diff(state) != 0) + 1 + (n - state.size)


def logical_moments(values: np.ndarray, names=None) -> np.ndarray:
    """Frames where a logical feature changes its truth value; (M,) int64, sorted.

    ``values`` (F, 17) metres with columns named ``names`` (default
    :data:`kaihara_kf.features.FEATURE_NAMES`). Front/back and above/below features
    change when they cross ±:data:`PASS_M`; a height feature whose limb reaches the
    floor (5th percentile below :data:`CONTACT_REACH_M`) changes when the limb comes
    within :data:`CONTACT_ON_M` of its lowest level or leaves by :data:`CONTACT_OFF_M`.
    A matrix of other columns has no moments.
    """
    if names is None:
        names = FEATURE_NAMES
    names = tuple(names)
    if values.shape[1] != len(names):
        return np.zeros(0, dtype=np.int64)
    found = []
    for name in _SIGNED:
        if name in names:
            found.append(_flips(values[:, names.index(name)], -PASS_M, PASS_M))
    for name in _HEIGHTS:
        if name in names:
            h = values[:, names.index(name)]
            base = float(np.percentile(h, 5))
            if base < CONTACT_REACH_M:
                found.append(_flips(h, base + CONTACT_ON_M, base + CONTACT_OFF_M))
    return np.unique(np.concatenate(found)).astype(np.int64) if found else np.zeros(0, dtype=np.int64)


def density_peaks(moments: np.ndarray, n: int, window: int) -> np.ndarray:
    """Frames where the number of moments within ±window is largest in their neighbourhood.

    One frame per plateau (its middle): where a keyframe hits the most moments at once.
    """
    t = np.arange(n)
    dens = np.searchsorted(moments, t + window, side="right") - np.searchsorted(moments, t - window, side="left")
    pad = np.pad(dens, window, constant_values=-1)
    local = np.lib.stride_tricks.sliding_window_view(pad, 2 * window + 1).max(axis=1)
    top = (dens == local) & (dens > 0)
    change = np.diff(np.concatenate(([0], top.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(change == 1), np.flatnonzero(change == -1)
    return ((starts + stops - 1) // 2).astype(np.int64)


def strongest(peaks: np.ndarray, moments: np.ndarray, window: int, cap: int) -> np.ndarray:
    """At most ``cap`` of ``peaks``: those with most moments within ±window, ties evenly spread."""
    if peaks.size <= cap:
        return peaks
    dens = np.searchsorted(moments, peaks + window, side="right") - np.searchsorted(moments, peaks - window,
                                                                                      side="left")
    cut = np.sort(dens)[::-1][cap - 1]
    above, tied = np.flatnonzero(dens > cut), np.flatnonzero(dens == cut)
    take = tied[np.round(np.linspace(0, tied.size - 1, cap - above.size)).astype(np.int64)]
    return np.sort(peaks[np.concatenate([above, take])])


def cover_keyframes(signal: np.ndarray, count: int, *, moments: np.ndarray | None = None,
                    fps: float = 120.0, ignore: np.ndarray | None = None) -> np.ndarray:
    """``count`` keyframes by the ``cover`` programme (see the module docstring).

    Parameters
    ----------
    signal : (F, P, 3) float64 metres (root-relative points) or (F, D) float64
    count : int
    moments : (M,) int64, optional
        Frames rewarded when a keyframe lies within ±:data:`MOMENT_WINDOW_S`.
    fps : float
    ignore : (F,) bool, optional
        Frames never chosen and not counted in the error.

    Returns
    -------
    (K,) int64, sorted.
    """
    x3 = np.asarray(signal, dtype=np.float64)
    x3 = x3 if x3.ndim == 3 else x3[:, :, None]
    weight = np.ones(x3.shape[0]) if ignore is None else (~np.asarray(ignore, dtype=bool)).astype(np.float64)
    active = np.flatnonzero(weight > 0)
    return _cover(x3, count, moments, fps, weight, active, None)


def _cover(x3, count, moments, fps, weight, active, sums: PrefixSums | None) -> np.ndarray:
    n = x3.shape[0]
    count = min(int(count), active.size)
    evenly = uniform_active(active, count)
    if count <= 2 or active.size <= count or count > MAX_PROGRAMME_COUNT:
        return evenly if active.size > count else active
    sums = centred_sums(x3, active, weight) if sums is None else sums
    lo, hi = int(active[0]), int(active[-1])
    spacing = (hi - lo + 1) / count
    window = max(1, int(round(MOMENT_WINDOW_S * fps)))
    mo = np.zeros(0, dtype=np.int64) if moments is None else np.unique(np.asarray(moments, dtype=np.int64))
    mo = mo[(mo >= 0) & (mo < n)]
    mo = mo[weight[mo] > 0]
    parts = [np.array([lo, hi]), np.arange(lo, hi + 1, max(1, int(spacing / GRID_PER_SPACING)))]
    if mo.size:
        parts.append(strongest(density_peaks(mo, n, window), mo, window, PEAKS_PER_SPACING * count))
    c = np.unique(np.concatenate(parts))
    c = c[weight[c] > 0]
    density = (np.searchsorted(mo, c + window, side="right") - np.searchsorted(mo, c - window, side="left"))
    sums.need(np.concatenate([c, c + 1, [n]]))  # one pass over x for every span and hold below
    scale = max(sse_of(sums, evenly), 1e-300)
    max_gap = int(np.floor(MAX_GAP_SPACINGS * spacing))
    table, prev, valid = band_table(sums, c, max_gap, scale, min_separation(fps, lo, hi, count))
    head, tail = sums.held(c)
    head, tail = head / scale, tail / scale
    first_ok = c <= lo + int(np.floor(MAX_END_SPACINGS * spacing))
    last_ok = c >= hi - int(np.floor(MAX_END_SPACINGS * spacing))
    # Of the reward steps, keep the selection hitting the most moments whose mean point error
    # is within the budget of evenly spaced frames'. Steps whose squared error exceeds the
    # evenly spaced frames' are dropped; the rest are checked on the exact mean error in
    # order of moments hit, so few of those checks run.

    def moments_hit(keys):
        pos = np.searchsorted(keys, mo)
        near = np.minimum(np.abs(mo - keys[np.clip(pos - 1, 0, keys.size - 1)]),
                          np.abs(mo - keys[np.clip(pos, 0, keys.size - 1)]))
        return int(np.sum(near <= window))

    tried = []
    for step in REWARD_STEPS if mo.size else REWARD_STEPS[:1]:
        idx = banded_dp(table, prev, valid, head, tail, first_ok, last_ok, count, step / count * density)
        if idx is None:
            break
        keys = c[idx]
        if step and sse_of(sums, keys) > scale:
            continue
        tried.append((-moments_hit(keys), step, keys))
    tried.sort(key=lambda r: (r[0], r[1]))
    # Beyond CHECK_FRAMES frames the checks look at evenly spaced frames only (long clips).
    step = -(-n // CHECK_FRAMES)
    even_error = mean_point_error(x3, evenly, weight, step)
    errors = []
    for _, _, keys in tried:
        errors.append(mean_point_error(x3, keys, weight, step))
        if errors[-1] <= ERROR_BUDGET * even_error:
            return keys.astype(np.int64)
    # Nothing within the budget: of those no worse than evenly spaced frames (these included),
    # the one hitting the most moments, then the one with the least error.
    best, rank = evenly, (moments_hit(evenly) if mo.size else 0, -even_error)
    for (neg_hits, _, keys), error in zip(tried, errors):
        if error <= even_error * (1.0 - 1e-4) and (-neg_hits, -error) > rank:
            best, rank = keys, (-neg_hits, -error)
    return best.astype(np.int64)




def select(req) -> Selection:
    """The covering programme, rewarded at the feature flips (:func:`logical_moments`)."""
    values = req.values
    moments = logical_moments(values) if values.shape[1] == 17 else None
    signal = req.signal if req.signal.ndim == 3 else req.signal[:, :, None]
    return covering_selection(
        req, lambda sums, k: _cover(signal, k, moments, req.fps, req.weight, req.active, sums), MAX_PROGRAMME_COUNT)
