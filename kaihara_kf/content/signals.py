"""Per-frame body signals that the content tags and the descriptor share.

Everything here is a pure function of :class:`~kaihara_kf.model.Poses` (and the
clip's frame rate), vectorised over frames. The numbers that decide what counts
as touching, travelling or still are in :mod:`kaihara_kf.content.tags`
(:data:`~kaihara_kf.content.tags.THRESHOLDS`) and are passed in, so there is one
place to read them.

Two choices differ from :mod:`kaihara_kf.events`, on purpose:

* **The floor is local.** Capture floors are not flat, and some clips drift a few
  centimetres over their length (CMU 07_05's feet rest 1.5 cm above the clip's
  floor at the start and 7 cm at the end; 90_30 stands 15 cm above the floor its
  squats reach). The floor under frame ``f`` is a low order statistic of the body's
  lowest point over the surrounding two seconds, which follows a drift but not a
  jump (a flight lasts well under a second).
* **A foot's contact is low and slow.** A foot (its end point or its toes)
  touches the floor when it is near the local floor *and* barely moving; height
  alone sees a walker's shuffling swing foot as planted and a running foot that
  skims the floor as touching.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import Poses

__all__ = ["BodySignals", "body_signals", "box_smooth", "runs", "drop_short_runs", "fill_short_gaps"]

#: Width of the blocks the local floor is estimated from (seconds) and the
#: half-width of the window it looks at (blocks each side).
_FLOOR_BLOCK_S = 0.25
_FLOOR_HALF_BLOCKS = 4
#: Smoothing of point velocities before speeds are taken (seconds): mocap jitter
#: at 120 Hz otherwise doubles the speed of a resting foot.
_VELOCITY_SMOOTH_S = 0.025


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
        lfoot, rfoot, lhand, rhand touching the floor (low and slow, debounced).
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


def fill_short_gaps(state: np.ndarray, max_len: int) -> np.ndarray:
    """``state`` with interior runs of False shorter than ``max_len`` frames set True."""
    out = state.copy()
    for a, b in runs(~state):
        if b - a < max_len and a > 0 and b < state.size:
            out[a:b] = True
    return out


def box_smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over ``width`` frames along axis 0 (edges use the frames they have)."""
    if width <= 1 or x.shape[0] < 2:
        return x.astype(float, copy=True)
    half = width // 2
    flat = x.reshape(x.shape[0], -1).astype(float)
    c = np.concatenate((np.zeros((1, flat.shape[1])), np.cumsum(flat, axis=0)))
    n = flat.shape[0]
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    out = (c[hi] - c[lo]) / (hi - lo)[:, None]
    return out.reshape(x.shape)


def _frames(seconds: float, fps: float) -> int:
    return max(1, int(round(seconds * fps)))


# --- the signals ------------------------------------------------------------------


_FEET_POINTS = ("lfoot", "ltoes", "rfoot", "rtoes")


