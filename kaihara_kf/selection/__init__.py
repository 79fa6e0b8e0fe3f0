"""Keyframe selection: the paper's greedy loop, a covering default, and evenly spaced frames.

Methods (:data:`METHODS`, ``--method``):

``cover`` (the default)
    A dynamic programme over keyframe sets that minimises the squared error of
    linearly interpolating the root-relative point positions between the keyframes
    (every frame counts, so no phase of the clip is left without keyframes), less a
    reward for each *logical moment* within ±:data:`MOMENT_WINDOW_S` of a keyframe: a
    frame where one of the logical features changes its truth value — a hand or toe
    passing the body / other leg (front/back features cross ±:data:`PASS_M`), a hand
    raised above or lowered below the chest, a hand or foot touching or leaving the
    floor (height features; see :func:`logical_moments`). The reward's weight is the
    one of :data:`REWARD_STEPS` that hits the most moments while the mean point error
    stays within :data:`ERROR_BUDGET` × that of evenly spaced frames of the same count
    (none does: the choice no worse than evenly spaced frames that hits the most
    moments, evenly spaced frames included). Hard constraints: no gap between
    consecutive keyframes over :data:`MAX_GAP_SPACINGS` even spacings (clip length /
    count), first and last keyframe within :data:`MAX_END_SPACINGS` spacings of the
    clip's ends. Candidates: a grid of :data:`GRID_PER_SPACING` per even spacing plus the
    frames where most moments lie within the window (at most :data:`PEAKS_PER_SPACING` per
    spacing, those with most moments: the cap matters on very long clips only); a keyframe's
    predecessor lies within the gap bound, so the span table is banded and prefix sums
    (kept at the candidate frames only) give each span's error in O(points). The mean-error
    checks look at every frame up to 100,000 frames, evenly spaced frames beyond. Time
    and memory linear in frames with a small constant (1,000,000 frames of 31 points: a
    few seconds, a few hundred MB beyond the inputs).
    Adaptive count: the smallest count (at least :data:`MIN_COUNT` and
    :data:`MIN_PER_SECOND` per second, at most the cap) at which evenly spaced frames
    interpolate the clip to :data:`COVER_TOLERANCE_M` root-mean-square point error; the
    chosen frames do better than those. At the cap the tolerance may not be met, the
    gap and end constraints always are. A clip whose points all stay within
    :data:`STILL_M` of their mean position gets one keyframe and a warning.
``kaihara``
    SPEC section 3 exactly (Assa, Caspi & Cohen-Or 2005): smooth the feature curve
    with a truncated Gaussian over ``|i − p| ≤ δ``, ``C̄(p) = Σ C(i) w(p,i) / Σ w(p,i)``,
    ``w = exp(−|p − i|² / δ²)`` (the paper prints the exponent without its minus sign:
    a typo); repeat: ``d(p) = ‖C(p) − C̄(p)‖``, the frame with the largest ``d`` is a
    keyframe ``p_i``, pull the smooth curve onto the real one near it,
    ``C̄ ← α C + (1 − α) C̄`` with ``α = exp(−|p − p_i|² / γ²)``. δ and γ default to
    :data:`DEFAULT_DELTA_S` / :data:`DEFAULT_GAMMA_S` seconds. The adaptive count
    stops when the largest remaining deviation falls below :data:`STOP_FRACTION` of
    the features' range (the diagonal of their bounding box), with at least
    :data:`MIN_COUNT` and :data:`MIN_PER_SECOND` per second and at most the cap.
``uniform``
    Evenly spaced frames (the baseline), adaptive count as ``cover``.

δ and γ are used by ``kaihara`` only (the others record them). All constants were
chosen by the sweep in ``benchmarks/score_events.py`` (table in the README).
"""

from __future__ import annotations

import numpy as np

from ..errors import UsageError
from ..model import Selection
from ..options import MAX_ADAPTIVE_COUNT as MAX_COUNT  # the adaptive cap: options.py holds every count cap

