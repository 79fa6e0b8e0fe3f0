"""Lining two versions up in time, and splitting each pose into placement and pose.

Time: the comparison runs at the lower of the two frame rates, from NEW's first frame;
both versions are resampled at those moments (linear interpolation of point positions,
exact where a moment falls on a frame — every moment, when one rate is a multiple of the
other), so ``diff A B`` and ``diff B A`` compare the same moments. When the durations
differ by a frame or more, OLD's start is searched for: the offset whose root-relative
landmark positions agree best, so a clip cut at the start is compared where it overlaps
instead of being "changed everywhere".

Placement vs pose (:func:`body_frames`): the *facing* is the pelvis's turn about the
vertical — the twist part of the pelvis frame built from the hips (left minus right)
and the spine (root to the spine's base of the chest) — which is defined in every
pose but upside down. The *pose* is every point relative to the root, turned back by
that facing, so the same capture turned and moved has the same pose.

numpy only; every step is vectorised over frames.
"""

from __future__ import annotations

import numpy as np

from .model import BodyFrames, Timeline

__all__ = ["body_frames", "resample", "line_up", "OFFSET_POINTS"]

#: Landmarks whose root-relative positions pick the time offset (present in every rig).
OFFSET_POINTS = ("lhand", "rhand", "lfoot", "rfoot", "head", "lclavicle", "rclavicle", "lhipjoint", "rhipjoint")
#: Frames of NEW used to score one candidate offset (evenly spread).
_OFFSET_SAMPLE = 400
#: Candidate offsets scored on the coarse pass before refining around the best.
_OFFSET_COARSE = 500


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1e-12, v / np.where(n > 0, n, 1.0), np.nan)


def _fill_nan(angles: np.ndarray) -> np.ndarray:
    """Frames whose facing is undefined take the nearest defined frame's (0 if none)."""
    bad = ~np.isfinite(angles)
    if not bad.any():
        return angles
    good = np.flatnonzero(~bad)
    if good.size == 0:
        return np.zeros_like(angles)
    idx = np.arange(angles.size)
    nearest = good[np.clip(np.searchsorted(good, idx), 0, good.size - 1)]
    before = good[np.clip(np.searchsorted(good, idx) - 1, 0, good.size - 1)]
    pick = np.where(np.abs(before - idx) <= np.abs(nearest - idx), before, nearest)
    out = angles.copy()
    out[bad] = angles[pick[bad]]
    return out


def facing(positions: np.ndarray, landmarks) -> np.ndarray:
    """(F,) radians: the pelvis's twist about +y (0 = facing +z with the left hip at +x).

    ``positions`` (F, P, 3) metres, +y up; ``landmarks`` name -> point index.
    """
    root = positions[:, landmarks["root"]]
    lateral = positions[:, landmarks["lhipjoint"]] - positions[:, landmarks["rhipjoint"]]
    weak = np.linalg.norm(lateral, axis=-1) < 1e-6
    if weak.any():  # hips on one point: the shoulders give the left-right axis
        lateral = np.where(weak[:, None], positions[:, landmarks["lclavicle"]] - positions[:, landmarks["rclavicle"]],
                           lateral)
    spine_top = landmarks["thorax_start"] if landmarks["thorax_start"] != landmarks["root"] else landmarks["thorax"]
    up = positions[:, spine_top] - root
    x = _unit(lateral)
    z = _unit(np.cross(x, up))
    # Twist about y of the frame [x, y, z] (columns): atan2(R02 - R20, R00 + R22).
    with np.errstate(invalid="ignore"):
        yaw = np.arctan2(z[:, 0] - x[:, 2], x[:, 0] + z[:, 2])
    return _fill_nan(yaw)


