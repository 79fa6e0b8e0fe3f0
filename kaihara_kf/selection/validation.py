"""Checks of what :func:`kaihara_kf.selection.select_keyframes` is given, apart from the
dispatch: every problem is a :class:`~kaihara_kf.errors.UsageError` naming the option
that fixes it; what passes becomes one :class:`Request` that the methods read."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import UsageError
from ..events import body_events, event_frames

__all__ = ["Request", "validate"]


@dataclass(frozen=True, eq=False)
class Request:
    """A checked selection request.

    Attributes
    ----------
    values : (F, D) float64
        Feature curves (metres).
    count : int or None
        Requested number of keyframes; None: adaptive.
    delta, gamma : float
        ``kaihara``'s widths in frames (defaults converted with ``fps``).
    widths_given : bool
        The caller gave delta or gamma.
    fps : float
    cap : int
        Cap of the adaptive count.
    method : str
    positions : (F, P, 3) float64 or None
        Root-relative point positions (metres).
    ignore : (F,) bool or None
        Frames never chosen; None when no frame is ignored.
    events : (E,) int64 or None
        Event frames, sorted (None: not given).
    body : (E,) bool or None
        Which of them are of the whole body's support and height (``events.BODY_KINDS``).
    """

    values: np.ndarray
    count: int | None
    delta: float
    gamma: float
    widths_given: bool
    fps: float
    cap: int
    method: str
    positions: np.ndarray | None
    ignore: np.ndarray | None
    events: np.ndarray | None
    body: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.values.shape[0])

    @cached_property
    def weight(self) -> np.ndarray:
        """(F,) float64: 1 on frames that count, 0 on ignored ones."""
        return np.ones(self.n) if self.ignore is None else (~self.ignore).astype(np.float64)

    @cached_property
    def active(self) -> np.ndarray:
        """(A,) int64: the frames that may be chosen."""
        return np.arange(self.n) if self.ignore is None else np.flatnonzero(~self.ignore)

    @property
    def signal(self) -> np.ndarray:
        """What interpolation is measured on: the positions, else the features as (F, D, 1)."""
        return self.positions if self.positions is not None else self.values[:, :, None]


def _finite_positive(x) -> bool:
    return bool(np.isfinite(x) and x > 0)


def validate(values, *, count, delta, gamma, fps, max_count, method, positions, ignore, events,
             methods, default_method: str, default_delta_s: float, default_gamma_s: float,
             cap: int) -> Request:
    """Check every argument of ``select_keyframes``; return the :class:`Request`.

    Raises
    ------
    UsageError
        Unknown method, bad shapes, non-finite values or parameters, nothing left to choose.
    """
    method = default_method if method is None else str(method)
    if method not in methods:
        raise UsageError(f"unknown selection method '{method}'; choose one of {', '.join(methods)}",
                         option="method")
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 2 or values.shape[0] == 0:
        raise UsageError("feature matrix must be (frames, features) with at least one frame")
    if not np.all(np.isfinite(values)):
        raise UsageError("feature matrix has non-finite values (NaN or inf); check the motion file")
    if count is not None and count < 1:
        raise UsageError(f"count must be at least 1, got {count}", option="count")
    if not _finite_positive(fps):
        raise UsageError(f"fps must be a positive number, got {fps}", option="fps")
    widths_given = (delta, gamma) != (None, None)
    delta = float(delta) if delta is not None else default_delta_s * fps
    gamma = float(gamma) if gamma is not None else default_gamma_s * fps
    for name, width in (("delta", delta), ("gamma", gamma)):
        if not _finite_positive(width):
            raise UsageError(f"delta and gamma must be positive frame counts, got {delta} and {gamma}",
                             option=name)
    n = values.shape[0]
    ignore = _check_ignore(ignore, n)
    positions = _check_positions(positions, n)
    body = None
    if events is not None:
        events, body = event_frames(events), body_events(events)
        if events.size and (events[0] < 0 or events[-1] >= n):
            raise UsageError(f"event frames must lie in the clip (0 … {n - 1}), got {events[0]} … {events[-1]}")
    return Request(values=values, count=None if count is None else int(count), delta=delta, gamma=gamma,
                   widths_given=widths_given, fps=float(fps), cap=int(max_count or cap), method=method,
                   positions=positions, ignore=ignore, events=events, body=body)


def _check_ignore(ignore, n: int):
    if ignore is None:
        return None
    ignore = np.asarray(ignore, dtype=bool)
    if ignore.shape != (n,):
        raise UsageError(f"ignore mask must have one entry per frame ({n}), got shape {ignore.shape}")
    if ignore.all():
        raise UsageError("every frame is marked to ignore: nothing left to choose keyframes from")
    return ignore if ignore.any() else None


def _check_positions(positions, n: int):
    if positions is None:
        return None
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[0] != n or positions.shape[2] != 3:
        raise UsageError(f"positions must be (frames={n}, points, 3), got shape {positions.shape}")
    if positions.shape[1] == 0:
        raise UsageError("positions have no points; pass None to select on the feature curves")
    if not np.all(np.isfinite(positions)):
        raise UsageError("point positions have non-finite values (NaN or inf); check the motion file")
    return positions
