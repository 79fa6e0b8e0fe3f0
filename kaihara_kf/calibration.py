"""Calibration frames: a leading rest pose (T-pose), and the lead-in from it, that are not the motion.

CMU's BVH conversions (the common cgspeed release) and MakeHuman/MocapNET
exports put a T-pose in frame 0; other captures hold the T-pose and then blend
from it into the motion. Those frames are far from every pose of the motion, so
they always become keyframes and their score spike flattens the score strip.

The calibration is the leading block of frames that

* starts with a **rest pose**: at least 80 % of the rotation channels of the
  body's joints (root excluded: it only turns the whole figure) within 2° of
  zero, the file's rest pose;
* and lasts while each frame is **far from the motion's poses**: its
  root-relative body pose is, on average over the body points, at least
  ``max(5 cm, how far the motion moves in 1/15 s)`` (its median frame-to-frame
  step × fps / 15: 8 steps at 120 fps) from every pose of the motion. The rest pose held, and then the frames blending out of it (still
  T-pose-like: arms half raised), are; the first frame near a pose the motion
  takes again is not.

The motion's poses are the frames past the longest lead-in allowed: a quarter of
the clip, and at most 3 seconds (10 frames at the least), so a clip is never all
calibration. A clip whose first frame is not a rest pose far from the motion has
no calibration frames: a motion that starts at once is left alone.

The count ``n`` means frames ``0 .. n-1`` (``calibration_frames`` in reports, as
before: the lead-in only makes ``n`` larger).

This module imports numpy only.
"""

from __future__ import annotations

import numpy as np

from .model import Clip, Poses

__all__ = ["detect_calibration_frames", "calibration_warning"]

_ZERO_DEG = 2.0
_ZERO_SHARE = 0.8
_FAR_M = 0.05
#: "Far" is also farther than the motion moves in this long (8 frames at CMU's 120 fps):
#: in seconds, not frames, so a 30 fps capture is held to the same distance.
_FAR_S = 8.0 / 120.0
#: The longest lead-in: a quarter of the clip, at most this many seconds (and never fewer than _MIN_FRAMES).
_MAX_LEAD_IN_S = 3.0
_MIN_FRAMES = 10
#: Motion frames the lead-in is compared with (evenly spaced when the motion is longer).
_MOTION_SAMPLE = 2048
#: Pose pairs per block of the distance computation (bounds the temporaries to ~25 MB).
_BLOCK_PAIRS = 1 << 20


def _near_zero(clip: Clip, body: np.ndarray, root: int, frames: int) -> np.ndarray:
    """(frames,) whether ≥ 80 % of the body joints' rotation channels are within 2° of zero (root excluded)."""
    sk = clip.skeleton
    cols = [sl.start + i
            for p, (chans, sl) in enumerate(zip(sk.channels, sk.channel_slices()))
            if p not in (0, root) and body[p] for i, c in enumerate(chans) if c[0] == "r"]
    if not cols:
        return np.zeros(frames, dtype=bool)
    angles_deg = np.abs(clip.values[:frames, cols]) * (sk.angle_to_radians * 180.0 / np.pi)
    return (angles_deg <= _ZERO_DEG).mean(axis=1) >= _ZERO_SHARE


def _relative(poses: Poses, frames: np.ndarray, body: np.ndarray, root: int) -> np.ndarray:
    """(len(frames), B, 3) float32 body points relative to the root, for ``frames`` only."""
    pos = poses.positions[frames]
    return (pos[:, body] - pos[:, [root]]).astype(np.float32)


def _lead_in(rel_start: np.ndarray, rel_motion: np.ndarray, far: float) -> int:
    """How many leading poses of ``rel_start`` are each at least ``far`` from every pose of ``rel_motion``.

    Block by block (the distances of a block of start frames to every motion pose
    at once), stopping at the first near one; blocks double from 4 frames, as most
    clips stop at the first or second frame.
    """
    n, (m, b) = len(rel_start), rel_motion.shape[:2]
    largest = max(1, _BLOCK_PAIRS // max(m * b, 1))
    lo, block = 0, min(4, largest)
    while lo < n:
        chunk = rel_start[lo:lo + block]
        nearest = np.linalg.norm(rel_motion[None] - chunk[:, None], axis=-1).mean(axis=-1).min(axis=1)
        near = np.flatnonzero(nearest < far)
        if near.size:
            return lo + int(near[0])
        lo, block = lo + len(chunk), min(2 * block, largest)
    return n


def detect_calibration_frames(clip: Clip, poses: Poses) -> int:
    """Number of leading calibration frames: the rest pose and the lead-in from it (0 when none).

    Parameters
    ----------
    clip : Clip
        Channel values ``(F, C)`` in file units.
    poses : Poses
        ``positions`` (F, P, 3) metres, from :func:`kaihara_kf.kinematics.forward_kinematics`.
    """
    F = clip.n_frames
    cap = min(F // 4, max(_MIN_FRAMES, int(round(_MAX_LEAD_IN_S * clip.fps))))
    if cap < 1:
        return 0
    body = poses.body if poses.body is not None else np.ones(len(poses.names), dtype=bool)
    root = int(poses.landmarks.get("root", 0))
    if not _near_zero(clip, body, root, 1)[0]:
        return 0  # the clip does not start at rest: a motion that starts at once
    motion = np.arange(cap, F)
    if motion.size > _MOTION_SAMPLE:
        motion = motion[np.linspace(0, motion.size - 1, _MOTION_SAMPLE).astype(np.int64)]
    rel_motion = _relative(poses, motion, body, root)
    # The motion's own pace: the median step between consecutive frames (sampled pairs).
    pairs = np.unique(np.linspace(cap, F - 2, min(F - 1 - cap, 4096)).astype(np.int64)) if F - 1 > cap else None
    step = 0.0
    if pairs is not None and pairs.size:
        a, b = _relative(poses, pairs, body, root), _relative(poses, pairs + 1, body, root)
        step = float(np.median(np.linalg.norm(b - a, axis=-1).mean(axis=-1)))
    far = max(_FAR_M, _FAR_S * step * clip.fps)
    return _lead_in(_relative(poses, np.arange(cap), body, root), rel_motion, far)


def calibration_warning(clip_name: str, n: int) -> str:
    """The one-line warning for ``n`` leading calibration frames (frames 0 .. n-1)."""
    if n == 1:
        return f"{clip_name}: frame 0 is a calibration pose (rest pose, far from the motion): left out of the keyframes"
    return (f"{clip_name}: frames 0-{n - 1} are calibration (a rest pose and the lead-in from it, still far from "
            f"the motion's poses): left out of the keyframes")
