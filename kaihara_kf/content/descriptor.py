"""A small per-clip descriptor for query by example: what the body's logical states do over time.

The 17 features were built for content search (Müller, Röder & Clausen 2005): a
motion is a sequence of *relational* states — a hand in front of the body or
behind it, a foot on the floor or off it — and two clips of the same kind of
motion go through the same states at similar rates, whoever performs them and
however long the clip is. The descriptor keeps exactly that and forgets when and
in which order it happened, so it is a fixed-length vector a whole archive can be
ranked against with one matrix product.

Layout (:data:`DIMENSIONS` float32 values, :data:`SLOTS` names each):

* **States** (15): five left/right pairs of logical states, each frame is *both*,
  *one* or *neither*; per pair the share of frames in each. Left and right are
  merged (*one*), so a walk that starts on the other foot, or a mirrored capture,
  is the same motion.
    - hands in front of the body (features 8, 9 > 0),
    - hands above the chest (10, 11 > 0),
    - toes in front of the other leg (12, 13 > 0),
    - feet on the floor (the contact rule of :mod:`~kaihara_kf.content.tags`),
    - hands low: below half a leg length above the floor (reaching down, crawling).
  A walk is mostly *one* foot down with some *both*; a run alternates *one* and
  *neither*; a jump *both* and *neither*.
* **Changes** (15): per pair and kind of change between those states
  (both↔one, one↔neither, both↔neither), changes per second as ``r / (r + 2 Hz)``:
  a walk's feet go both↔one, a run's one↔neither, a jump's both↔neither, and a
  run's legs change faster than a walk's. Rates, not shares: one stray change in a
  clip moves its share of changes from nothing to everything, but its rate barely.
* **Motion** (6): root speed over the floor, vertical bounce of the pelvis, turning
  rate, the body's overall speed, pelvis height and hand height (each a
  dimensionless ratio of a human scale, squashed into [0, 1)).

Histograms enter as square roots, so the Euclidean distance between two
descriptors is (per block) the Hellinger distance between their distributions;
each block is then scaled so that each pair and each statistic weighs alike (:data:`BLOCK_WEIGHTS`).
The weights are a design choice (equal blocks), not a fit: nothing here was tuned
to rank particular clips.
"""

from __future__ import annotations

import numpy as np

from ..model import FeatureMatrix, Poses
from .signals import BodySignals

__all__ = ["DIMENSIONS", "SLOTS", "PAIRS", "BLOCK_WEIGHTS", "compute_descriptor", "descriptor_distance"]

#: The five left/right pairs of logical states.
PAIRS: tuple[str, ...] = ("hands_front", "hands_raised", "toes_front", "feet_down", "hands_low")
_STATES = ("both", "one", "neither")
_CHANGES = ("both-one", "one-neither", "both-neither")
_MOTION = ("root_speed", "bounce", "turn_rate", "body_speed", "pelvis_height", "hand_height")

SLOTS: tuple[str, ...] = (
    tuple(f"state:{p}:{s}" for p in PAIRS for s in _STATES)
    + tuple(f"change:{p}:{c}" for p in PAIRS for c in _CHANGES)
    + tuple(f"motion:{m}" for m in _MOTION)
)
DIMENSIONS = len(SLOTS)

#: Scale of each block so that each pair and each statistic weighs alike: states are
#: five unit vectors (Hellinger), changes five triples and motion six numbers in [0, 1).
BLOCK_WEIGHTS = {"state": 1.0 / np.sqrt(5), "change": 1.0 / np.sqrt(5), "motion": 1.0 / np.sqrt(6)}

#: Human scales the motion statistics are measured against (value / (value + scale)).
_SPEED_M_S = 1.4          # a comfortable walk
_BOUNCE_LEGS = 0.05       # pelvis height standard deviation, in leg lengths
_TURN_DEG_S = 90.0        # a quarter turn per second
_BODY_SPEED_M_S = 1.0
_RATE_HZ = 2.0            # a walker's feet change about twice a second


