"""Forward kinematics over all frames at once.

One pass over the points in tree order (about 30), each step vectorised over
every frame: no per-frame Python loop.

ASF convention (Acclaim): a bone's local rotation is ``L = C @ M @ C.T`` with
``C`` its ``axis`` frame and ``M`` its dof rotations applied in listed order;
``R_b = R_parent @ L`` and the bone's end is ``end_parent + R_b @ v_b`` where
``v_b = direction * (length + l)`` (``tx ty tz`` dofs add ``C @ t`` to ``v_b``).
The root is ``R = C @ M @ C.T`` at ``position + (TX, TY, TZ)``.

BVH convention: ``M = R(c1) @ R(c2) @ R(c3)`` in channel order, ``R_j = R_parent @ M``
and ``p_j = p_parent + R_parent @ (offset_j + t_j)``.

Output is metres with +y up (Z-up files are turned by -90° about X).
"""

from __future__ import annotations

import numpy as np

from .model import Clip, Poses
from .rotations import euler_to_matrix

__all__ = ["forward_kinematics", "global_rotations"]

_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _split_channels(chans, block: np.ndarray, angle_scale: float):
    """Rotation order + angles, translation (F,3) and length delta (F,) of one point."""
    n = block.shape[0]
    rot_axes, rot_cols = [], []
    translation = None
    stretch = None
    for col, chan in enumerate(chans):
        if chan[0] == "r":
            rot_axes.append(chan[1])
            rot_cols.append(col)
        elif chan[0] == "t":
            if translation is None:
                translation = np.zeros((n, 3))
            translation[:, "xyz".index(chan[1])] = block[:, col]
        else:  # 'l'
            stretch = block[:, col]
    angles = block[:, rot_cols] * angle_scale if rot_cols else None
    return "".join(rot_axes), angles, translation, stretch


def global_rotations(clip: Clip) -> tuple[np.ndarray, np.ndarray]:
    """``(positions (F, P, 3) file units, file up axis; rotations (F, P, 3, 3))``."""
    sk = clip.skeleton
    values = np.asarray(clip.values, dtype=np.float64)
    n_frames, n_points = values.shape[0], sk.n_points
    positions = np.empty((n_frames, n_points, 3))
    rotations = np.empty((n_frames, n_points, 3, 3))
    eye = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
    bvh = sk.convention == "bvh"
    slices = sk.channel_slices()

    for p in range(n_points):
        order, angles, translation, stretch = _split_channels(
            sk.channels[p], values[:, slices[p]], sk.angle_to_radians
        )
        if order:
            rot_order = order[::-1] if bvh else order
            local = euler_to_matrix(angles, rot_order)
            if not bvh:
                C = sk.axes[p]
                local = C @ local @ C.T
        else:
            local = eye
        parent = int(sk.parents[p])
        if parent < 0:
            rotations[:, p] = local
            base = sk.root_offset + sk.offsets[p] if bvh else sk.root_offset
            positions[:, p] = base if translation is None else base + translation
            continue
        R_parent = rotations[:, parent]
        rotations[:, p] = R_parent @ local
        if bvh:
            offset = sk.offsets[p] if translation is None else sk.offsets[p] + translation
            positions[:, p] = positions[:, parent] + _apply(R_parent, offset)
        else:
            vector = sk.offsets[p]
            if stretch is not None:
                length = np.linalg.norm(vector)
                unit = vector / length if length > 0 else vector
                vector = unit * (length + stretch)[:, None]
            if translation is not None:
                vector = vector + translation @ sk.axes[p].T
            positions[:, p] = positions[:, parent] + _apply(rotations[:, p], vector)
    return positions, rotations


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R @ v`` for R (F, 3, 3) and v (3,) or (F, 3)."""
    if v.ndim == 1:
        return R @ v
    return np.einsum("fij,fj->fi", R, v)


def forward_kinematics(clip: Clip) -> Poses:
    """Positions of every point in every frame.

    Returns
    -------
    Poses
        ``positions`` (F, P, 3) float64 in metres, +y up.
    """
    sk = clip.skeleton
    positions, _ = global_rotations(clip)
    positions *= sk.length_to_metres
    if sk.up == "z":
        positions = positions @ _Z_UP_TO_Y_UP.T
    return Poses(
        positions=positions,
        names=sk.names,
        parents=sk.parents,
        landmarks=dict(sk.landmarks),
        fps=clip.fps,
        source=clip.source,
    )