__all__ = [
    "METHODS",
    "DEFAULT_METHOD",
    "SCORE_LABELS",
    "DEFAULT_DELTA_S",
    "DEFAULT_GAMMA_S",
    "STOP_FRACTION",
    "MIN_COUNT",
    "MIN_PER_SECOND",
    "MAX_COUNT",
    "MAX_RANKED_KEYFRAMES",
    "importance_order",
    "COVER_TOLERANCE_M",
    "ERROR_BUDGET",
    "MAX_GAP_SPACINGS",
    "MAX_END_SPACINGS",
    "STILL_M",
    "PEAKS_PER_SPACING",
    "smooth",
    "greedy_keyframes",
    "uniform_frames",
    "logical_moments",
    "interpolation_error",
    "cover_keyframes",
    "select_keyframes",
]

#: Selection methods by name (``--method``); ``kaihara`` is SPEC section 3 exactly.
METHODS: tuple[str, ...] = ("cover", "kaihara", "uniform")
DEFAULT_METHOD = "cover"
#: What ``Selection.score`` is, per method: a title for the sheet's score strip.
SCORE_LABELS: dict[str, str] = {
    "cover": "interpolation error between keyframes, RMS over points (m)",
    "kaihara": "selection score d(p) = |C(p) − C̄(p)|  (m)",
    "uniform": "interpolation error between keyframes, RMS over points (m)",
}

# kaihara (SPEC section 3)
DEFAULT_DELTA_S = 0.15
DEFAULT_GAMMA_S = 0.10
STOP_FRACTION = 0.03
# every method
MIN_COUNT = 3
MIN_PER_SECOND = 1.5
# cover
#: Adaptive count: root-mean-square point error (metres) the keyframes must interpolate the clip to.
COVER_TOLERANCE_M = 0.03
#: The moment reward may cost at most this fraction of evenly spaced frames' RMS point error.
ERROR_BUDGET = 0.9
#: Reward weights tried, per keyframe, relative to evenly spaced frames' squared error.
REWARD_STEPS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
#: Beyond this many keyframes ``cover`` returns evenly spaced frames (the programme's
#: back-pointers are count × candidates; a contact sheet shows far fewer).
MAX_PROGRAMME_COUNT = 1000
#: Candidate grid: this many per even spacing (besides the moments).
GRID_PER_SPACING = 8
MAX_GAP_SPACINGS = 3.0
MAX_END_SPACINGS = 1.5
MOMENT_WINDOW_S = 0.1
#: A front/back or above/below feature must cross ±this (metres) to count as a change.
PASS_M = 0.03
#: A hand or foot is on the floor below its lowest height + ON, off above + OFF (metres) ...
CONTACT_ON_M, CONTACT_OFF_M = 0.04, 0.07
#: ... for limbs whose 5th-percentile height is below this (others never touch the floor).
CONTACT_REACH_M = 0.2
#: Every point within this of its mean position (metres) over the clip: no motion.
STILL_M = 0.01

_SIGNED = ("lhand_front_of_body", "rhand_front_of_body", "lhand_above_chest", "rhand_above_chest",
           "ltoes_front_of_rleg", "rtoes_front_of_lleg")
_HEIGHTS = ("lhand_height", "rhand_height", "lfoot_height", "rfoot_height")
# exp(-x) is exactly 0.0 in float64 for x above this, so the pull-back leaves such frames unchanged.
_EXP_ZERO = 746.0
# Smoothing costing more multiply-adds than this runs by FFT (F log F instead of F × δ);
# below it the direct sum (the numbers the defaults have always given).
_DIRECT_WORK = 50_000_000
#: ``cover``: at most this many moment-density peaks per even spacing join the candidates
#: (CMU clips have far fewer); bounds the banded span table on very long clips.
PEAKS_PER_SPACING = 32
# Frames per chunk of the passes over (F, P, 3) positions: temporaries stay a few tens of MB.
_CHUNK = 32_768
# The mean-error checks of ``cover`` look at every frame up to this many, evenly spaced
# frames beyond (very long clips): the checks then cost the same at any length.
_CHECK_FRAMES = 100_000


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


def uniform_frames(n_frames: int, count: int) -> np.ndarray:
    """``count`` evenly spaced frames, each at the centre of an equal share of the clip."""
    count = max(0, min(int(count), n_frames))
    return np.floor((np.arange(count) + 0.5) * n_frames / max(count, 1)).astype(np.int64)


