"""Positions and features as files: ``.npz`` for programs, ``.csv`` for spreadsheets.

Arrays in, files (or text) out; the CLI's ``positions`` and ``features`` commands
are one call each into here. Writes are atomic.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from ..model import FeatureMatrix, Poses

__all__ = ["positions_csv", "features_csv", "write_positions", "write_features"]


def _csv(header, table: np.ndarray) -> str:
    rows = [",".join(header)] + [",".join(row) for row in np.char.mod("%.9g", table).tolist()]
    return "\n".join(rows) + "\n"


def positions_csv(poses: Poses) -> str:
    """One row per frame: ``frame, <point>_x, <point>_y, <point>_z, …`` (metres, +y up).

    Parameters
    ----------
    poses : Poses
        ``positions : (F, P, 3) float64``.
    """
    header = ["frame"] + [f"{n}_{a}" for n in poses.names for a in "xyz"]
    flat = poses.positions.reshape(poses.n_frames, -1)
    return _csv(header, np.column_stack([np.arange(poses.n_frames), flat]))


def features_csv(features: FeatureMatrix, fps: float) -> str:
    """One row per frame: ``frame, time_s`` and the 17 logical features (metres).

    Parameters
    ----------
    features : FeatureMatrix
        ``values : (F, 17) float64``.
    fps : float
        Frame rate, for the ``time_s`` column.
    """
    frames = np.arange(features.values.shape[0])
    table = np.column_stack([frames, frames / float(fps), features.values])
    return _csv(("frame", "time_s") + tuple(features.names), table)


def write_positions(poses: Poses, path: str | os.PathLike) -> Path:
    """Write positions to ``.csv`` (:func:`positions_csv`) or, for any other suffix, ``.npz``
    with ``joint_names (P,)``, ``positions (F, P, 3)`` and ``fps``."""
    from .fsutil import atomic_write_bytes, atomic_write_text

    path = Path(path)
    if path.suffix.lower() == ".csv":
        return atomic_write_text(path, positions_csv(poses))
    buf = io.BytesIO()
    np.savez(buf, joint_names=np.array(poses.names), positions=poses.positions, fps=poses.fps)
    return atomic_write_bytes(path, buf.getvalue())


def write_features(features: FeatureMatrix, path: str | os.PathLike, fps: float) -> Path:
    """Write the feature table as CSV (:func:`features_csv`)."""
    from .fsutil import atomic_write_text

    return atomic_write_text(path, features_csv(features, fps))
