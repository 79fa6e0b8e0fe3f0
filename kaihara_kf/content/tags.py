"""Content tags of a clip: what the body does, from what the pipeline already computed.

Every tag and every number that decides it is in this module: :data:`THRESHOLDS`
(the numbers, with units in their names) and :data:`TAGS` (each tag's definition,
written from those numbers; the README's table is this table, and a test keeps it so).

A tag is a word a clip has or lacks (``flight``, ``crouch``, ...); the measures
beside them (``flights``, ``steps``, ``distance_m``, ``turn_deg``, ``duration_s``,
seconds spent in each state) are what the gallery sorts by. Leading calibration
frames (a T-pose) are left out, as the selection leaves them out.

Why these rules should hold beyond the clips they were checked on: each is a
statement of physics or anatomy, not a fit. Contact and flight are the one rule of
:mod:`kaihara_kf.content.contact`, which the motion events (the contact sheet's
touch-downs and apexes) use too: a flight is a phase in which nothing touches the
floor *and* the pelvis falls freely (least-squares vertical acceleration within
±50 % of g): a missed contact in a slow walk or a dancer's sliding foot does not
fall at 9.8 m/s², a real jump or running stride does. Its constants appear in
:data:`THRESHOLDS` under the rule's names (:data:`~kaihara_kf.content.contact.CONTACT_RULE`
is where they are set). Heights are fractions of the clip's own leg length, speeds
are multiples of human walking speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..model import Poses
from .contact import CONTACT_RULE
from .signals import BodySignals, body_signals, drop_short_runs

__all__ = ["THRESHOLDS", "TagSpec", "TAGS", "TAG_NAMES", "MEASURES", "Tags", "compute_tags", "signals_of"]

_RULE = CONTACT_RULE

#: Every threshold of every tag (units in the names). Change one here (or, for contact
#: and flight, in ``CONTACT_RULE``) and the README's table (and its test) says what changed.
THRESHOLDS: Mapping[str, float] = MappingProxyType({
    "foot_on_m": _RULE.foot_on_m,          # a foot/toe point this close to the local floor ...
    "foot_slow_m_s": _RULE.foot_slow_m_s,  # ... and slower than this touches down;
    "foot_off_m": _RULE.foot_off_m,        # it lifts off when every point is higher than this ...
    "foot_fast_m_s": _RULE.foot_fast_m_s,  # ... or faster than this
    "hand_on_m": _RULE.hand_on_m,          # a hand this close touches (at any speed) ...
    "hand_off_m": _RULE.hand_off_m,        # ... until it is higher than this
    "min_phase_s": _RULE.min_phase_s,      # shorter touches, breaks and flights are noise
    "flight_low_g": _RULE.flight_low_g,    # the pelvis falls at between 0.5 g ...
    "flight_high_g": _RULE.flight_high_g,  # ... and 1.5 g while airborne
    "travel_window_s": 0.5,       # smoothing of the root path and the heading
    "travel_speed_m_s": 0.3,      # the root moves faster than this: travelling
    "travel_min_m": 1.0,          # covered while travelling: the clip travels
    "crouch_fraction": 0.8,       # pelvis lower than this × leg length: crouching
    "crouch_min_s": 0.1,
    "floor_fraction": 0.4,        # pelvis lower than this × leg length: on the floor
    "floor_min_s": 0.5,
    "hand_floor_min_s": 0.1,      # a hand touches the floor this long
    "turn_deg": 90.0,             # heading changes this much ...
    "turn_within_s": 2.0,         # ... within this long: a turn
    "hands_up_min_s": 0.2,        # a hand above the head this long
    "still_speed_m_s": 0.15,      # body points' RMS speed below this: still
    "still_fraction": 0.5,        # still this share of the clip: the clip is still
})


@dataclass(frozen=True)
class TagSpec:
    """One tag: its name (as in ``--tag`` and the gallery), a short label and its definition."""

    name: str
    label: str
    definition: str
    thresholds: tuple[str, ...] = field(default=())  # the THRESHOLDS it reads

    def describe(self) -> str:
        """The definition with its thresholds' values filled in."""
        return self.definition.format(**THRESHOLDS)


