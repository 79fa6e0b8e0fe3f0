"""The banded dynamic programme shared by ``logical`` and ``cover``.

Keyframes are chosen from sorted candidate frames ``c`` (M,). A keyframe's predecessor
lies within the gap bound, so the table of span costs is banded: ``table[j, o-1]`` is the
cost of the span from ``c[j-o]`` to ``c[j]``, and time and memory are linear in the
candidates (times the band, times the count for the back-pointers).
"""

from __future__ import annotations

import numpy as np

from .interpolation import AnchoredSpans, PrefixSums

__all__ = ["MAX_PROGRAMME_COUNT", "GRID_PER_SPACING", "MIN_SEPARATION_S", "min_separation", "band_table",
           "banded_dp"]

#: Beyond this many keyframes the programmes return evenly spaced frames (the back-pointers
#: are count × candidates; a contact sheet shows far fewer).
MAX_PROGRAMME_COUNT = 1000
#: Candidate grid: this many per even spacing (besides the frames near events or moments).
GRID_PER_SPACING = 8
#: No two keyframes closer than this (seconds) ...
MIN_SEPARATION_S = 0.05


def min_separation(fps: float, lo: int, hi: int, count: int) -> int:
    """Frames between keyframes at least: :data:`MIN_SEPARATION_S`, unless ``count`` keyframes
    between frames ``lo`` and ``hi`` cannot keep it (a count asked for wins)."""
    return max(1, min(int(np.ceil(MIN_SEPARATION_S * fps)), (hi - lo) // max(count - 1, 1)))


def band_table(sums: PrefixSums, c: np.ndarray, max_gap: int, scale: float, min_gap: int = 1):
    """Span errors between candidates ``min_gap`` to ``max_gap`` frames apart, banded.

    Returns
    -------
    table : (M, B) float64
        ``table[j, o-1]``: squared interpolation error (/ ``scale``) of the span from
        ``c[j-o]`` to ``c[j]``; inf where the span is out of bounds.
    prev : (M, B) int64
        ``j - o`` (0 where negative).
    valid : (M, B) bool
    """
    m = c.size
    band = int(np.max(np.searchsorted(c, c + max_gap, side="right") - np.arange(m) - 1)) if m > 1 else 0
    band = max(band, 1)
    table = np.full((m, band), np.inf)
    spans = AnchoredSpans(sums, c)
    for o in range(1, min(band, m - 1) + 1):
        length = c[o:] - c[:-o]
        ok = (length <= max_gap) & (length >= min_gap)
        if ok.any():
            table[o:, o - 1] = np.where(ok, spans.offset(o) / scale, np.inf)
    prev = np.arange(m)[:, None] - np.arange(1, band + 1)[None, :]
    valid = (prev >= 0) & np.isfinite(table)
    return table, np.where(prev >= 0, prev, 0), valid


def banded_dp(table, prev, valid, head, tail, first_ok, last_ok, count: int, bonus: np.ndarray | float = 0.0):
    """The ``count`` candidates (indices) minimising head + Σ spans + tail − Σ bonus, or None.

    ``table`` must be inf wherever ``valid`` is False (as :func:`band_table` makes it);
    ``head``/``tail`` (M,): cost of the clip before the first / after the last keyframe;
    ``first_ok``/``last_ok`` (M,) bool: where the first / last keyframe may be; ``bonus``
    (M,) or scalar, per keyframe.
    """
    m = head.size
    rows = np.arange(m)
    bonus = np.broadcast_to(np.asarray(bonus, dtype=np.float64), (m,))
    cost = np.where(first_ok, head - bonus, np.inf)
    back = np.zeros((count, m), dtype=np.int64)
    for k in range(1, count):
        tot = cost[prev] + table  # inf wherever the span is out of bounds (not valid)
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
