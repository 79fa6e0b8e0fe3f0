"""``logical`` (the default): every meaning change shown, then the clip covered.

The events (:mod:`kaihara_kf.events`: touch-down and lift-off of feet and hands, flight
apex, the deepest crouch around a flight and the moment the hips start to drop, hands and
toes passing the body or the other leg, a hand raised above or lowered below the chest)
come first; the keyframes left over minimise the error of interpolating the clip.

One dynamic programme over keyframe sets (:mod:`.programme`) minimises

    squared interpolation error of the root-relative point positions (every frame)
    − HIT_REWARD per event with a keyframe within ±EVENT_WINDOW_S
    + DISTANCE_COST × (that keyframe's distance / the window) per such event

in units of evenly spaced frames' squared error per keyframe. Each event counts once:
its reward is carried by the span (or the clip's head or tail) it falls in, from the
nearer of the span's two keyframes. With a reward that large, hitting one more event is
worth more than any keyframe's share of the error, so the events are shown as far as the
count allows; when there are more events than keyframes can reach, the programme shows
the ones whose keyframes also save the most error. Within an event's window the keyframe
moves to where it saves the most error, held near the event by the distance cost.
Hard constraints: no two keyframes closer than :data:`MIN_SEPARATION_S` (relaxed only
when the count asked for cannot fit), the gap and end bounds of :mod:`.count`.

Candidates: a grid of :data:`GRID_PER_SPACING` per even spacing, and every event's window
in steps of a sixth of it; on long clips at most :data:`EVENT_CANDIDATES_PER_SPACING` per
even spacing of the latter (those with most events within reach), so time and memory stay
linear in frames. Adaptive count: :func:`.count.logical_count`. Ranking: the keyframes that
show an event first (:mod:`.ranking`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..events import Event, body_events, detect_feature_events, event_frames
from ..model import Selection
from .common import prepare, programme_warning, selection_of
from .count import EVENT_WINDOW_S, MAX_END_SPACINGS, MAX_GAP_SPACINGS, logical_count
from .cover import CHECK_FRAMES
from .interpolation import PrefixSums, centred_sums, mean_point_error, sse_of
from .programme import (GRID_PER_SPACING, MAX_PROGRAMME_COUNT, MIN_SEPARATION_S, band_table, banded_dp,
                        min_separation)
from .ranking import event_tiers
from .spacing import uniform_active

__all__ = ["HIT_REWARD", "DISTANCE_COST", "MIN_SEPARATION_S", "EVENT_CANDIDATES_PER_SPACING",
           "logical_keyframes", "select"]

#: Reward per event shown, in evenly spaced frames' squared error per keyframe.
HIT_REWARD = 4.0
#: Cost per shown event of its keyframe's distance, × distance / window, same units.
DISTANCE_COST = 0.25
#: The keyframes' mean point error may be at most this × that of evenly spaced frames (None: no bound);
#: the reward is halved until it is (:data:`_REWARD_LADDER`), evenly spaced frames if nothing is.
ERROR_BOUND: float | None = 1.0
_REWARD_LADDER = (1.0, 0.5, 0.25, 0.125, 0.0625, 0.0)
#: Event-window candidates per even spacing at most (long clips with many events).
EVENT_CANDIDATES_PER_SPACING = 32
# Candidate offsets within an event's window: this many steps on each side.
_OFFSET_STEPS = 6


def logical_keyframes(positions: np.ndarray, count: int, events: Sequence[Event] | np.ndarray, *, fps: float = 120.0,
                      ignore: np.ndarray | None = None) -> np.ndarray:
    """``count`` keyframes by the ``logical`` programme (module docstring).

    Parameters
    ----------
    positions : (F, P, 3) float64 metres (root-relative points) or (F, D) float64
    count : int
    events : sequence of :class:`kaihara_kf.events.Event` or (E,) int
        The frames to show.
    fps : float
    ignore : (F,) bool, optional
        Frames never chosen and not counted in the error (their events are dropped).

    Returns
    -------
    (K,) int64, sorted.
    """
    x3 = np.asarray(positions, dtype=np.float64)
    x3 = x3 if x3.ndim == 3 else x3[:, :, None]
    weight = np.ones(x3.shape[0]) if ignore is None else (~np.asarray(ignore, dtype=bool)).astype(np.float64)
    active = np.flatnonzero(weight > 0)
    frames = event_frames(events)
    frames = frames[_usable(frames, weight)]
    return _logical(x3, int(count), frames, float(fps), weight, active, centred_sums(x3, active, weight))


def _usable(frames: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Mask of the event frames inside the clip and not ignored."""
    inside = (frames >= 0) & (frames < weight.size)
    inside[inside] = weight[frames[inside]] > 0
    return inside