TAGS: tuple[TagSpec, ...] = (
    TagSpec("flight", "flight",
            "an airborne phase between two contacts: no foot or hand touches the floor for at least "
            "{min_phase_s:g} s and the pelvis falls freely (vertical acceleration "
            "{flight_low_g:g}–{flight_high_g:g} g); `flights` counts them",
            ("min_phase_s", "flight_low_g", "flight_high_g")),
    TagSpec("crouch", "crouch",
            "the pelvis lower than {crouch_fraction:g} × leg length above the floor for at least {crouch_min_s:g} s "
            "(and not on the floor)", ("crouch_fraction", "crouch_min_s")),
    TagSpec("hand_on_floor", "hand on the floor",
            "a hand touches the floor (within {hand_on_m:g} m of it, until {hand_off_m:g} m) for at least "
            "{hand_floor_min_s:g} s", ("hand_on_m", "hand_off_m", "hand_floor_min_s")),
    TagSpec("on_floor", "lying / on the floor",
            "the pelvis lower than {floor_fraction:g} × leg length above the floor for at least {floor_min_s:g} s "
            "(lying, sitting or kneeling on the floor)", ("floor_fraction", "floor_min_s")),
    TagSpec("steps", "steps",
            "travels on its feet: at least two foot touch-downs while travelling (root faster than "
            "{travel_speed_m_s:g} m/s); `steps` counts them", ("travel_speed_m_s", "travel_min_m")),
    TagSpec("travels", "travels",
            "covers at least {travel_min_m:g} m while travelling; `distance_m` is the root's path over the floor "
            "(smoothed over {travel_window_s:g} s)", ("travel_min_m", "travel_speed_m_s", "travel_window_s")),
    TagSpec("in_place", "in place", "does not travel (the opposite of `travels`)", ("travel_min_m",)),
    TagSpec("turns", "turns",
            "the facing direction changes by at least {turn_deg:g}° within {turn_within_s:g} s; `turn_deg` is "
            "the total facing change", ("turn_deg", "turn_within_s")),
    TagSpec("hands_up", "hands above the head",
            "a hand above the head for at least {hands_up_min_s:g} s", ("hands_up_min_s",)),
    TagSpec("still", "still",
            "the body's points move slower than {still_speed_m_s:g} m/s (root-mean-square) for at least "
            "{still_fraction:.0%} of the clip", ("still_speed_m_s", "still_fraction")),
)

TAG_NAMES: tuple[str, ...] = tuple(t.name for t in TAGS)

#: The numbers beside the tags (units in the names), in the order they are reported.
MEASURES: tuple[str, ...] = ("duration_s", "distance_m", "steps", "flights", "turn_deg", "flight_s", "crouch_s",
                             "hand_floor_s", "floor_s", "hands_up_s", "still_s")

#: Where a foot touches down counts as a step; contacts are lfoot, rfoot, lhand, rhand.
_FEET = (0, 1)
_HANDS = (2, 3)


@dataclass(frozen=True)
class Tags:
    """The tags of one clip and the measures beside them.

    names : the tags it has, in :data:`TAG_NAMES` order.
    measures : ``{name: number}`` for every name in :data:`MEASURES` (seconds, metres, degrees, counts).
    """

    names: tuple[str, ...]
    measures: Mapping[str, float]

    def __contains__(self, tag: str) -> bool:
        return tag in self.names

    def to_dict(self) -> dict:
        """The JSON form: ``{"tags": [...], <measure>: number, ...}``."""
        out: dict = {"tags": list(self.names)}
        out.update(self.measures)
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> "Tags":
        names = tuple(t for t in TAG_NAMES if t in set(data.get("tags", ())))
        return cls(names=names, measures={m: data[m] for m in MEASURES if m in data})


def signals_of(poses: Poses) -> BodySignals:
    """:func:`~kaihara_kf.content.signals.body_signals` with :data:`THRESHOLDS` and the shared contact rule."""
    return body_signals(poses, travel_window_s=THRESHOLDS["travel_window_s"], rule=CONTACT_RULE)