def _squash(x: float, scale: float) -> float:
    x = max(float(x), 0.0)
    return x / (x + scale) if np.isfinite(x) else 1.0


def _pair_states(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``(F,)`` int8: 0 both, 1 one, 2 neither."""
    return (2 - left.astype(np.int8) - right.astype(np.int8)).astype(np.int8)


def _block(states: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy (3,) and the rate (Hz) of each kind of change (3,) of one pair's state sequence."""
    n = states.size
    occupancy = np.bincount(states, minlength=3)[:3] / max(n, 1)
    a, b = states[:-1], states[1:]
    moved = a != b
    # 0+1 -> both-one, 1+2 -> one-neither, 0+2 -> both-neither
    kind = np.where((a + b) == 1, 0, np.where((a + b) == 3, 1, 2))[moved]
    seconds = n / fps if fps > 0 else 0.0
    rates = np.bincount(kind, minlength=3)[:3] / seconds if seconds > 0 else np.zeros(3)
    return occupancy, rates


def compute_descriptor(poses: Poses, features: FeatureMatrix, signals: BodySignals, *, start: int = 0) -> np.ndarray:
    """The descriptor of a clip.

    Parameters
    ----------
    poses : Poses
        ``positions`` (F, P, 3) metres, +y up.
    features : FeatureMatrix
        ``values`` (F, 17) metres.
    signals : BodySignals
        :func:`kaihara_kf.content.tags.signals_of` of the frames from ``start`` on.
    start : int
        First frame of the motion (leading calibration frames are left out).

    Returns
    -------
    (DIMENSIONS,) float32
    """
    fps = signals.fps
    f = features.values[start:]
    col = {name: f[:, i] for i, name in enumerate(features.names)}
    leg = signals.leg
    floor = signals.floor
    hand_h = np.column_stack([poses.point(h)[start:, 1] - floor for h in ("lhand", "rhand")])
    pairs = (
        (col["lhand_front_of_body"] > 0, col["rhand_front_of_body"] > 0),
        (col["lhand_above_chest"] > 0, col["rhand_above_chest"] > 0),
        (col["ltoes_front_of_rleg"] > 0, col["rtoes_front_of_lleg"] > 0),
        (signals.contact[:, 0], signals.contact[:, 1]),
        (hand_h[:, 0] < 0.5 * leg, hand_h[:, 1] < 0.5 * leg),
    )
    occupancy, changes = [], []
    for left, right in pairs:
        occ, rates = _block(_pair_states(left, right), fps)
        occupancy.append(np.sqrt(occ))
        changes.append(rates / (rates + _RATE_HZ))
    duration = signals.n_frames / fps
    turn_deg_s = np.degrees(np.abs(np.diff(signals.heading)).sum()) / duration if duration > 0 else 0.0
    motion = [
        _squash(float(np.mean(signals.root_speed)), _SPEED_M_S),
        _squash(float(np.std(signals.root_height)) / leg, _BOUNCE_LEGS),
        _squash(turn_deg_s, _TURN_DEG_S),
        _squash(float(np.mean(signals.activity)), _BODY_SPEED_M_S),
        float(np.clip(np.median(signals.root_height) / leg / 1.5, 0.0, 1.0)),
        float(np.clip(np.median(hand_h) / leg / 2.5, 0.0, 1.0)),
    ]
    w = BLOCK_WEIGHTS
    out = np.concatenate([
        np.concatenate(occupancy) * w["state"],
        np.concatenate(changes) * w["change"],
        np.asarray(motion) * w["motion"],
    ])
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


def descriptor_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance between descriptors (``(..., D)`` against ``(..., D)``, broadcast)."""
    return np.linalg.norm(np.asarray(a, dtype=np.float32) - np.asarray(b, dtype=np.float32), axis=-1)
