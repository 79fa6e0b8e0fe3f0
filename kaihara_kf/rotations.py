"""Euler angles <-> rotation matrices for any axis order, vectorised.

Glossary
--------
order : str
    Axis letters in the order the rotations are *applied* to a vector about fixed
    axes (extrinsic), e.g. ``"XYZ"`` means first about X, then Y, then Z, so
    ``R = Rz @ Ry @ Rx``. This is the Acclaim reading of ``axis XYZ``, of a bone's
    ``dof rx ry rz`` and of the root's ``order``. A BVH ``Zrotation Xrotation
    Yrotation`` line is the reverse reading: ``R = Rz @ Rx @ Ry``, i.e. order ``"YXZ"``.
angles : (..., k) float64, radians
    One angle per letter of ``order`` (k = len(order), 1 to 3).
R : (..., 3, 3) float64
    Rotation matrices acting on column vectors (``v' = R @ v``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["axis_matrix", "euler_to_matrix", "matrix_to_euler", "normalise_order"]

_AXIS = {"x": 0, "y": 1, "z": 2}


def normalise_order(order: str) -> str:
    """Upper-case ``order`` and check it names distinct axes (raises ValueError)."""
    text = order.strip().upper()
    if not 1 <= len(text) <= 3 or any(c not in "XYZ" for c in text) or len(set(text)) != len(text):
        raise ValueError(f"rotation order '{order}' must be 1 to 3 distinct letters of X, Y, Z")
    return text


def axis_matrix(axis: str, angle) -> np.ndarray:
    """Rotation by ``angle`` (radians, any shape ``S``) about one axis → ``S + (3, 3)``."""
    angle = np.asarray(angle, dtype=np.float64)
    i = _AXIS[axis.lower()]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., k, j] = s
    out[..., j, k] = -s
    return out


def euler_to_matrix(angles, order: str) -> np.ndarray:
    """``(..., k)`` angles in radians applied in ``order`` → ``(..., 3, 3)``."""
    order = normalise_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[-1] != len(order):
        raise ValueError(f"order '{order}' needs {len(order)} angles, got {angles.shape[-1]}")
    if len(order) == 3:
        return _euler3(angles, order)
    result = axis_matrix(order[0], angles[..., 0])
    for n in range(1, len(order)):
        result = axis_matrix(order[n], angles[..., n]) @ result
    return result


def _euler3(angles: np.ndarray, order: str) -> np.ndarray:
    """Closed form of ``Rk @ Rj @ Ri`` (no temporaries per axis, no matrix products).

    Relabelling the axes of the XYZ formula gives any order; for an odd
    permutation the relabelling is a reflection, which reverses each angle.
    """
    idx = [_AXIS[c.lower()] for c in order]
    cyclic = (idx[1] - idx[0]) % 3 == 1
    # Angle-major copy so every trig call and product below runs on contiguous memory.
    a = np.moveaxis(angles if cyclic else -angles, -1, 0)
    c, s = np.cos(a), np.sin(a)
    cx, cy, cz = c
    sx, sy, sz = s
    out = np.empty(angles.shape[:-1] + (3, 3))
    i, j, k = idx
    sysz, sycz = sy * sz, sy * cz
    out[..., i, i] = cy * cz
    out[..., i, j] = sx * sycz - cx * sz
    out[..., i, k] = cx * sycz + sx * sz
    out[..., j, i] = cy * sz
    out[..., j, j] = sx * sysz + cx * cz
    out[..., j, k] = cx * sysz - sx * cz
    out[..., k, i] = -sy
    out[..., k, j] = sx * cy
    out[..., k, k] = cx * cy
    return out


def matrix_to_euler(R, order: str) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix` for a three-letter ``order`` → ``(..., 3)`` radians.

    The middle angle is kept in ``[-pi/2, pi/2]``; at gimbal lock the first angle
    takes all of the rotation about the shared axis.
    """
    order = normalise_order(order)
    if len(order) != 3:
        raise ValueError("matrix_to_euler needs a three-axis order")
    R = np.asarray(R, dtype=np.float64)
    i, j, k = (_AXIS[c.lower()] for c in order)
    # R = Rk Rj Ri; sign is +1 for cyclic orders (XYZ, YZX, ZXY).
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    sin_j = np.clip(-sign * R[..., k, i], -1.0, 1.0)
    theta_j = np.arcsin(sin_j)
    cos_j = np.sqrt(np.maximum(0.0, 1.0 - sin_j**2))
    locked = cos_j < 1e-9
    theta_i = np.arctan2(sign * R[..., k, j], R[..., k, k])
    theta_k = np.arctan2(sign * R[..., j, i], R[..., i, i])
    if np.any(locked):
        # Only theta_i ± theta_k is defined: set theta_k = 0 and read theta_i from Rj^T R = Ri.
        Mi = np.swapaxes(axis_matrix(order[1], theta_j), -1, -2) @ R
        a, b = (i + 1) % 3, (i + 2) % 3
        alt = np.arctan2(Mi[..., b, a], Mi[..., a, a])
        theta_i = np.where(locked, alt, theta_i)
        theta_k = np.where(locked, 0.0, theta_k)
    return np.stack([theta_i, theta_j, theta_k], axis=-1)
