"""Motion events: the moments where the meaning of the pose changes, and its extremes.

The paper's two principles (SPEC sections 3 and 4): a keyframe where a logical
feature changes its truth value, and one at each extreme of the motion. Detected here
from the positions and features, every kind by one stated rule:

=============  ================================================================
kind           rule
=============  ================================================================
touchdown      a foot or hand starts / stops touching the floor: the one contact
liftoff        rule of :mod:`kaihara_kf.content.contact` (the local floor under the
               feet; a foot within ``foot_on_m`` of it and slower than
               ``foot_slow_m_s``, off above ``foot_off_m`` or faster than
               ``foot_fast_m_s``; a hand within ``hand_on_m``, off above
               ``hand_off_m``)
apex           the highest point of the hips in a flight phase: nothing touches
               the floor, between two contacts, and the pelvis falls freely
               (``flight_low_g`` to ``flight_high_g``), the same flights the
               content tags count
crouch         the lowest point of the hips before a take-off and after a landing
               (searched back to the previous landing, forward to the next
               take-off, at most ``crouch_window_s``), and of every phase with the
               hips ``crouch_drop_m`` below their median height; at least
               ``dip_m`` below the hips' height where the dip began
crouch_start   the moment the hips start to drop into such a crouch: the last
               frame before its lowest point at which the hips are still within
               ``onset_fraction`` of the dip's depth from its top (none when the
               dip starts at a landing: that moment is the touchdown)
pass           a hand crosses the body plane, toes cross the other leg's plane
               (front/back features cross ±``pass_m``, hysteresis)
raise, lower   a hand goes above / below the chest plane (±``pass_m``)
=============  ================================================================

Every state (touching, in front, above) is a hysteresis between two thresholds and
must last ``min_phase_s`` to count: sensor noise near a threshold makes no burst of
events. The thresholds are physical quantities stated a priori (a foot sole's height, a
few centimetres of clearance, a foot slower than a walk, free fall within ±50 %); they
were not tuned to the keyframes any selection chooses (:class:`Thresholds`; the contact
and flight constants default to :data:`kaihara_kf.content.contact.CONTACT_RULE`, which
the content tags read too). Everything is vectorised over frames (runs and windows are
reduced with ``ufunc.reduceat``, not looped over).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Mapping

import numpy as np

from .content.contact import CONTACT_RULE, LIMBS, ContactRule, debounce, detect_support, hysteresis, true_runs
from .features import FEATURE_NAMES
from .model import FeatureMatrix, Poses

__all__ = ["Event", "Thresholds", "KINDS", "GROUPS", "BODY_KINDS", "DEFAULT_THRESHOLDS", "detect_events",
           "detect_feature_events", "event_frames", "body_events", "score_frames"]

#: Every kind of event, in the order of the module docstring's table.
KINDS: tuple[str, ...] = ("touchdown", "liftoff", "apex", "crouch", "crouch_start", "pass", "raise", "lower")
#: Kinds grouped as the benchmarks report them.
GROUPS: Mapping[str, tuple[str, ...]] = {
    "contact": ("touchdown", "liftoff"),
    "apex": ("apex",),
    "crouch": ("crouch", "crouch_start"),
    "pass": ("pass",),
    "chest": ("raise", "lower"),
}

#: Events of the whole body's support and height (the paper's take-off, landing, apex and
#: crouch), as against a limb's relation to the body (passing, raise, lower).
BODY_KINDS: tuple[str, ...] = GROUPS["contact"] + GROUPS["apex"] + GROUPS["crouch"]


@dataclass(frozen=True)
class Event:
    frame: int
    kind: str  # one of KINDS
    what: str  # 'lfoot', 'rfoot', 'lhand', 'rhand' or 'body'


@dataclass(frozen=True)
class Thresholds:
    """The detector's constants (metres, m/s, seconds, g); see the module docstring for their use.

    The contact and flight constants default to the shared rule's
    (:data:`kaihara_kf.content.contact.CONTACT_RULE`); :attr:`contact` hands them to it.
    """

    foot_on_m: float = CONTACT_RULE.foot_on_m
    foot_off_m: float = CONTACT_RULE.foot_off_m
    foot_slow_m_s: float = CONTACT_RULE.foot_slow_m_s
    foot_fast_m_s: float = CONTACT_RULE.foot_fast_m_s
    hand_on_m: float = CONTACT_RULE.hand_on_m
    hand_off_m: float = CONTACT_RULE.hand_off_m
    pass_m: float = 0.03
    min_phase_s: float = CONTACT_RULE.min_phase_s
    flight_low_g: float = CONTACT_RULE.flight_low_g
    flight_high_g: float = CONTACT_RULE.flight_high_g
    crouch_drop_m: float = 0.12
    dip_m: float = 0.03
    onset_fraction: float = 0.1
    crouch_window_s: float = 1.5
    #: Features only (:func:`detect_feature_events`): height above one floor is all there is,
    #: and a low swing foot is told from a planted one by a tighter band alone.
    height_only_foot_on_m: float = 0.05
    height_only_foot_off_m: float = 0.08

    @property
    def contact(self) -> ContactRule:
        """The contact and flight constants, as :mod:`kaihara_kf.content.contact` takes them."""
        return ContactRule(**{f.name: getattr(self, f.name) for f in fields(ContactRule)})


DEFAULT_THRESHOLDS = Thresholds()

# (feature, limb, kind when it goes positive, kind when it goes negative)
_SIGNED = (("ltoes_front_of_rleg", "lfoot", "pass", "pass"), ("rtoes_front_of_lleg", "rfoot", "pass", "pass"),
           ("lhand_front_of_body", "lhand", "pass", "pass"), ("rhand_front_of_body", "rhand", "pass", "pass"),
           ("lhand_above_chest", "lhand", "raise", "lower"), ("rhand_above_chest", "rhand", "raise", "lower"))


# --- states (the shared rule's helpers, under the names this module's tests know) --

_hysteresis = hysteresis
_debounce = debounce


def _transitions(state: np.ndarray):
    d = np.diff(state.astype(np.int8))
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1) + 1


# --- windows ---------------------------------------------------------------------


def _window_arg(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, largest: bool) -> np.ndarray:
    """Frame of the largest (or smallest) ``x`` in each window ``[lo, hi)`` (non-empty, any overlap).

    First such frame on ties. One ``reduceat`` per call: windows are sorted by start and
    reduced over the concatenation of their frames.
    """
    if lo.size == 0:
        return np.zeros(0, dtype=np.int64)
    lengths = hi - lo
    offsets = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    frames = np.repeat(lo - offsets, lengths) + np.arange(int(lengths.sum()))
    vals = x[frames] if largest else -x[frames]
    best = np.maximum.reduceat(vals, offsets)
    at = np.flatnonzero(vals == np.repeat(best, lengths))
    return frames[at[np.searchsorted(at, offsets)]]


def _last_at_least(x: np.ndarray, lo: np.ndarray, hi: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Last frame ``t`` in each window ``[lo, hi)`` with ``x[t] >= level`` (lo when none)."""
    if lo.size == 0:
        return np.zeros(0, dtype=np.int64)
    lengths = hi - lo
    offsets = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    frames = np.repeat(lo - offsets, lengths) + np.arange(int(lengths.sum()))
    ok = x[frames] >= np.repeat(level, lengths)
    found = np.maximum.reduceat(np.where(ok, frames, -1), offsets)
    return np.where(found >= 0, found, lo)