def _touchdowns(state: np.ndarray) -> np.ndarray:
    """Frames where a contact begins (not the contact a clip starts with)."""
    return np.flatnonzero(np.diff(state.astype(np.int8)) == 1) + 1


def _max_sweep(heading: np.ndarray, window: int) -> float:
    """Largest heading change (radians) between two frames at most ``window`` frames apart."""
    n = heading.size
    if n < 2:
        return 0.0
    step = max(1, window // 20)  # 20 samples per window are plenty for a sweep
    h = heading[::step]
    w = max(1, window // step)
    if h.size <= w:
        return float(h.max() - h.min())
    win = np.lib.stride_tricks.sliding_window_view(h, w + 1)
    return float(np.max(win.max(axis=1) - win.min(axis=1)))


def _seconds(state: np.ndarray, fps: float, min_s: float) -> float:
    """Seconds spent in runs of ``state`` at least ``min_s`` long."""
    kept = drop_short_runs(state, max(1, int(round(min_s * fps))))
    return float(kept.sum() / fps)


def compute_tags(poses: Poses, *, start: int = 0, signals: BodySignals | None = None) -> Tags:
    """The tags and measures of a clip.

    Parameters
    ----------
    poses : Poses
        ``positions`` (F, P, 3) metres, +y up.
    start : int
        First frame of the motion (leading calibration frames are left out).
    signals : BodySignals, optional
        Precomputed :func:`signals_of` of the same frames (the descriptor shares them).
    """
    from dataclasses import replace

    t = THRESHOLDS
    if start:
        poses = replace(poses, positions=poses.positions[start:])
    sig = signals if signals is not None else signals_of(poses)
    fps = sig.fps
    flights = sig.flights
    travelling = sig.root_speed > t["travel_speed_m_s"]
    steps = int(sum(np.count_nonzero(travelling[_touchdowns(sig.contact[:, i])]) for i in _FEET))
    step_len = np.linalg.norm(np.diff(sig.root_xz, axis=0), axis=1) if sig.n_frames > 1 else np.zeros(0)
    distance = float(step_len.sum())
    travelled = float(step_len[travelling[1:]].sum()) if step_len.size else 0.0
    heading_step = np.abs(np.diff(sig.heading))
    on_floor = sig.root_height < t["floor_fraction"] * sig.leg
    crouching = (sig.root_height < t["crouch_fraction"] * sig.leg) & ~on_floor
    measures = {
        "duration_s": round(sig.n_frames / fps, 4),
        "distance_m": round(distance, 3),
        "steps": steps,
        "flights": int(len(flights)),
        "turn_deg": round(float(np.degrees(heading_step.sum())), 1),
        "flight_s": round(float((flights[:, 1] - flights[:, 0]).sum() / fps), 3),
        "crouch_s": round(_seconds(crouching, fps, t["crouch_min_s"]), 3),
        "hand_floor_s": round(_seconds(np.any(sig.contact[:, list(_HANDS)], axis=1), fps, t["hand_floor_min_s"]), 3),
        "floor_s": round(_seconds(on_floor, fps, t["floor_min_s"]), 3),
        "hands_up_s": round(_seconds(np.any(sig.hand_over_head, axis=1), fps, t["hands_up_min_s"]), 3),
        "still_s": round(float(np.count_nonzero(sig.activity < t["still_speed_m_s"]) / fps), 3),
    }
    sweep = np.degrees(_max_sweep(sig.heading, max(1, int(round(t["turn_within_s"] * fps)))))
    have = {
        "flight": measures["flights"] > 0,
        "crouch": measures["crouch_s"] > 0,
        "hand_on_floor": measures["hand_floor_s"] > 0,
        "on_floor": measures["floor_s"] > 0,
        "steps": steps >= 2 and travelled >= t["travel_min_m"],
        "travels": travelled >= t["travel_min_m"],
        "in_place": travelled < t["travel_min_m"],
        "turns": sweep >= t["turn_deg"],
        "hands_up": measures["hands_up_s"] > 0,
        "still": measures["still_s"] >= t["still_fraction"] * measures["duration_s"],
    }
    return Tags(names=tuple(n for n in TAG_NAMES if have[n]), measures=measures)
