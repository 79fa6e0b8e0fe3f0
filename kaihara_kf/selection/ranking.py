"""Keyframes most important first (``Selection.pick_order``): what a gallery card (the first
six) and a strip capped at 24 show.

The methods that choose their keyframes together have no order of picking, so they are
ranked by what they reconstruct: keyframes are dropped one at a time, always the one whose
loss adds the least interpolation error, and the last ones standing come first. A prefix of
the order therefore still covers the clip. With ``tiers`` (``logical``: 0 for keyframes that
show an event of the whole body's support or height — touch-down, lift-off, apex, crouch —
1 for those that show another event, 2 for the rest) a keyframe is dropped only once no
keyframe of a higher tier is left: the order leads with the motion's events, and a card
shows them before any keyframe spent on coverage.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..events import Event, body_events, event_frames
from .count import EVENT_WINDOW_S
from .interpolation import PrefixSums, centred_sums

__all__ = ["MAX_RANKED_KEYFRAMES", "importance_order", "ranked", "near_events", "event_tiers"]

#: Above this many keyframes the order is the time order (each drop is O(1) span errors,
#: the search for the cheapest O(K)).
MAX_RANKED_KEYFRAMES = 1000


def near_events(keys: np.ndarray, events: np.ndarray, window: int) -> np.ndarray:
    """(K,) bool: keyframes with an event within ±``window`` frames."""
    keys = np.asarray(keys, dtype=np.int64)
    events = np.sort(np.asarray(events, dtype=np.int64))
    if events.size == 0:
        return np.zeros(keys.size, dtype=bool)
    return np.searchsorted(events, keys + window, side="right") > np.searchsorted(events, keys - window, side="left")


def event_tiers(keys: np.ndarray, events: np.ndarray, body: np.ndarray | None, window: int) -> np.ndarray:
    """(K,) int64 tiers of :func:`ranked` (module docstring); ``body`` (E,) bool, None: all."""
    body_frames = events if body is None else events[body]
    tiers = np.full(np.asarray(keys).size, 2, dtype=np.int64)
    tiers[near_events(keys, events, window)] = 1
    tiers[near_events(keys, body_frames, window)] = 0
    return tiers


def importance_order(positions: np.ndarray, keyframes: np.ndarray, *,
                     events: Sequence[Event] | np.ndarray | None = None, fps: float = 120.0,
                     ignore: np.ndarray | None = None) -> np.ndarray:
    """Keyframes most important first (module docstring).

    Parameters
    ----------
    positions : (F, P, 3) float64 metres, or (F, D)
        What the keyframes reconstruct (root-relative points).
    keyframes : (K,) int
    events : sequence of :class:`kaihara_kf.events.Event` or (E,) int, optional
        Keyframes within ±``EVENT_WINDOW_S`` of one come first, those of a whole-body
        event (``events.BODY_KINDS``; plain frames count as such) before the others.
    fps : float
    ignore : (F,) bool, optional
        Frames left out of the error.

    Returns
    -------
    (K,) int64, a permutation of the sorted unique keyframes (time order when
    K > :data:`MAX_RANKED_KEYFRAMES`).
    """
    x3 = np.asarray(positions, dtype=np.float64)
    x3 = x3 if x3.ndim == 3 else x3[:, :, None]
    weight = np.ones(x3.shape[0]) if ignore is None else (~np.asarray(ignore, dtype=bool)).astype(np.float64)
    active = np.flatnonzero(weight > 0)
    keys = np.unique(np.asarray(keyframes, dtype=np.int64))
    tiers = None
    if events is not None:
        tiers = event_tiers(keys, event_frames(events), body_events(events), int(round(EVENT_WINDOW_S * fps)))
    return ranked(centred_sums(x3, active if active.size else np.arange(x3.shape[0]), weight), keys, tiers)


def ranked(sums: PrefixSums, keys: np.ndarray, tiers: np.ndarray | None = None) -> np.ndarray:
    """:func:`importance_order` on prefix sums; ``keys`` sorted unique (K,), ``tiers`` (K,) int."""
    keys = np.asarray(keys, dtype=np.int64)
    k = keys.size
    if k <= 1 or k > MAX_RANKED_KEYFRAMES:
        return keys.copy()
    tiers = np.zeros(k, dtype=np.int64) if tiers is None else np.asarray(tiers, dtype=np.int64)
    head, tail = sums.held(keys)
    right = np.append(sums.span(keys[:-1], keys[1:]), 0.0)  # span from each keyframe to the next alive
    merged = np.full(k, np.nan)  # span from the previous alive to the next alive, around each
    if k > 2:
        merged[1:-1] = sums.span(keys[:-2], keys[2:])
    prev, nxt = np.arange(-1, k - 1), np.arange(1, k + 1)  # alive neighbours (-1 / k: none)

    def loss(i: int) -> float:
        p, q = prev[i], nxt[i]
        if p < 0 and q >= k:  # the last one standing
            return np.inf
        if p < 0:
            return float(head[q] - head[i] - right[i])
        if q >= k:
            return float(tail[p] - tail[i] - right[p])
        return float(merged[i] - right[p] - right[i])

    cost = np.array([loss(i) for i in range(k)])
    alive = np.ones(k, dtype=bool)
    left = np.bincount(tiers, minlength=int(tiers.max()) + 1)  # alive keyframes per tier
    dropped = []
    for _ in range(k - 1):
        pool = alive & (tiers == np.flatnonzero(left)[-1])  # the lowest tier left goes first
        i = int(np.flatnonzero(pool)[np.argmin(cost[pool])])
        dropped.append(i)
        alive[i] = False
        left[tiers[i]] -= 1
        p, q = prev[i], nxt[i]
        if p >= 0:
            right[p] = merged[i] if q < k else 0.0
            nxt[p] = q
        if q < k:
            prev[q] = p
        inner = np.array([j for j in (p, q) if 0 <= j < k and prev[j] >= 0 and nxt[j] < k], dtype=np.int64)
        if inner.size:
            merged[inner] = sums.span(keys[prev[inner]], keys[nxt[inner]])
        for j in (p, q):
            if 0 <= j < k:
                cost[j] = loss(j)
    order = np.flatnonzero(alive).tolist() + dropped[::-1]
    return keys[np.array(order, dtype=np.int64)]