def turn(vectors: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Turn (F, ..., 3) vectors by ``yaw`` (F,) radians about +y."""
    c = np.cos(yaw).reshape((-1,) + (1,) * (vectors.ndim - 2))
    s = np.sin(yaw).reshape(c.shape)
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    return np.stack([c * x + s * z, y, -s * x + c * z], axis=-1)


def body_frames(positions: np.ndarray, landmarks) -> BodyFrames:
    """Split (F, P, 3) positions into root path, facing and facing-free root-relative pose."""
    root = positions[:, landmarks["root"]].copy()
    yaw = facing(positions, landmarks)
    local = turn(positions - root[:, None, :], -yaw)
    return BodyFrames(root=root, yaw=yaw, local=local)


def resample(positions: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(F, P, 3) positions at fractional ``frames`` (T,), linear between neighbours.

    Frames within 1e-6 of a whole number are taken as it (no interpolation error).
    """
    frames = np.asarray(frames, dtype=np.float64)
    n = positions.shape[0]
    whole = np.round(frames)
    frames = np.where(np.abs(frames - whole) < 1e-6, whole, frames)
    frames = np.clip(frames, 0.0, n - 1.0)
    i0 = np.floor(frames).astype(np.int64)
    i1 = np.minimum(i0 + 1, n - 1)
    w = (frames - i0)[:, None, None]
    if not np.any(w):
        return positions[i0]
    return positions[i0] * (1.0 - w) + positions[i1] * w


def _timeline(n_old: int, fps_old: float, n_new: int, fps_new: float, offset_s: float, searched: bool) -> Timeline:
    rate = min(fps_old, fps_new)
    t = np.arange(int(np.floor((n_new - 1) / fps_new * rate + 1e-6)) + 1) / rate
    old = (t + offset_s) * fps_old
    keep = (old >= -1e-6) & (old <= n_old - 1 + 1e-6)
    return Timeline(new_frames=np.clip(t[keep] * fps_new, 0.0, n_new - 1.0),
                    old_frames=np.clip(old[keep], 0.0, n_old - 1.0),
                    rate=float(rate), offset_s=float(offset_s), searched=searched)


def _signal(positions: np.ndarray, landmarks) -> np.ndarray:
    """(F, K*3) root-relative, facing-free landmark positions (what the offset search compares)."""
    frames = body_frames(positions, landmarks)
    idx = [landmarks[n] for n in OFFSET_POINTS if n in landmarks]
    return frames.local[:, idx].reshape(positions.shape[0], -1)


def _offset_costs(old_sig: np.ndarray, new_sig: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Mean distance between NEW frame k and OLD's frame k + shift, for each shift (NEW-rate frames)."""
    n_old, n_new = old_sig.shape[0], new_sig.shape[0]
    sample = np.unique(np.linspace(0, n_new - 1, min(n_new, _OFFSET_SAMPLE)).astype(np.int64))
    costs = np.full(shifts.shape[0], np.inf)
    for c in range(0, shifts.shape[0], 256):  # bounded memory: 256 shifts × sample × K×3 at a time
        sh = shifts[c:c + 256]
        idx = sample[None, :] + sh[:, None]
        valid = (idx >= 0) & (idx < n_old)
        d = np.linalg.norm(old_sig[np.clip(idx, 0, n_old - 1)] - new_sig[sample][None], axis=-1)
        counts = valid.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(counts > 0, (d * valid).sum(axis=1) / np.maximum(counts, 1), np.inf)
        costs[c:c + 256] = mean
    return costs


def _search_offset(old_pos, old_lm, fps_old, new_pos, new_lm, fps_new) -> float:
    """OLD time minus NEW time (seconds) at which the two agree best."""
    n_old_at_new_rate = int(np.floor((old_pos.shape[0] - 1) / fps_old * fps_new + 1e-6)) + 1
    old_at_new = resample(old_pos, np.arange(n_old_at_new_rate) * fps_old / fps_new)
    old_sig, new_sig = _signal(old_at_new, old_lm), _signal(new_pos, new_lm)
    # The shorter version lies inside the longer one: NEW frame k is OLD's k + shift.
    spare = old_sig.shape[0] - new_sig.shape[0]
    lo, hi = min(0, spare), max(0, spare)
    if lo == hi:
        return lo / fps_new
    step = max(1, (hi - lo) // _OFFSET_COARSE)
    coarse = np.unique(np.r_[np.arange(lo, hi + 1, step), hi, 0])
    costs = _offset_costs(old_sig, new_sig, coarse)
    best = int(coarse[int(np.argmin(costs))])
    if step > 1:
        fine = np.arange(max(lo, best - step), min(hi, best + step) + 1)
        fine_costs = _offset_costs(old_sig, new_sig, fine)
        best = int(fine[int(np.argmin(fine_costs))])
    return best / fps_new


def line_up(old_positions: np.ndarray, old_landmarks, old_fps: float,
            new_positions: np.ndarray, new_landmarks, new_fps: float) -> Timeline:
    """The :class:`Timeline` of NEW's frames against OLD's.

    Versions whose durations agree within a frame are compared moment by moment from
    the start; otherwise the offset is searched among those that keep the shorter
    version inside the longer one.
    """
    n_old, n_new = old_positions.shape[0], new_positions.shape[0]
    d_old, d_new = (n_old - 1) / old_fps, (n_new - 1) / new_fps
    if abs(d_old - d_new) < 1.0 / min(old_fps, new_fps) - 1e-9 or min(n_old, n_new) < 2:
        return _timeline(n_old, old_fps, n_new, new_fps, 0.0, False)
    offset = _search_offset(old_positions, old_landmarks, old_fps, new_positions, new_landmarks, new_fps)
    return _timeline(n_old, old_fps, n_new, new_fps, offset, True)
