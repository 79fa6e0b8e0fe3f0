"""Support: the floor under the body, what touches it, and when the body flies.

One definition of contact and flight, read by the motion events
(:func:`kaihara_kf.events.detect_events`: touch-down, lift-off, apex and the crouch
around a flight) and by the content tags (:mod:`kaihara_kf.content.tags`: flight,
steps, hand on the floor) and the descriptor, so that a contact sheet's "apex" and a
gallery's "no flight" cannot disagree. Every constant is in :class:`ContactRule`.

* **The floor is local.** Capture floors are not flat and some clips drift a few
  centimetres over their length (CMU 07_05's resting feet are 1.5 cm above the
  clip's lowest floor at the start and 7 cm at the end; 90_30 stands 15 cm above the
  floor its squats reach). The floor under frame ``f`` is a low order statistic of
  the feet's lowest point over the surrounding two seconds: it follows a drift, not a
  jump (a flight lasts well under a second).
* **A foot touches when it is low and slow.** A foot (its end point or its toes)
  touches down when a point of it is within ``foot_on_m`` of the local floor *and*
  slower than ``foot_slow_m_s``; it lifts off when every point is above
  ``foot_off_m`` or faster than ``foot_fast_m_s``. Height alone sees a slow walker's
  shuffling swing foot as planted and a running foot skimming the floor as touching.
* **A hand touches when it is low**, at any speed (``hand_on_m`` / ``hand_off_m``):
  a hand comes that low only to touch or sweep the floor, and a hand planted in a
  cartwheel pivots (CMU 05_06: 0.7 to 1.8 m/s at 7 cm).
* **Every state lasts.** Both thresholds form a hysteresis band, and a phase of
  touching or not shorter than ``min_phase_s`` takes the state before it: sensor
  noise near a threshold makes no burst of steps.
* **A flight is ballistic.** A phase in which nothing touches, at least
  ``min_phase_s`` (and three frames) long, between two contacts (a phase at the
  clip's start or end is not known to be one), in which the pelvis falls freely: a
  least-squares parabola through its height has a downward acceleration of
  ``flight_low_g`` to ``flight_high_g`` × g. A missed contact in a slow walk or a
  dancer's sliding foot does not fall at 9.8 m/s², a jump or a running stride does.

Everything is vectorised over frames (runs are reduced with ``ufunc.reduceat``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import Poses

__all__ = ["ContactRule", "CONTACT_RULE", "LIMBS", "Support", "detect_support", "local_floor", "limb_contacts",
           "flight_phases", "hysteresis", "latch", "debounce", "true_runs", "box_smooth", "point_speeds"]

G_M_S2 = 9.81

#: The limbs whose contact is tracked, in the column order of :attr:`Support.contact`.
LIMBS: tuple[str, ...] = ("lfoot", "rfoot", "lhand", "rhand")
_LIMB_POINTS = {"lfoot": ("lfoot", "ltoes"), "rfoot": ("rfoot", "rtoes"), "lhand": ("lhand",), "rhand": ("rhand",)}
_FEET_POINTS = ("lfoot", "ltoes", "rfoot", "rtoes")

#: Width of the blocks the local floor is estimated from (seconds) and the half-width
#: of the window it looks at (blocks each side); the floor is the third lowest block.
_FLOOR_BLOCK_S = 0.25
_FLOOR_HALF_BLOCKS = 4
_FLOOR_RANK = 2
#: Smoothing of point velocities before speeds are taken (seconds): mocap jitter at
#: 120 Hz otherwise doubles the speed of a resting foot.
_VELOCITY_SMOOTH_S = 0.025


@dataclass(frozen=True)
class ContactRule:
    """The constants of contact and flight (metres, m/s, seconds, multiples of g).

    Physical quantities stated a priori — a sole's height and a few centimetres of
    clearance, a slow foot well below walking speed, free fall within ±50 % — not
    tuned to any selection's keyframes or any clip's tags.
    """

    foot_on_m: float = 0.10
    foot_off_m: float = 0.14
    foot_slow_m_s: float = 0.6
    foot_fast_m_s: float = 0.9
    hand_on_m: float = 0.10
    hand_off_m: float = 0.14
    min_phase_s: float = 0.05
    flight_low_g: float = 0.5
    flight_high_g: float = 1.5


CONTACT_RULE = ContactRule()


@dataclass(frozen=True, eq=False)
class Support:
    """Contact and flight of one clip.

    Attributes
    ----------
    fps : float
    floor : (F,) float64, metres
        Local floor height (y).
    contact : (F, 4) bool
        :data:`LIMBS` (lfoot, rfoot, lhand, rhand) touching the floor.
    flights : (R, 2) int64
        ``[start, stop)`` frames of every flight phase, in order.
    """

    fps: float
    floor: np.ndarray
    contact: np.ndarray
    flights: np.ndarray

    @property
    def touching(self) -> np.ndarray:
        """(F,) bool: something touches the floor."""
        return np.any(self.contact, axis=1)


# --- states (vectorised; shared with kaihara_kf.events) ----------------------------


def latch(on: np.ndarray, off: np.ndarray, initial: bool) -> np.ndarray:
    """Boolean state set where ``on``, cleared where ``off``, else as before (``initial``
    until the first decisive sample). ``on`` and ``off`` must not both hold."""
    n = on.size
    last = np.maximum.accumulate(np.where(on | off, np.arange(n), -1))  # last decisive sample
    return np.where(last >= 0, on[np.maximum(last, 0)], initial)


def hysteresis(signal: np.ndarray, low: float, high: float) -> np.ndarray:
    """Boolean state 'below': on under ``low``, off above ``high``, else as before.

    Before the first decisive sample the state is the side of the band's middle.
    """
    initial = bool(signal[0] < (low + high) / 2) if signal.size else False
    return latch(signal < low, signal > high, initial)


def debounce(state: np.ndarray, min_len: int) -> np.ndarray:
    """Runs shorter than ``min_len`` frames (not at the clip's ends) take the state before them.

    A short run merges into the last run before it that is kept (long enough, or the
    first): the result of merging runs left to right one at a time, computed at once.
    """
    if min_len <= 1 or state.size == 0:
        return state
    change = np.flatnonzero(np.diff(state.astype(np.int8))) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [state.size]))
    keep = (stops - starts >= min_len)
    keep[0] = keep[-1] = True
    source = np.maximum.accumulate(np.where(keep, np.arange(starts.size), 0))
    return np.repeat(state[starts][source], stops - starts)


def true_runs(state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(starts, stops)`` int64 of every run of True (stop exclusive), runs at the ends included."""
    edges = np.diff(np.concatenate(([0], state.astype(np.int8), [0])))
    return np.flatnonzero(edges == 1).astype(np.int64), np.flatnonzero(edges == -1).astype(np.int64)


def _frames(seconds: float, fps: float) -> int:
    return max(1, int(round(seconds * fps)))


# --- signals ------------------------------------------------------------------------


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


def point_speeds(points: np.ndarray, fps: float) -> np.ndarray:
    """``(F, ...)`` speed (m/s) of ``(F, ..., 3)`` trajectories, velocities lightly smoothed."""
    if points.shape[0] < 2:
        return np.zeros(points.shape[:-1])
    vel = np.gradient(points, axis=0) * fps
    return np.linalg.norm(box_smooth(vel, _frames(_VELOCITY_SMOOTH_S, fps)), axis=-1)


def local_floor(poses: Poses) -> np.ndarray:
    """``(F,)`` floor height under each frame (metres), as the feet see it.

    The feet's lowest point in each quarter-second block, then per block the third
    lowest of the nine blocks around it (±1 s): two blocks of flight or a glitch move
    it by nothing. Feet, not the whole body: in CMU 05_06 a hand planted in a
    cartwheel reaches 12 cm below where the feet stand, and judged from that the
    standing feet would float.
    """
    feet = [poses.landmarks[p] for p in _FEET_POINTS if p in poses.landmarks]
    lowest = poses.positions[:, feet or slice(None), 1].min(axis=1)
    n = lowest.size
    if n == 0:
        return np.zeros(0)
    block = _frames(_FLOOR_BLOCK_S, poses.fps)
    nb = -(-n // block)
    padded = np.concatenate((lowest, np.full(nb * block - n, lowest[-1])))
    mins = padded.reshape(nb, block).min(axis=1)
    h = _FLOOR_HALF_BLOCKS
    win = np.lib.stride_tricks.sliding_window_view(np.pad(mins, h, mode="edge"), 2 * h + 1)
    k = min(_FLOOR_RANK, win.shape[1] - 1)
    floor_blocks = np.partition(win, k, axis=1)[:, k]
    centres = (np.arange(nb) + 0.5) * block
    return np.interp(np.arange(n) + 0.5, centres, floor_blocks)


def limb_contacts(poses: Poses, floor: np.ndarray, rule: ContactRule = CONTACT_RULE) -> np.ndarray:
    """``(F, 4)`` bool: :data:`LIMBS` touching the floor (the module docstring's rule).

    A limb whose landmarks the rig lacks never touches.
    """
    fps = poses.fps
    min_len = _frames(rule.min_phase_s, fps)
    out = np.zeros((poses.n_frames, len(LIMBS)), dtype=bool)
    for i, limb in enumerate(LIMBS):  # four limbs; every step is vectorised over frames
        points = [poses.landmarks[p] for p in _LIMB_POINTS[limb] if p in poses.landmarks]
        if not points or poses.n_frames == 0:
            continue
        pts = poses.positions[:, points]
        height = pts[:, :, 1] - floor[:, None]
        if limb.endswith("foot"):
            speed = point_speeds(pts, fps)
            on = (height < rule.foot_on_m) & (speed < rule.foot_slow_m_s)
            off = (height > rule.foot_off_m) | (speed > rule.foot_fast_m_s)
            mid = ((height < (rule.foot_on_m + rule.foot_off_m) / 2)
                   & (speed < (rule.foot_slow_m_s + rule.foot_fast_m_s) / 2))
        else:
            on, off = height < rule.hand_on_m, height > rule.hand_off_m
            mid = height < (rule.hand_on_m + rule.hand_off_m) / 2
        # down when some point is low and slow, up when every point is high or fast
        state = latch(on.any(axis=1), off.all(axis=1), bool(mid[0].any()))
        out[:, i] = debounce(state, min_len)
    return out


def flight_phases(touching: np.ndarray, root_y: np.ndarray, fps: float,
                  rule: ContactRule = CONTACT_RULE) -> np.ndarray:
    """``(R, 2)`` int64 ``[start, stop)`` of the flight phases (the module docstring's rule).

    Parameters
    ----------
    touching : (F,) bool
        Something touches the floor (:attr:`Support.touching`).
    root_y : (F,) float64, metres
        Height of the pelvis.
    """
    n = touching.size
    starts, stops = true_runs(~touching)
    min_len = max(3, _frames(rule.min_phase_s, fps))  # a parabola needs three frames
    inner = (starts > 0) & (stops < n) & (stops - starts >= min_len)
    starts, stops = starts[inner], stops[inner]
    if starts.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    # least-squares parabola per phase at once: the normal equations from per-phase moment
    # sums (time centred on each phase, so the 3×3 systems are well conditioned)
    lengths = stops - starts
    offsets = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    frames = np.repeat(starts - offsets, lengths) + np.arange(int(lengths.sum()))
    t = (frames - np.repeat((starts + stops - 1) / 2.0, lengths)) / fps
    y = root_y[frames] - np.repeat(root_y[starts], lengths)
    powers = t[:, None] ** np.arange(5)
    moments = np.add.reduceat(powers, offsets, axis=0)  # (R, 5): sums of t^0 .. t^4
    rhs = np.add.reduceat(powers[:, :3] * y[:, None], offsets, axis=0)  # (R, 3)
    normal = moments[:, np.arange(3)[:, None] + np.arange(3)[None, :]]  # (R, 3, 3) Hankel
    accel = 2.0 * np.linalg.solve(normal, rhs[:, :, None])[:, 2, 0]
    ballistic = (accel >= -rule.flight_high_g * G_M_S2) & (accel <= -rule.flight_low_g * G_M_S2)
    return np.column_stack((starts[ballistic], stops[ballistic])).astype(np.int64)


def detect_support(poses: Poses, rule: ContactRule = CONTACT_RULE) -> Support:
    """Local floor, limb contacts and flight phases of a clip.

    Parameters
    ----------
    poses : Poses
        ``positions`` (F, P, 3) metres, +y up, with the ``root`` landmark and the feet's
        and hands' (a rig without some has no contact for them).
    rule : ContactRule
    """
    fps = float(poses.fps)
    floor = local_floor(poses)
    contact = limb_contacts(poses, floor, rule)
    root_y = poses.point("root")[:, 1]
    return Support(fps=fps, floor=floor, contact=contact,
                   flights=flight_phases(np.any(contact, axis=1), root_y, fps, rule))
