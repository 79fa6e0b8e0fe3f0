"""Per-frame body signals that the content tags and the descriptor share.

Everything here is a pure function of :class:`~kaihara_kf.model.Poses` (and the
clip's frame rate), vectorised over frames. Contact and flight — the local floor,
a foot touching when low *and* slow, a flight only when the pelvis falls freely —
are :mod:`kaihara_kf.content.contact`'s, the one definition the motion events
(:mod:`kaihara_kf.events`) use too; the numbers that decide travelling, turning or
still are in :mod:`kaihara_kf.content.tags` (:data:`~kaihara_kf.content.tags.THRESHOLDS`)
and are passed in, so there is one place to read them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import Poses
from .contact import CONTACT_RULE, ContactRule, box_smooth, detect_support, point_speeds

__all__ = ["BodySignals", "body_signals", "box_smooth", "runs", "drop_short_runs"]


@dataclass(frozen=True, eq=False)
class BodySignals:
    """What the tags and the descriptor read, per frame.

    Attributes
    ----------
    fps : float
    floor : (F,) float64, metres
        Local floor height (y).
    leg : float, metres
        Leg length: hip joint to the end of the foot bone, 95th percentile over
        frames and both legs (the leg straight). Heights are judged against it so
        a child and an adult crouch alike.
    root_height : (F,) float64, metres
        Root (pelvis) height above the local floor.
    contact : (F, 4) bool
        lfoot, rfoot, lhand, rhand touching the floor (:func:`~kaihara_kf.content.contact.limb_contacts`).
    flights : (R, 2) int64
        ``[start, stop)`` of the flight phases (:func:`~kaihara_kf.content.contact.flight_phases`).
    root_speed : (F,) float64, m/s
        Horizontal speed of the root, smoothed over ``travel_window_s``.
    root_xz : (F, 2) float64, metres
        Smoothed horizontal root trajectory.
    heading : (F,) float64, radians
        Unwrapped facing direction about the vertical, smoothed.
    activity : (F,) float64, m/s
        Root-mean-square speed of the drawn body's points.
    hand_over_head : (F, 2) bool
        Left and right hand above the head point.
    """

    fps: float
    floor: np.ndarray
    leg: float
    root_height: np.ndarray
    contact: np.ndarray
    flights: np.ndarray
    root_speed: np.ndarray
    root_xz: np.ndarray
    heading: np.ndarray
    activity: np.ndarray
    hand_over_head: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.floor.shape[0])


# --- run-length helpers (loops run over runs, a handful per clip, never over frames) ---


def runs(state: np.ndarray) -> np.ndarray:
    """``(R, 2)`` int64 start and stop (exclusive) of every run of True in a 1-D bool array."""
    edges = np.diff(np.concatenate(([0], state.astype(np.int8), [0])))
    return np.column_stack((np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))).astype(np.int64)


def drop_short_runs(state: np.ndarray, min_len: int) -> np.ndarray:
    """``state`` without its runs of True shorter than ``min_len`` frames."""
    out = state.copy()
    for a, b in runs(state):
        if b - a < min_len:
            out[a:b] = False
    return out


def _frames(seconds: float, fps: float) -> int:
    return max(1, int(round(seconds * fps)))


# --- the signals ------------------------------------------------------------------


def leg_length(poses: Poses) -> float:
    """Hip joint to foot end, 95th percentile over frames and both legs (metres; 0.9 when unknown)."""
    lm = poses.landmarks
    lengths = [np.linalg.norm(poses.point(h) - poses.point(f), axis=-1)
               for h, f in (("lhipjoint", "lfoot"), ("rhipjoint", "rfoot")) if h in lm and f in lm]
    if not lengths:
        return 0.9
    leg = float(np.percentile(np.concatenate(lengths), 95.0))
    return leg if np.isfinite(leg) and leg > 0.05 else 0.9


def facing_heading(poses: Poses, smooth_frames: int) -> np.ndarray:
    """``(F,)`` unwrapped heading (radians about +y) of the way the body faces, smoothed.

    The lateral direction is the sum of the shoulder line and the hip line: in a
    walk they counter-rotate, so their sum keeps the heading of travel and not the
    swing of the torso.
    """
    lat = np.zeros((poses.n_frames, 3))
    for left, right in (("lclavicle", "rclavicle"), ("lhipjoint", "rhipjoint")):
        if left in poses.landmarks and right in poses.landmarks:
            v = poses.point(left) - poses.point(right)
            lat += v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)
    # forward = up × (left − right) with +y up and a right-handed frame
    forward_x, forward_z = lat[:, 2], -lat[:, 0]
    heading = np.unwrap(np.arctan2(forward_x, forward_z))
    return box_smooth(heading, smooth_frames)


def body_signals(poses: Poses, *, travel_window_s: float, rule: ContactRule = CONTACT_RULE) -> BodySignals:
    """Every per-frame signal of a clip (see :class:`BodySignals`).

    Parameters
    ----------
    poses : Poses
        ``positions`` (F, P, 3) metres, +y up; the landmarks the 17 features need.
    travel_window_s
        Smoothing of the root's horizontal path and of the heading (seconds):
        long enough to remove a walker's sway, short enough to keep a turn.
    rule : ContactRule
        Contact and flight (:func:`kaihara_kf.content.contact.detect_support`).
    """
    fps = float(poses.fps)
    support = detect_support(poses, rule)
    root = poses.point("root")
    window = _frames(travel_window_s, fps)
    root_xz = box_smooth(root[:, [0, 2]], window)
    if poses.n_frames > 1:
        root_speed = np.linalg.norm(np.gradient(root_xz, axis=0), axis=1) * fps
    else:
        root_speed = np.zeros(1)
    drawn = poses.positions if poses.body is None else poses.positions[:, poses.body]
    activity = np.sqrt(np.mean(point_speeds(drawn, fps) ** 2, axis=1))
    head_y = poses.point("head")[:, 1]
    over = np.column_stack([poses.point(h)[:, 1] > head_y for h in ("lhand", "rhand")])
    return BodySignals(
        fps=fps, floor=support.floor, leg=leg_length(poses), root_height=root[:, 1] - support.floor,
        contact=support.contact, flights=support.flights,
        root_speed=root_speed, root_xz=root_xz, heading=facing_heading(poses, window),
        activity=activity, hand_over_head=over,
    )