def _uniform_active(active: np.ndarray, count: int) -> np.ndarray:
    """Evenly spaced frames over the span of the ``active`` frames, moved onto active ones."""
    lo, hi = int(active[0]), int(active[-1])
    want = lo + uniform_frames(hi - lo + 1, min(count, active.size))
    pos = np.clip(np.searchsorted(active, want), 0, active.size - 1)
    left = active[np.maximum(pos - 1, 0)]
    snapped = np.where(np.abs(active[pos] - want) < np.abs(left - want), active[pos], left)
    out = np.unique(snapped)
    if out.size < min(count, active.size):  # snapping merged some: fill from the rest
        rest = np.setdiff1d(active, out)
        out = np.sort(np.concatenate((out, rest[uniform_frames(rest.size, min(count, active.size) - out.size)])))
    return out.astype(np.int64)


# --- cover ------------------------------------------------------------------------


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
        from ..features import FEATURE_NAMES as names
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


def _interpolation_distance(x3: np.ndarray, keyframes: np.ndarray, frames: np.ndarray | None = None,
                            dtype=None) -> np.ndarray:
    """(len(frames), P) distance of each point from its linear interpolation between keyframes.

    ``frames`` (default: all) are the frames measured; ``dtype`` the precision of the
    positions in the sum (default x3's). Callers pass frames in chunks of :data:`_CHUNK`.
    """
    keys = np.unique(np.asarray(keyframes, dtype=np.int64))
    t = np.arange(x3.shape[0]) if frames is None else frames
    i = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, keys.size - 1)
    j = np.minimum(i + 1, keys.size - 1)
    a, b = keys[i], keys[j]
    u = np.clip((t - a) / np.maximum(b - a, 1), 0.0, 1.0)[:, None, None]
    xt, xa, xb = x3[t], x3[a], x3[b]
    if dtype is not None:
        xt, xa, xb = xt.astype(dtype), xa.astype(dtype), xb.astype(dtype)
    diff = xt - xa
    diff -= u * (xb - xa)
    return np.sqrt(np.einsum("fpc,fpc->fp", diff, diff))


def _chunks(frames: np.ndarray):
    for s in range(0, frames.size, _CHUNK):
        yield s, frames[s:s + _CHUNK]


def interpolation_error(positions: np.ndarray, keyframes: np.ndarray) -> np.ndarray:
    """Per-frame error of linear interpolation between keyframes; (F,) float64, metres.

    Root-mean-square over points of the distance between each point and its value
    interpolated linearly between the neighbouring keyframes (held before the first
    and after the last). ``positions`` (F, P, 3) or (F, D) for a plain signal.
    """
    x = np.asarray(positions, dtype=np.float64)
    x = x if x.ndim == 3 else x[:, :, None]
    out = np.empty(x.shape[0])
    for s, t in _chunks(np.arange(x.shape[0])):
        dist = _interpolation_distance(x, keyframes, t)
        out[s:s + t.size] = np.sqrt(np.mean(dist * dist, axis=1))
    return out


def _active_mean(x: np.ndarray, active: np.ndarray) -> np.ndarray:
    """``x[active].mean(axis=0)`` for (F, D) x without copying x: rows summed in order, in chunks."""
    acc = np.zeros((1, x.shape[1]))
    for _, rows in _chunks(active):
        acc = np.add.reduce(np.concatenate([acc, x[rows]]), axis=0, keepdims=True)
    return acc[0] / active.size