# --- detection -------------------------------------------------------------------


def _crouch_events(root: np.ndarray, flights: np.ndarray, th: Thresholds, fps: float, min_len: int):
    """Crouch and crouch-start frames: around each flight (``(R, 2)``, between two contacts)
    and in every low phase of the hips."""
    n = root.size
    reach = max(min_len, int(round(th.crouch_window_s * fps)))
    take_off, landing = flights[:, 0], flights[:, 1]  # flight is [take_off, landing)
    prev_landing = np.concatenate(([0], landing))[:landing.size]
    next_take_off = np.concatenate((take_off[1:], [n]))
    # Before each take-off (back to the previous landing), after each landing (to the next take-off).
    pre_lo = np.maximum(prev_landing, take_off - reach)
    pre_low = _window_arg(root, pre_lo, take_off + 1, largest=False)
    post_hi = np.minimum(next_take_off, landing + reach)
    post_low = _window_arg(root, landing, np.maximum(post_hi, landing + 1), largest=False)
    # Low phases of the hips with no flight about them (a squat, a bend down).
    low_lo, low_hi = true_runs(_debounce(root < np.median(root) - th.crouch_drop_m, min_len))
    deep = _window_arg(root, low_lo, low_hi, largest=False)
    prev_low_end = np.concatenate(([0], low_hi))[:low_hi.size]
    # A dip after a landing starts at the landing at the earliest (falling from the apex is no crouch).
    last_landing = np.concatenate(([0], landing))[np.searchsorted(landing, deep, side="right")]
    # The dip's top: the highest hips between the window's start and the lowest point.
    lows = np.concatenate((pre_low, deep))
    lo = np.concatenate((pre_lo, np.maximum.reduce([prev_low_end, deep - reach, last_landing])))
    top = _window_arg(root, lo, lows + 1, largest=True)
    depth = root[top] - root[lows]
    onset = _last_at_least(root, lo, lows + 1, root[top] - th.onset_fraction * depth)
    # A dip must be dip_m deep to count; its onset must come a phase after the window's start
    # (else the hips were already falling when the window began, e.g. since a landing).
    crouch = np.concatenate((lows[depth >= th.dip_m], post_low[root[landing] - root[post_low] >= th.dip_m]))
    start = onset[(depth >= th.dip_m) & (onset - lo >= min_len) & (lows - onset >= min_len)]
    return _merge_close(crouch, min_len), _merge_close(start, min_len)


def _merge_close(frames: np.ndarray, min_len: int) -> np.ndarray:
    """Sorted unique frames, each within ``min_len`` of the one before dropped (the same
    crouch found from both sides of a stance)."""
    frames = np.unique(frames)
    return frames[np.concatenate(([True], np.diff(frames) >= min_len))] if frames.size > 1 else frames


