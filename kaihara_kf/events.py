"""Motion events detectable from the data, used to score keyframe selections.

These are the moments the paper calls meaningful: a foot or hand touching down
on or lifting off the floor, the apex of a flight phase (nothing touching),
the deepest point of a crouch, and a foot passing the other leg or a hand
passing the body plane. Detection is vectorised and uses hysteresis so sensor
noise near a threshold does not produce a burst of events.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import FeatureMatrix, Poses

__all__ = ["Event", "detect_events", "score_frames"]

CONTACT_ON_M = 0.05  # lowest of foot/toes end point below this: touching
CONTACT_OFF_M = 0.08  # ... above this: lifted
HAND_ON_M = 0.10
HAND_OFF_M = 0.14
PASS_M = 0.03  # a front/back feature must cross ±this to count as passing
CROUCH_DROP_M = 0.12  # root this far below its median height: crouching
MIN_PHASE_S = 0.05


@dataclass(frozen=True)
class Event:
    frame: int
    kind: str  # 'touchdown', 'liftoff', 'apex', 'crouch', 'pass'
    what: str  # e.g. 'lfoot', 'rhand', 'body'


def _hysteresis(signal: np.ndarray, low: float, high: float, start_below: bool | None = None) -> np.ndarray:
    """Boolean state 'below' that switches on under ``low`` and off above ``high``."""
    n = signal.size
    decided = (signal < low) | (signal > high)
    state_at = np.where(signal < low, 1, 0)
    idx = np.where(decided, np.arange(n), -1)
    last = np.maximum.accumulate(idx)  # index of the last decisive sample
    first_state = signal[0] < (low + high) / 2 if start_below is None else start_below
    out = np.where(last >= 0, state_at[np.maximum(last, 0)] == 1, first_state)
    return out


def _debounce(state: np.ndarray, min_len: int) -> np.ndarray:
    """Remove runs shorter than ``min_len`` frames (merge them into neighbours)."""
    if min_len <= 1 or state.size == 0:
        return state
    state = state.copy()
    change = np.flatnonzero(np.diff(state.astype(np.int8))) + 1
    bounds = np.concatenate(([0], change, [state.size]))
    for a, b in zip(bounds[:-1], bounds[1:]):  # runs, not frames: a handful per clip
        if b - a < min_len and a > 0 and b < state.size:
            state[a:b] = state[a - 1]
    return state


def _transitions(state: np.ndarray):
    d = np.diff(state.astype(np.int8))
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1) + 1


def _runs(state: np.ndarray):
    """``(start, stop)`` of every run of True, including runs touching either end."""
    starts, ends = _transitions(state)
    if state.size and state[0]:
        starts = np.concatenate(([0], starts))
    if state.size and state[-1]:
        ends = np.concatenate((ends, [state.size]))
    return list(zip(starts.tolist(), ends.tolist()))


def detect_events(poses: Poses, features: FeatureMatrix) -> list[Event]:
    """All events of a clip, sorted by frame."""
    fps = poses.fps
    min_len = max(1, int(round(MIN_PHASE_S * fps)))
    ground = features.ground
    events: list[Event] = []
    contact_any = np.zeros(poses.n_frames, dtype=bool)
    limbs = {
        "lfoot": (("lfoot", "ltoes"), CONTACT_ON_M, CONTACT_OFF_M),
        "rfoot": (("rfoot", "rtoes"), CONTACT_ON_M, CONTACT_OFF_M),
        "lhand": (("lhand",), HAND_ON_M, HAND_OFF_M),
        "rhand": (("rhand",), HAND_ON_M, HAND_OFF_M),
    }
    for what, (points, on, off) in limbs.items():
        height = np.min([poses.point(p)[:, 1] for p in points], axis=0) - ground
        touching = _debounce(_hysteresis(height, on, off), min_len)
        contact_any |= touching
        down, up = _transitions(touching)
        events += [Event(int(f), "touchdown", what) for f in down]
        events += [Event(int(f), "liftoff", what) for f in up]

    root_y = poses.point("root")[:, 1]
    flight = _debounce(~contact_any, min_len)
    for a, b in _runs(flight):
        if b - a >= min_len and a > 0 and b < flight.size:
            events.append(Event(int(a + np.argmax(root_y[a:b])), "apex", "body"))

    low = root_y < np.median(root_y) - CROUCH_DROP_M
    for a, b in _runs(_debounce(low, min_len)):
        events.append(Event(int(a + np.argmin(root_y[a:b])), "crouch", "body"))

    for name, what in (("ltoes_front_of_rleg", "lfoot"), ("rtoes_front_of_lleg", "rfoot"),
                       ("lhand_front_of_body", "lhand"), ("rhand_front_of_body", "rhand")):
        signal = features.column(name)
        behind = _debounce(_hysteresis(signal, -PASS_M, PASS_M), min_len)
        down, up = _transitions(behind)
        events += [Event(int(f), "pass", what) for f in np.concatenate((down, up))]
    return sorted(events, key=lambda e: (e.frame, e.kind, e.what))


def score_frames(events: list[Event], frames, tolerance: int) -> dict:
    """How well ``frames`` cover ``events``: hit rate within ``tolerance`` frames and mean distance."""
    frames = np.asarray(sorted(int(f) for f in frames))
    if not events or frames.size == 0:
        return {"events": len(events), "hits": 0, "hit_rate": float("nan"), "mean_distance": float("nan")}
    at = np.array([e.frame for e in events])
    pos = np.searchsorted(frames, at)
    left = frames[np.clip(pos - 1, 0, frames.size - 1)]
    right = frames[np.clip(pos, 0, frames.size - 1)]
    dist = np.minimum(np.abs(at - left), np.abs(at - right))
    hits = int(np.sum(dist <= tolerance))
    return {"events": len(events), "hits": hits, "hit_rate": hits / len(events), "mean_distance": float(dist.mean())}
