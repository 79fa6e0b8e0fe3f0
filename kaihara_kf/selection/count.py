"""The adaptive counts: how many keyframes when the caller does not say.

* ``logical`` — the count a person reads: one keyframe per meaning change (events within
  ±:data:`EVENT_WINDOW_S` of one frame counted once: the fewest frames that have every
  event within that window, :func:`moment_frames`), plus what the gap and end bounds need
  between and beyond them (:func:`logical_count`); never more than
  :data:`READING_FACTOR` × events + 1 on a clip with up to :data:`READING_EVENTS` events, nor
  more than fit ``MIN_SEPARATION_S`` apart; at least ``MIN_COUNT`` where that bound allows.
* ``cover`` and ``uniform`` — the smallest count at which evenly spaced frames interpolate
  the clip to :data:`COVER_TOLERANCE_M` root-mean-square point error (:func:`coverage_count`).
* ``kaihara`` — its own stopping rule (see :mod:`.kaihara`), within :func:`min_count`.

Every adaptive count is at most the cap (:data:`MAX_COUNT` unless the caller gives one).
A clip whose points all stay within :data:`STILL_M` of their mean position gets one
keyframe (``logical``, ``cover``, ``uniform``).
"""

from __future__ import annotations

import numpy as np

from ..options import MAX_ADAPTIVE_COUNT as MAX_COUNT  # the adaptive cap: options.py holds every count cap
from .interpolation import PrefixSums, chunks, sse_of
from .programme import MIN_SEPARATION_S
from .spacing import uniform_active

__all__ = ["MIN_COUNT", "MIN_PER_SECOND", "MAX_COUNT", "COVER_TOLERANCE_M", "STILL_M", "EVENT_WINDOW_S",
           "READING_FACTOR", "READING_EVENTS", "MAX_GAP_SPACINGS", "MAX_END_SPACINGS", "min_count",
           "coverage_count", "is_still", "moment_frames", "logical_count"]

MIN_COUNT = 3
MIN_PER_SECOND = 1.5
#: ``cover``/``uniform``: root-mean-square point error (metres) evenly spaced frames must reach.
COVER_TOLERANCE_M = 0.03
#: Every point within this of its mean position (metres) over the clip: no motion.
STILL_M = 0.01
#: A keyframe within ± this (seconds) of an event shows it; events this close to one frame count once.
EVENT_WINDOW_S = 0.1
#: ``logical``: at most this × events + 1 keyframes on a clip with up to READING_EVENTS events.
READING_FACTOR = 1.3
READING_EVENTS = 24
#: No gap between consecutive keyframes over this many even spacings (clip length / count) ...
MAX_GAP_SPACINGS = 3.0
#: ... and the first and last keyframe within this many of the clip's ends.
MAX_END_SPACINGS = 1.5


def min_count(n_active: int, fps: float, cap: int) -> int:
    """At least :data:`MIN_COUNT` and :data:`MIN_PER_SECOND` per second, at most the cap and the frames."""
    return min(n_active, cap, max(MIN_COUNT, int(np.ceil(MIN_PER_SECOND * n_active / fps))))


def is_still(signal: np.ndarray, active: np.ndarray, sums: PrefixSums) -> bool:
    """Every point of (F, P, 3) ``signal`` within :data:`STILL_M` of its mean over ``active``."""
    far = 0.0
    for _, rows in chunks(active):
        d = sums.x(rows).reshape((rows.size,) + signal.shape[1:])
        far = max(far, float(np.max(np.sqrt(np.einsum("fpc,fpc->fp", d, d)))))
    return far < STILL_M


def coverage_count(x3: np.ndarray, active: np.ndarray, weight: np.ndarray, lo_count: int, cap: int,
                   sums: PrefixSums) -> int:
    """Smallest count in [lo_count, cap] whose evenly spaced frames interpolate the clip to
    :data:`COVER_TOLERANCE_M` root-mean-square point error (the cap when none does)."""
    limit = COVER_TOLERANCE_M**2 * float(np.sum(weight)) * x3.shape[1]

    def ok(k):
        return sse_of(sums, uniform_active(active, k)) <= limit

    if (cap - lo_count + 1) * cap <= 100_000:  # every count's frames in one pass over x
        ks = np.concatenate([uniform_active(active, k) for k in range(lo_count, cap + 1)])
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


def moment_frames(events: np.ndarray, window: int, limit: int | None = None) -> np.ndarray:
    """The fewest frames that have every event within ±``window`` frames; (M,) int64.

    Greedy from the first event: a frame ``window`` after the first event not yet within
    reach, which is optimal for points on a line. A loop over moments, not frames (each
    step skips every event the frame reaches); ``limit``: stop after that many.
    """
    events = np.unique(np.asarray(events, dtype=np.int64))
    out: list[int] = []
    i = 0
    while i < events.size and (limit is None or len(out) < limit):
        at = int(events[i]) + window
        out.append(at)
        i = int(np.searchsorted(events, at + window, side="right"))
    return np.asarray(out, dtype=np.int64)


def _fills(points: np.ndarray, lo: int, hi: int, count: int) -> int:
    """Keyframes besides ``points`` that the gap and end bounds need at ``count`` keyframes."""
    spacing = (hi - lo + 1) / count
    gap = max(1, int(np.floor(MAX_GAP_SPACINGS * spacing)))
    end = int(np.floor(MAX_END_SPACINGS * spacing))
    if points.size == 0:
        return 0
    head = max(0, int(points[0]) - lo - end)
    tail = max(0, hi - end - int(points[-1]))
    inner = np.maximum(np.ceil(np.diff(points) / gap).astype(np.int64) - 1, 0)
    return int(-(-head // gap) + -(-tail // gap) + inner.sum())


def logical_count(events: np.ndarray, active: np.ndarray, fps: float, cap: int) -> int:
    """The adaptive count of ``logical`` (module docstring): moments plus fills, bounded."""
    lo, hi = int(active[0]), int(active[-1])
    window = max(0, int(round(EVENT_WINDOW_S * fps)))
    n_events = int(np.asarray(events).size)
    # as many as fit MIN_SEPARATION_S apart (a count asked for may relax that; the adaptive one does not)
    cap = min(cap, active.size, 1 + (hi - lo) // max(1, int(np.ceil(MIN_SEPARATION_S * fps))))
    points = np.clip(moment_frames(events, window, limit=cap + 1), lo, hi)
    count = cap
    for k in range(max(1, points.size), cap + 1):
        if points.size + _fills(points, lo, hi, k) <= k:
            count = k
            break
    count = max(count, min(MIN_COUNT, cap))
    if n_events <= READING_EVENTS:
        count = min(count, int(np.floor(READING_FACTOR * n_events + 1)))
    return max(1, min(count, cap))