def _signed_events(signed: Mapping[str, np.ndarray], th: Thresholds, min_len: int):
    found = []
    for name, what, up_kind, down_kind in _SIGNED:
        if name not in signed:
            continue
        behind = _debounce(_hysteresis(signed[name], -th.pass_m, th.pass_m), min_len)
        to_behind, to_front = _transitions(behind)
        found += [(to_front, up_kind, what), (to_behind, down_kind, what)]
    return found


def _events(fps: float, n: int, contact: Mapping[str, np.ndarray], signed, root, flights,
            th: Thresholds) -> list[Event]:
    """Events from per-limb contact states ``{limb: (F,) bool}``, the signed features, the
    hips' height (None: no apex or crouch) and the flight phases ``(R, 2)``."""
    min_len = max(1, int(round(th.min_phase_s * fps)))
    found = []
    for what, touching in contact.items():
        down, up = _transitions(touching)
        found += [(down, "touchdown", what), (up, "liftoff", what)]
    found += _signed_events(signed, th, min_len)
    if root is not None and n:
        found.append((_window_arg(root, flights[:, 0], flights[:, 1], largest=True), "apex", "body"))
        crouch, start = _crouch_events(root, flights, th, fps, min_len)
        found += [(crouch, "crouch", "body"), (start, "crouch_start", "body")]
    events = [Event(int(f), kind, what) for frames, kind, what in found for f in frames]
    return sorted(events, key=lambda e: (e.frame, KINDS.index(e.kind), e.what))


def detect_events(poses: Poses, features: FeatureMatrix, thresholds: Thresholds = DEFAULT_THRESHOLDS) -> list[Event]:
    """All events of a clip, sorted by frame (see the module docstring for each kind).

    Contact and flight are :func:`kaihara_kf.content.contact.detect_support` with
    ``thresholds.contact``: the same touches and flights the content tags count.

    Parameters
    ----------
    poses : Poses
        ``positions`` (F, P, 3) metres, +y up.
    features : FeatureMatrix
        ``values`` (F, 17) of the same poses (passing, raise and lower).
    thresholds : Thresholds
    """
    support = detect_support(poses, thresholds.contact)
    contact = {what: support.contact[:, i] for i, what in enumerate(LIMBS)}
    signed = {name: features.column(name) for name, *_ in _SIGNED if name in features.names}
    return _events(poses.fps, poses.n_frames, contact, signed, poses.point("root")[:, 1], support.flights,
                   thresholds)


def detect_feature_events(values: np.ndarray, fps: float, names=None,
                          thresholds: Thresholds = DEFAULT_THRESHOLDS) -> list[Event]:
    """The events the feature curves alone show: contact, passing, raise and lower.

    For callers that have the (F, 17) features but not the poses: contact is read from the
    height features alone (foot, not toes; above the features' one floor; no speed, so a
    foot's band is the tighter ``height_only_foot_on_m`` / ``height_only_foot_off_m``, a
    hand's ``hand_on_m`` / ``hand_off_m``) through the same hysteresis and minimum phase;
    without the hips' height there is no flight, apex or crouch. ``names`` default
    :data:`kaihara_kf.features.FEATURE_NAMES`; columns it does not name are ignored.
    """
    if names is None:
        names = FEATURE_NAMES
    values = np.asarray(values, dtype=np.float64)
    names = tuple(names)
    if values.ndim != 2 or values.shape[1] != len(names):
        return []
    th = thresholds
    min_len = max(1, int(round(th.min_phase_s * fps)))
    col = {name: values[:, i] for i, name in enumerate(names)}
    contact = {}
    for what in LIMBS:
        if f"{what}_height" in col:
            on, off = ((th.height_only_foot_on_m, th.height_only_foot_off_m) if what.endswith("foot")
                       else (th.hand_on_m, th.hand_off_m))
            contact[what] = debounce(hysteresis(col[f"{what}_height"], on, off), min_len)
    signed = {name: col[name] for name, *_ in _SIGNED if name in col}
    return _events(fps, values.shape[0], contact, signed, None, None, th)


def _table(events):
    if isinstance(events, np.ndarray) or not len(events) or not isinstance(next(iter(events)), Event):
        frames = np.asarray(events, dtype=np.int64).reshape(-1)
        body = np.ones(frames.size, dtype=bool)
    else:
        frames = np.array([e.frame for e in events], dtype=np.int64)
        body = np.array([e.kind in BODY_KINDS for e in events], dtype=bool)
    order = np.argsort(frames, kind="stable")
    return frames[order], body[order]


def event_frames(events) -> np.ndarray:
    """(E,) int64 frames of a sequence of :class:`Event` (or of frame numbers), sorted."""
    return _table(events)[0]


def body_events(events) -> np.ndarray:
    """(E,) bool in :func:`event_frames` order: events of a :data:`BODY_KINDS` kind (plain
    frame numbers count as such)."""
    return _table(events)[1]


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
