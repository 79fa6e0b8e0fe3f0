"""Evenly spaced frames: the paper's comparison row, every method's baseline and fallback."""

from __future__ import annotations

import numpy as np

__all__ = ["uniform_frames", "uniform_active"]


def uniform_frames(n_frames: int, count: int) -> np.ndarray:
    """``count`` evenly spaced frames, each at the centre of an equal share of the clip."""
    count = max(0, min(int(count), n_frames))
    return np.floor((np.arange(count) + 0.5) * n_frames / max(count, 1)).astype(np.int64)


def uniform_active(active: np.ndarray, count: int) -> np.ndarray:
    """Evenly spaced frames over the span of the ``active`` frames (A,), moved onto active ones."""
    lo, hi = int(active[0]), int(active[-1])
    want = lo + uniform_frames(hi - lo + 1, min(count, active.size))
    pos = np.clip(np.searchsorted(active, want), 0, active.size - 1)
    left = active[np.maximum(pos - 1, 0)]
    snapped = np.where(np.abs(active[pos] - want) < np.abs(left - want), active[pos], left)
    out = np.unique(snapped)
    if out.size < min(count, active.size):  # snapping merged some: fill from the rest
        rest = np.setdiff1d(active, out)
        out = np.sort(np.concatenate((out, rest[uniform_frames(rest.size, min(count, active.size) - out.size)])))
    return out.astype(np.int64)