class _EventSums:
    """Counts and sums of the sorted event frames over closed ranges, by prefix sums."""

    def __init__(self, events: np.ndarray):
        self.ev = events
        self.cum = np.concatenate(([0], np.cumsum(events, dtype=np.int64)))

    def between(self, lo, hi):
        """(count, Σ frame) of the events in [lo, hi] (empty when hi < lo)."""
        i0 = np.searchsorted(self.ev, lo, side="left")
        i1 = np.maximum(np.searchsorted(self.ev, hi, side="right"), i0)
        return (i1 - i0).astype(np.float64), (self.cum[i1] - self.cum[i0]).astype(np.float64)


def _span_events(es: _EventSums, a, b, window: int):
    """(count, Σ distance / (window + 1)) of the events in [a, b) shown by a keyframe at a or
    b, each from the nearer one."""
    left_end = np.minimum(a + window, a + (b - a) // 2)
    n1, s1 = es.between(a, left_end)
    n2, s2 = es.between(np.maximum(b - window, left_end + 1), b - 1)
    return n1 + n2, ((s1 - n1 * a) + (n2 * b - s2)) / (window + 1)


def _candidates(events: np.ndarray, lo: int, hi: int, spacing: float, count: int, window: int,
                weight: np.ndarray) -> np.ndarray:
    grid = np.concatenate(([lo, hi], np.arange(lo, hi + 1, max(1, int(spacing / GRID_PER_SPACING)))))
    parts = [grid]
    if events.size:
        step = max(1, window // _OFFSET_STEPS)
        reach = (window // step) * step
        near = np.unique(np.clip(events[:, None] + np.arange(-reach, reach + 1, step)[None, :], lo, hi))
        budget = EVENT_CANDIDATES_PER_SPACING * count
        if near.size > budget:  # long clips: keep the frames with most events within reach, nearest first
            density = np.searchsorted(events, near + window, side="right") - np.searchsorted(events, near - window)
            pos = np.clip(np.searchsorted(events, near), 1, events.size - 1) if events.size > 1 else None
            gap = (np.abs(near - events[0]) if pos is None
                   else np.minimum(np.abs(near - events[pos - 1]), np.abs(near - events[pos])))
            near = np.sort(near[np.lexsort((gap, -density))[:budget]])
        parts.append(near)
    c = np.unique(np.concatenate(parts))
    return c[weight[c] > 0]


def _logical(x3, count: int, events, fps: float, weight, active, sums: PrefixSums) -> np.ndarray:
    count = min(count, active.size)
    evenly = uniform_active(active, count)
    if active.size <= count:
        return active.astype(np.int64)
    if count > MAX_PROGRAMME_COUNT:
        return evenly
    lo, hi = int(active[0]), int(active[-1])
    spacing = (hi - lo + 1) / count
    window = max(0, int(round(EVENT_WINDOW_S * fps)))
    min_gap = min_separation(fps, lo, hi, count)
    end = int(np.floor(MAX_END_SPACINGS * spacing))
    c = _candidates(events, lo, hi, spacing, count, window, weight)
    sums.need(np.concatenate([c, c + 1, evenly, evenly + 1, [x3.shape[0]]]))  # one pass over x for all spans
    scale = max(sse_of(sums, evenly), 1e-300)
    table, prev, valid = band_table(sums, c, int(np.floor(MAX_GAP_SPACINGS * spacing)), scale, min_gap)
    head, tail = sums.held(c)
    head, tail = head / scale, tail / scale
    es = _EventSums(events)
    span_n, span_d = _span_events(es, c[prev], np.broadcast_to(c[:, None], prev.shape), window)
    head_n, head_s = es.between(c - window, c - 1)  # shown by the first keyframe, before it
    tail_n, tail_s = es.between(c, c + window)  # shown by the last keyframe, from it on
    head_d, tail_d = (head_n * c - head_s) / (window + 1), (tail_s - tail_n * c) / (window + 1)
    first_ok, last_ok = c <= lo + end, c >= hi - end
    step = -(-x3.shape[0] // CHECK_FRAMES)  # the checks look at every frame up to CHECK_FRAMES
    bound = None if ERROR_BOUND is None else ERROR_BOUND * mean_point_error(x3, evenly, weight, step)

    def programme(step: float):
        hit, dist = step * HIT_REWARD / count, step * DISTANCE_COST / count
        idx = banded_dp(np.where(valid, table - (hit * span_n - dist * span_d), np.inf), prev, valid,
                        head - (hit * head_n - dist * head_d), tail - (hit * tail_n - dist * tail_d),
                        first_ok, last_ok, count)
        return None if idx is None else c[idx].astype(np.int64)

    ladder = _REWARD_LADDER if events.size else (0.0,)
    keys = programme(ladder[0])
    if keys is None or bound is None or mean_point_error(x3, keys, weight, step) <= bound:
        return evenly if keys is None else keys
    # The full reward costs too much error: the largest rung within the bound, by bisection
    # (the error falls as the reward does, nearly always), evenly spaced frames if none is.
    best, lo_i, hi_i = evenly, 0, len(ladder)  # ladder[lo_i] fails; ladder[hi_i:] untried
    while hi_i - lo_i > 1:
        mid = (lo_i + hi_i) // 2
        keys = programme(ladder[mid])
        if keys is not None and mean_point_error(x3, keys, weight, step) <= bound:
            best, hi_i = keys, mid
        else:
            lo_i = mid
    return best


def _events_of(req):
    """(frames (E,) int64, body (E,) bool) of the events to show: given, else the features'."""
    if req.events is not None:
        frames, body = req.events, req.body
    elif req.values.shape[1] == 17:  # the features alone: contact, passing, raise and lower
        found = detect_feature_events(req.values, req.fps)
        frames, body = event_frames(found), body_events(found)
    else:
        frames, body = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    keep = _usable(frames, req.weight)
    return frames[keep], body[keep]


def select(req) -> Selection:
    """Events first, then coverage (module docstring)."""
    prep = prepare(req)
    active = req.active
    events, body = _events_of(req)
    warnings = prep.warnings
    if req.count is None:
        if prep.still:
            k = 1
        else:
            k = logical_count(events, active, req.fps, req.cap)
            if events.size == 0:
                warnings += ("no motion events (contact, flight, crouch, passing, hand above or below the chest): "
                             f"{k} keyframe{'s' * (k != 1)}; ask for a count to see more",)
    else:
        k = min(req.count, active.size)
    if k > MAX_PROGRAMME_COUNT:
        warnings += (programme_warning("logical", k, MAX_PROGRAMME_COUNT),)
    keys = _logical(prep.signal, k, events, req.fps, req.weight, active, prep.sums)
    tiers = event_tiers(keys, events, body, int(round(EVENT_WINDOW_S * req.fps)))
    return selection_of(req, prep, keys, warnings, tiers)