def local_floor(poses: Poses) -> np.ndarray:
    """``(F,)`` floor height under each frame (metres), as the feet see it.

    The feet's lowest point in each quarter-second block, then per block the
    third lowest of the nine blocks around it (±1 s): two blocks of flight or a
    glitch move it by nothing. Feet, not the whole body: in CMU 05_06 a hand
    planted in a cartwheel reaches 12 cm below where the feet stand, and judged
    from that the standing feet would float.
    """
    feet = [poses.landmarks[p] for p in _FEET_POINTS if p in poses.landmarks]
    lowest = poses.positions[:, feet or slice(None), 1].min(axis=1)
    n = lowest.size
    block = _frames(_FLOOR_BLOCK_S, poses.fps)
    nb = -(-n // block)
    padded = np.concatenate((lowest, np.full(nb * block - n, lowest[-1])))
    mins = padded.reshape(nb, block).min(axis=1)
    h = _FLOOR_HALF_BLOCKS
    win = np.lib.stride_tricks.sliding_window_view(np.pad(mins, h, mode="edge"), 2 * h + 1)
    k = min(2, win.shape[1] - 1)
    floor_blocks = np.partition(win, k, axis=1)[:, k]
    centres = (np.arange(nb) + 0.5) * block
    return np.interp(np.arange(n) + 0.5, centres, floor_blocks)


def _speeds(points: np.ndarray, fps: float) -> np.ndarray:
    """``(F, ...)`` speed (m/s) of ``(F, ..., 3)`` trajectories, velocities lightly smoothed."""
    if points.shape[0] < 2:
        return np.zeros(points.shape[:-1])
    vel = np.gradient(points, axis=0) * fps
    return np.linalg.norm(box_smooth(vel, _frames(_VELOCITY_SMOOTH_S, fps)), axis=-1)


def leg_length(poses: Poses) -> float:
    """Hip joint to foot end, 95th percentile over frames and both legs (metres; 0.9 when unknown)."""
    lm = poses.landmarks
    lengths = [np.linalg.norm(poses.point(h) - poses.point(f), axis=-1)
               for h, f in (("lhipjoint", "lfoot"), ("rhipjoint", "rfoot")) if h in lm and f in lm]
    if not lengths:
        return 0.9
    leg = float(np.percentile(np.concatenate(lengths), 95.0))
    return leg if np.isfinite(leg) and leg > 0.05 else 0.9


def contacts(poses: Poses, floor: np.ndarray, *, height_m: float, speed_m_s: float, min_s: float,
             gap_s: float) -> np.ndarray:
    """``(F, 4)`` bool: lfoot, rfoot, lhand, rhand touching the floor.

    A foot touches when its end point or its toes are within ``height_m`` of the
    local floor and slower than ``speed_m_s``. A hand touches when it is within
    ``height_m`` of the floor, however fast: a hand comes that low only to touch or
    sweep the floor, and a hand planted in a cartwheel pivots (CMU 05_06: 0.7 to
    1.8 m/s at 7 cm). Gaps shorter than ``gap_s`` are closed and touches shorter
    than ``min_s`` dropped, so sensor noise does not make extra steps.
    """
    fps = poses.fps
    limbs = (("lfoot", "ltoes"), ("rfoot", "rtoes"), ("lhand",), ("rhand",))
    out = np.zeros((poses.n_frames, 4), dtype=bool)
    for i, limb in enumerate(limbs):
        pts = poses.positions[:, [poses.landmarks[p] for p in limb]]
        touching = (pts[:, :, 1] - floor[:, None]) < height_m
        if i < 2:
            touching &= _speeds(pts, fps) < speed_m_s
        state = fill_short_gaps(np.any(touching, axis=1), _frames(gap_s, fps))
        out[:, i] = drop_short_runs(state, _frames(min_s, fps))
    return out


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


def body_signals(poses: Poses, *, contact_height_m: float, contact_speed_m_s: float, contact_min_s: float,
                 contact_gap_s: float, travel_window_s: float) -> BodySignals:
    """Every per-frame signal of a clip (see :class:`BodySignals`).

    Parameters
    ----------
    poses : Poses
        ``positions`` (F, P, 3) metres, +y up; the landmarks the 17 features need.
    contact_height_m, contact_speed_m_s, contact_min_s, contact_gap_s
        The contact rule (:func:`contacts`).
    travel_window_s
        Smoothing of the root's horizontal path and of the heading (seconds):
        long enough to remove a walker's sway, short enough to keep a turn.
    """
    fps = float(poses.fps)
    floor = local_floor(poses)
    root = poses.point("root")
    window = _frames(travel_window_s, fps)
    root_xz = box_smooth(root[:, [0, 2]], window)
    if poses.n_frames > 1:
        root_speed = np.linalg.norm(np.gradient(root_xz, axis=0), axis=1) * fps
    else:
        root_speed = np.zeros(1)
    drawn = poses.positions if poses.body is None else poses.positions[:, poses.body]
    activity = np.sqrt(np.mean(_speeds(drawn, fps) ** 2, axis=1))
    head_y = poses.point("head")[:, 1]
    over = np.column_stack([poses.point(h)[:, 1] > head_y for h in ("lhand", "rhand")])
    return BodySignals(
        fps=fps, floor=floor, leg=leg_length(poses), root_height=root[:, 1] - floor,
        contact=contacts(poses, floor, height_m=contact_height_m, speed_m_s=contact_speed_m_s,
                         min_s=contact_min_s, gap_s=contact_gap_s),
        root_speed=root_speed, root_xz=root_xz, heading=facing_heading(poses, window),
        activity=activity, hand_over_head=over,
    )