class _Sums:
    """Exclusive prefix sums over frames of w, w·t, w·t², w·|x|² ((F+1,) each) and of w·x, w·t·x.

    x is (F, D) less ``mean`` (centred: smaller sums), never copied. The (D,)-wide sums
    w·x and w·t·x are kept only at the frames asked for (:meth:`need`, called by
    :meth:`span` and :meth:`held`), each new set in one chunked pass over x: memory
    linear in frames with a small constant instead of two (F+1, D) float64 tables.
    Rows are summed in frame order as ``np.cumsum`` does, so the values are the same.
    """

    def __init__(self, x: np.ndarray, w: np.ndarray, mean: np.ndarray | None = None):
        n = x.shape[0]
        self.xr, self.wf = x, w
        self.mean = np.zeros(x.shape[1]) if mean is None else mean
        self.t = np.arange(n, dtype=np.float64) - 0.5 * (n - 1)
        t = self.t

        def ex(a):
            out = np.zeros((n + 1,) + a.shape[1:])
            np.cumsum(a, axis=0, out=out[1:])
            return out

        xx = np.empty(n)
        for s, rows in _chunks(np.arange(n)):
            xc = self.x(rows)
            xx[s:s + rows.size] = np.einsum("fd,fd->f", xc, xc)
        self.w0, self.w1, self.w2 = ex(w), ex(w * t), ex(w * t * t)
        self.xx = ex(w * xx)
        self.n = n
        self.rows = np.zeros(0, dtype=np.int64)
        self._x1 = self._x2 = np.zeros((0, x.shape[1]))

    def x(self, rows: np.ndarray) -> np.ndarray:
        """Centred x at frames ``rows``; (len(rows), D) float64."""
        return self.xr[rows] - self.mean

    def need(self, idx: np.ndarray) -> None:
        """Make the prefix sums at frames ``idx`` (0 … F) available: one pass for the new ones."""
        idx = np.asarray(idx, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self.rows, idx), max(self.rows.size - 1, 0))
        missing = idx[self.rows[pos] != idx] if self.rows.size else idx
        if missing.size == 0:
            return
        new = np.unique(missing)
        d = self.xr.shape[1]
        x1, x2 = np.zeros((new.size, d)), np.zeros((new.size, d))
        c1, c2 = np.zeros(d), np.zeros(d)
        stop = int(new[-1])
        for s in range(0, stop, _CHUNK):
            e = min(s + _CHUNK, stop)
            xc = self.x(np.arange(s, e))
            a1 = self.wf[s:e, None] * xc
            a2 = (self.wf[s:e] * self.t[s:e])[:, None] * xc
            a1[0] += c1  # carry first, then the chunk in order: the sums np.cumsum gives
            a2[0] += c2
            np.cumsum(a1, axis=0, out=a1)
            np.cumsum(a2, axis=0, out=a2)
            lo, hi = np.searchsorted(new, [s + 1, e + 1])
            x1[lo:hi], x2[lo:hi] = a1[new[lo:hi] - s - 1], a2[new[lo:hi] - s - 1]
            c1, c2 = a1[-1].copy(), a2[-1].copy()
        rows = np.concatenate([self.rows, new])
        order = np.argsort(rows, kind="stable")
        self.rows = rows[order]
        self._x1, self._x2 = np.concatenate([self._x1, x1])[order], np.concatenate([self._x2, x2])[order]

    def x1(self, idx: np.ndarray) -> np.ndarray:
        """Prefix sum at frames ``idx``, all made available by :meth:`need` before."""
        return self._x1[np.searchsorted(self.rows, idx)]

    def x2(self, idx: np.ndarray) -> np.ndarray:
        """Prefix sum at frames ``idx``, all made available by :meth:`need` before."""
        return self._x2[np.searchsorted(self.rows, idx)]

    def span(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Weighted squared error of interpolating x linearly from frame a to b, over a < f < b."""
        lo = a + 1
        s0, s1, s2 = self.w0[b] - self.w0[lo], self.w1[b] - self.w1[lo], self.w2[b] - self.w2[lo]
        sxx = self.xx[b] - self.xx[lo]
        self.need(np.concatenate([lo, b]))
        sx, stx = self.x1(b) - self.x1(lo), self.x2(b) - self.x2(lo)
        xa, xb = self.x(a), self.x(b)
        v = xb - xa
        ta = self.t[a]
        length = (b - a).astype(np.float64)
        sux = stx - ta[:, None] * sx  # Σ w u x with u = t − t_a
        su = s1 - ta * s0
        suu = s2 - 2.0 * ta * s1 + ta * ta * s0
        dot = lambda p, q: np.einsum("nd,nd->n", p, q)  # noqa: E731
        sse = (sxx - 2.0 * dot(xa, sx) - 2.0 / length * dot(v, sux) + dot(xa, xa) * s0
               + 2.0 / length * dot(xa, v) * su + dot(v, v) / length**2 * suu)
        return np.maximum(sse, 0.0)

    def held(self, c: np.ndarray):
        """Squared error of holding x[c] over the frames before c (head) and after c (tail)."""
        xc = self.x(c)
        n = self.n
        self.need(np.concatenate([c, c + 1, [n]]))
        nn = np.einsum("nd,nd->n", xc, xc)
        head = self.xx[c] - 2.0 * np.einsum("nd,nd->n", xc, self.x1(c)) + nn * self.w0[c]
        tail = ((self.xx[n] - self.xx[c + 1]) - 2.0 * np.einsum("nd,nd->n", xc, self.x1(np.array([n])) - self.x1(c + 1))
                + nn * (self.w0[n] - self.w0[c + 1]))
        return np.maximum(head, 0.0), np.maximum(tail, 0.0)


def _band_table(sums: _Sums, c: np.ndarray, max_gap: int, scale: float):
    """Span errors between candidates at most ``max_gap`` frames apart, banded.

    Returns ``(table (M, B), prev (M, B) int64, valid (M, B) bool)`` with
    ``table[j, o-1]`` the error (/ ``scale``) of the span from ``c[j-o]`` to ``c[j]``:
    memory and time linear in the number of candidates.
    """
    m = c.size
    band = int(np.max(np.searchsorted(c, c + max_gap, side="right") - np.arange(m) - 1)) if m > 1 else 0
    band = max(band, 1)
    table = np.full((m, band), np.inf)
    for o in range(1, min(band, m - 1) + 1):
        a, b = c[:-o], c[o:]
        ok = (b - a) <= max_gap
        vals = np.full(a.size, np.inf)
        if ok.any():
            vals[ok] = sums.span(a[ok], b[ok]) / scale
        table[o:, o - 1] = vals
    prev = np.arange(m)[:, None] - np.arange(1, band + 1)[None, :]
    valid = (prev >= 0) & np.isfinite(table)
    return table, np.where(prev >= 0, prev, 0), valid


def _banded_dp(table, prev, valid, head, tail, first_ok, last_ok, count: int, bonus: np.ndarray):
    """The ``count`` candidates (indices) minimising head + Σ spans + tail − Σ bonus, or None."""
    m = head.size
    rows = np.arange(m)
    cost = np.where(first_ok, head - bonus, np.inf)
    back = np.zeros((count, m), dtype=np.int64)
    for k in range(1, count):
        tot = np.where(valid, cost[prev] + table, np.inf)
        arg = np.argmin(tot, axis=1)
        back[k] = prev[rows, arg]
        cost = tot[rows, arg] - bonus
    final = np.where(last_ok, cost + tail, np.inf)
    j = int(np.argmin(final))
    if not np.isfinite(final[j]):
        return None
    path = [j]
    for k in range(count - 1, 0, -1):
        j = int(back[k, j])
        path.append(j)
    return np.array(path[::-1])


def _density_peaks(moments: np.ndarray, n: int, window: int) -> np.ndarray:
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


def _mean_point_error(x3: np.ndarray, keys: np.ndarray, weight: np.ndarray, frames: np.ndarray) -> float:
    """Mean over weighted ``frames`` and points of the interpolation distance (metres, float32 sums)."""
    per = np.empty(frames.size, dtype=np.float32)
    for s, t in _chunks(frames):
        per[s:s + t.size] = _interpolation_distance(x3, keys, t, np.float32).mean(axis=1)
    w = weight[frames]
    return float(np.sum(per * w) / max(float(np.sum(w)), 1.0))


def _strongest(peaks: np.ndarray, moments: np.ndarray, window: int, cap: int) -> np.ndarray:
    """At most ``cap`` of ``peaks``: those with most moments within ±window, ties evenly spread."""
    if peaks.size <= cap:
        return peaks
    dens = np.searchsorted(moments, peaks + window, side="right") - np.searchsorted(moments, peaks - window,
                                                                                      side="left")
    cut = np.sort(dens)[::-1][cap - 1]
    above, tied = np.flatnonzero(dens > cut), np.flatnonzero(dens == cut)
    take = tied[np.round(np.linspace(0, tied.size - 1, cap - above.size)).astype(np.int64)]
    return np.sort(peaks[np.concatenate([above, take])])


def _sse_of(sums: _Sums, keys: np.ndarray) -> float:
    head, tail = sums.held(keys[[0, -1]])
    return float(head[0] + tail[1] + (sums.span(keys[:-1], keys[1:]).sum() if keys.size > 1 else 0.0))


#: Above this many keyframes :func:`importance_order` keeps time order (its search is quadratic).
MAX_RANKED_KEYFRAMES = 64


def importance_order(sums: _Sums, keys: np.ndarray) -> np.ndarray:
    """Keyframes most important first, for the sheet's card and capped strips.

    ``cover`` and ``uniform`` choose their keyframes together, so there is no order of
    picking; this ranks them by what they reconstruct: keyframes are dropped one at a
    time, always the one whose loss adds the least interpolation error, and the last
    ones standing come first. A prefix of the order therefore still covers the clip
    (a card's six poses span the motion instead of its first second).

    Returns
    -------
    (K,) int64, a permutation of ``keys`` (time order when K > :data:`MAX_RANKED_KEYFRAMES`).
    """
    keys = np.asarray(keys, dtype=np.int64)
    if keys.size <= 1 or keys.size > MAX_RANKED_KEYFRAMES:
        return keys.copy()
    alive = list(keys)
    dropped: list[int] = []
    while len(alive) > 1:
        costs = [_sse_of(sums, np.array(alive[:i] + alive[i + 1:], dtype=np.int64)) for i in range(len(alive))]
        dropped.append(alive.pop(int(np.argmin(costs))))
    return np.array(alive + dropped[::-1], dtype=np.int64)


def cover_keyframes(signal: np.ndarray, count: int, *, moments: np.ndarray | None = None,
                    fps: float = 120.0, ignore: np.ndarray | None = None, _sums=None) -> np.ndarray:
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
    n = x3.shape[0]
    weight = np.ones(n) if ignore is None else (~ignore).astype(np.float64)
    active = np.flatnonzero(weight > 0)
    count = min(int(count), active.size)
    evenly = _uniform_active(active, count)
    if count <= 2 or active.size <= count or count > MAX_PROGRAMME_COUNT:
        return evenly if active.size > count else active
    sums = _centred_sums(x3, active, weight) if _sums is None else _sums
    lo, hi = int(active[0]), int(active[-1])
    spacing = (hi - lo + 1) / count
    window = max(1, int(round(MOMENT_WINDOW_S * fps)))
    mo = np.zeros(0, dtype=np.int64) if moments is None else np.unique(np.asarray(moments, dtype=np.int64))
    mo = mo[(mo >= 0) & (mo < n)]
    mo = mo[weight[mo] > 0]
    parts = [np.array([lo, hi]), np.arange(lo, hi + 1, max(1, int(spacing / GRID_PER_SPACING)))]
    if mo.size:
        parts.append(_strongest(_density_peaks(mo, n, window), mo, window, PEAKS_PER_SPACING * count))
    c = np.unique(np.concatenate(parts))
    c = c[weight[c] > 0]
    density = (np.searchsorted(mo, c + window, side="right") - np.searchsorted(mo, c - window, side="left"))
    sums.need(np.concatenate([c, c + 1, [n]]))  # one pass over x for every span and hold below
    scale = max(_sse_of(sums, evenly), 1e-300)
    max_gap = int(np.floor(MAX_GAP_SPACINGS * spacing))
    table, prev, valid = _band_table(sums, c, max_gap, scale)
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
        idx = _banded_dp(table, prev, valid, head, tail, first_ok, last_ok, count, step / count * density)
        if idx is None:
            break
        keys = c[idx]
        if step and _sse_of(sums, keys) > scale:
            continue
        tried.append((-moments_hit(keys), step, keys))
    tried.sort(key=lambda r: (r[0], r[1]))
    # The checks compare errors of a few millimetres to each other: float32 is exact enough
    # and halves the memory traffic of this, the costliest step on long clips; beyond
    # _CHECK_FRAMES frames they look at evenly spaced frames only.
    frames = np.arange(0, n, -(-n // _CHECK_FRAMES))
    even_error = _mean_point_error(x3, evenly, weight, frames)
    errors = []
    for _, _, keys in tried:
        errors.append(_mean_point_error(x3, keys, weight, frames))
        if errors[-1] <= ERROR_BUDGET * even_error:
            return keys.astype(np.int64)
    # Nothing within the budget: of those no worse than evenly spaced frames (these included),
    # the one hitting the most moments, then the one with the least error.
    best, rank = evenly, (moments_hit(evenly) if mo.size else 0, -even_error)
    for (neg_hits, _, keys), error in zip(tried, errors):
        if error <= even_error * (1.0 - 1e-4) and (-neg_hits, -error) > rank:
            best, rank = keys, (-neg_hits, -error)
    return best.astype(np.int64)


# --- the entry point ----------------------------------------------------------------


def _still(signal: np.ndarray, active: np.ndarray, sums: _Sums) -> bool:
    far = 0.0
    for _, rows in _chunks(active):
        d = sums.x(rows).reshape((rows.size,) + signal.shape[1:])
        far = max(far, float(np.max(np.sqrt(np.einsum("fpc,fpc->fp", d, d)))))
    return far < STILL_M


def _centred_sums(x3: np.ndarray, active: np.ndarray, weight: np.ndarray) -> _Sums:
    x = x3.reshape(x3.shape[0], -1)
    return _Sums(x, weight, _active_mean(x, active))


def _coverage_count(x3: np.ndarray, active: np.ndarray, weight: np.ndarray, lo_count: int, cap: int,
                    sums: _Sums) -> int:
    """Smallest count in [lo_count, cap] whose evenly spaced frames interpolate the clip to
    :data:`COVER_TOLERANCE_M` root-mean-square point error (the cap when none does)."""
    limit = COVER_TOLERANCE_M**2 * float(np.sum(weight)) * x3.shape[1]

    def ok(k):
        return _sse_of(sums, _uniform_active(active, k)) <= limit

    if (cap - lo_count + 1) * cap <= 100_000:  # every count's frames in one pass over x
        ks = np.concatenate([_uniform_active(active, k) for k in range(lo_count, cap + 1)])
        sums.need(np.concatenate([ks, ks + 1, [x3.shape[0]]]))
    if lo_count >= cap or ok(lo_count):
        return min(lo_count, cap)
    if not ok(cap):
        return cap
    a, b = lo_count, cap  # ok(a) False, ok(b) True
    while b - a > 1:
        mid = (a + b) // 2
        a, b = (a, mid) if ok(mid) else (mid, b)
    return b


def select_keyframes(values: np.ndarray, *, count: int | None = None, delta: float | None = None,
                     gamma: float | None = None, fps: float = 120.0, max_count: int | None = None,
                     method: str | None = None, positions: np.ndarray | None = None,
                     ignore: np.ndarray | None = None) -> Selection:
    """Choose keyframes from a feature matrix.

    Parameters
    ----------
    values : (F, D) float64
        Feature curves (metres).
    count : int, optional
        Number of keyframes; None chooses adaptively.
    delta, gamma : float, optional
        Widths in frames (``kaihara``); default :data:`DEFAULT_DELTA_S` / :data:`DEFAULT_GAMMA_S` × fps.
    fps : float
        Frame rate used to convert the defaults.
    max_count : int, optional
        Cap for the adaptive count (default :data:`MAX_COUNT`).
    method : str, optional
        One of :data:`METHODS` (default :data:`DEFAULT_METHOD`).
    positions : (F, P, 3) float64, metres, optional
        Root-relative point positions: what ``cover`` interpolates (the feature curves
        when absent).
    ignore : (F,) bool, optional
        Frames never chosen and left out of the score scale (e.g. a calibration T-pose).

    Raises
    ------
    UsageError
        Unknown method, bad shapes, non-finite values or parameters, nothing left to choose.
    """
    method = DEFAULT_METHOD if method is None else str(method)
    delta_given, gamma_given = delta, gamma
    if method not in METHODS:
        raise UsageError(f"unknown selection method '{method}'; choose one of {', '.join(METHODS)}")
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[0] == 0:
        raise UsageError("feature matrix must be (frames, features) with at least one frame")
    if not np.all(np.isfinite(values)):
        raise UsageError("feature matrix has non-finite values (NaN or inf); check the motion file")
    if count is not None and count < 1:
        raise UsageError(f"count must be at least 1, got {count}")
    if not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"fps must be a positive number, got {fps}")
    delta = float(delta) if delta is not None else DEFAULT_DELTA_S * fps
    gamma = float(gamma) if gamma is not None else DEFAULT_GAMMA_S * fps
    if not (delta > 0 and gamma > 0 and np.isfinite(delta) and np.isfinite(gamma)):
        raise UsageError(f"delta and gamma must be positive frame counts, got {delta} and {gamma}")
    n = values.shape[0]
    if ignore is not None:
        ignore = np.asarray(ignore, dtype=bool)
        if ignore.shape != (n,):
            raise UsageError(f"ignore mask must have one entry per frame ({n}), got shape {ignore.shape}")
        if ignore.all():
            raise UsageError("every frame is marked to ignore: nothing left to choose keyframes from")
        if not ignore.any():
            ignore = None
    if positions is not None:
        positions = np.asarray(positions, dtype=np.float64)
        if positions.ndim != 3 or positions.shape[0] != n or positions.shape[2] != 3:
            raise UsageError(f"positions must be (frames={n}, points, 3), got shape {positions.shape}")
        if positions.shape[1] == 0:
            raise UsageError("positions have no points; pass None to select on the feature curves")
        if not np.all(np.isfinite(positions)):
            raise UsageError("point positions have non-finite values (NaN or inf); check the motion file")
    max_cap = int(max_count or MAX_COUNT)
    if method == "kaihara":
        return _kaihara(values, count, delta, gamma, fps, max_cap, ignore)
    given_widths = (delta_given, gamma_given) != (None, None)

    signal = positions if positions is not None else values[:, :, None]
    weight = np.ones(n) if ignore is None else (~ignore).astype(np.float64)
    active = np.flatnonzero(weight > 0)
    warnings: tuple[str, ...] = ()
    if given_widths:
        warnings += (f"delta and gamma apply to method kaihara only; method {method} does not use them",)
    signal = signal if signal.ndim == 3 else signal[:, :, None]
    sums = _centred_sums(signal, active, weight)
    if count is None:
        if _still(signal, active, sums):
            k = 1
            warnings = (f"no motion: every point stays within {STILL_M * 100:g} cm of its mean position; "
                        "one keyframe",)
        else:
            lo_count = min(active.size, max_cap, max(MIN_COUNT, int(np.ceil(MIN_PER_SECOND * active.size / fps))))
            k = _coverage_count(signal, active, weight, lo_count, min(max_cap, active.size), sums)
    else:
        k = min(int(count), active.size)
    if method == "cover":
        if k > MAX_PROGRAMME_COUNT:
            warnings += (f"cover: {k} keyframes is more than the programme takes ({MAX_PROGRAMME_COUNT}); "
                         "evenly spaced frames",)
        moments = logical_moments(values) if values.shape[1] == 17 else None
        keys = cover_keyframes(signal, k, moments=moments, fps=fps, ignore=ignore, _sums=sums)
    else:
        keys = _uniform_active(active, k)
    score = interpolation_error(signal, keys) * weight
    return Selection(
        keyframes=keys,
        pick_order=importance_order(sums, keys),
        uniform=_uniform_active(active, keys.size),
        score=score,
        delta=delta,
        gamma=gamma,
        auto_count=count is None,
        method=method,
        warnings=warnings,
    )


def _kaihara(values, count, delta, gamma, fps, max_cap, ignore) -> Selection:
    n = values.shape[0]
    smoothed = smooth(values, delta)
    allowed = None if ignore is None else ~ignore
    active = values if allowed is None else values[allowed]
    n_active = active.shape[0]
    span = float(np.linalg.norm(active.max(axis=0) - active.min(axis=0)))
    picks, initial = greedy_keyframes(
        values, smoothed, gamma, count,
        stop_below=STOP_FRACTION * span,
        min_count=min(n_active, max_cap, max(MIN_COUNT, int(np.ceil(MIN_PER_SECOND * n_active / fps)))),
        max_count=max_cap, allowed=allowed,
    )
    keyframes = np.sort(picks)
    uniform = uniform_frames(n, len(picks)) if ignore is None else _uniform_active(np.flatnonzero(allowed), len(picks))
    return Selection(
        keyframes=keyframes,
        pick_order=picks,
        uniform=uniform,
        score=initial if ignore is None else np.where(allowed, initial, 0.0),
        delta=delta,
        gamma=gamma,
        auto_count=count is None,
        method="kaihara",
    )
