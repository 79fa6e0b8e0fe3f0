"""Keyframe selection: logical keyframes by default, the paper's greedy loop, a covering
programme and evenly spaced frames — a table of functions, one module per method.

Methods (:data:`METHODS`, the ``method`` option; :data:`SELECTORS` maps each to its function):

``logical`` (the default, :mod:`.logical`)
    Every motion event (:mod:`kaihara_kf.events`) gets a keyframe within
    ±:data:`EVENT_WINDOW_S` as far as the count allows, the events whose keyframes save the
    most interpolation error first; the other keyframes minimise the error of interpolating
    the root-relative point positions; no two keyframes closer than
    :data:`MIN_SEPARATION_S`; no gap over :data:`MAX_GAP_SPACINGS` even spacings, first and
    last within :data:`MAX_END_SPACINGS`. Adaptive count: one keyframe per meaning change
    (events within ±0.1 s of one frame counted once) plus what the gap bounds need, never
    more than 1.3 × the events + 1 on a clip with up to 24 events (:mod:`.count`). Ranking:
    the keyframes that show an event first (:mod:`.ranking`).
``kaihara`` (:mod:`.kaihara`)
    SPEC section 3 exactly (Assa, Caspi & Cohen-Or 2005).
``cover`` (:mod:`.cover`)
    0.2.0's default: the covering programme, rewarded at feature flips within an error
    budget; adaptive count by interpolation tolerance.
``uniform`` (:mod:`.uniform`)
    Evenly spaced frames (the baseline), adaptive count as ``cover``.

δ and γ are used by ``kaihara`` only (the others record them and warn when given).
Validation (:mod:`.validation`) is apart from the dispatch here. The constants were chosen
by the measurements of ``benchmarks/score_events.py`` (tables in the README).
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np

from ..events import Event
from ..model import Selection
from . import cover, kaihara, logical, uniform
from .count import (COVER_TOLERANCE_M, EVENT_WINDOW_S, MAX_COUNT, MAX_END_SPACINGS, MAX_GAP_SPACINGS,
                    MIN_COUNT, MIN_PER_SECOND, READING_EVENTS, READING_FACTOR, STILL_M, logical_count,
                    moment_frames)
from .cover import ERROR_BUDGET, PEAKS_PER_SPACING, cover_keyframes, logical_moments
from .interpolation import interpolation_error
from .kaihara import DEFAULT_DELTA_S, DEFAULT_GAMMA_S, STOP_FRACTION, greedy_keyframes, smooth
from .logical import DISTANCE_COST, HIT_REWARD, logical_keyframes
from .ranking import MAX_RANKED_KEYFRAMES, importance_order
from .programme import MAX_PROGRAMME_COUNT, MIN_SEPARATION_S
from .spacing import uniform_frames
from .validation import Request, validate

__all__ = [
    "METHODS",
    "SELECTORS",
    "DEFAULT_METHOD",
    "SCORE_LABELS",
    "DEFAULT_DELTA_S",
    "DEFAULT_GAMMA_S",
    "STOP_FRACTION",
    "MIN_COUNT",
    "MIN_PER_SECOND",
    "MAX_COUNT",
    "MAX_RANKED_KEYFRAMES",
    "MAX_PROGRAMME_COUNT",
    "importance_order",
    "COVER_TOLERANCE_M",
    "ERROR_BUDGET",
    "MAX_GAP_SPACINGS",
    "MAX_END_SPACINGS",
    "STILL_M",
    "PEAKS_PER_SPACING",
    "EVENT_WINDOW_S",
    "MIN_SEPARATION_S",
    "HIT_REWARD",
    "DISTANCE_COST",
    "READING_FACTOR",
    "READING_EVENTS",
    "smooth",
    "greedy_keyframes",
    "uniform_frames",
    "logical_moments",
    "moment_frames",
    "logical_count",
    "interpolation_error",
    "cover_keyframes",
    "logical_keyframes",
    "select_keyframes",
]

#: Each method's function: a checked :class:`.validation.Request` in, a :class:`Selection` out.
SELECTORS: Mapping[str, Callable[[Request], Selection]] = {
    "logical": logical.select,
    "cover": cover.select,
    "kaihara": kaihara.select,
    "uniform": uniform.select,
}
#: Selection methods by name (the ``method`` option); ``kaihara`` is SPEC section 3 exactly.
METHODS: tuple[str, ...] = tuple(SELECTORS)
DEFAULT_METHOD = "logical"
_INTERPOLATION = "interpolation error between keyframes, RMS over points (m)"
#: What ``Selection.score`` is, per method: a title for the sheet's score strip.
SCORE_LABELS: dict[str, str] = {
    "logical": "interpolation error between the logical keyframes, RMS over points (m)",
    "cover": _INTERPOLATION,
    "kaihara": "selection score d(p) = |C(p) − C̄(p)|  (m)",
    "uniform": _INTERPOLATION,
}


def select_keyframes(values: np.ndarray, *, count: int | None = None, delta: float | None = None,
                     gamma: float | None = None, fps: float = 120.0, max_count: int | None = None,
                     method: str | None = None, positions: np.ndarray | None = None,
                     ignore: np.ndarray | None = None,
                     events: Sequence[Event] | np.ndarray | None = None) -> Selection:
    """Choose keyframes from a feature matrix.

    Parameters
    ----------
    values : (F, D) float64
        Feature curves (metres).
    count : int, optional
        Number of keyframes; None chooses adaptively.
    delta, gamma : float, optional
        Widths in frames (``kaihara``); default :data:`DEFAULT_DELTA_S` / :data:`DEFAULT_GAMMA_S` × fps.
    fps : float
        Frame rate used to convert the defaults.
    max_count : int, optional
        Cap for the adaptive count (default :data:`MAX_COUNT`).
    method : str, optional
        One of :data:`METHODS` (default :data:`DEFAULT_METHOD`).
    positions : (F, P, 3) float64, metres, optional
        Root-relative point positions: what ``logical`` and ``cover`` interpolate (the
        feature curves when absent).
    ignore : (F,) bool, optional
        Frames never chosen and left out of the score scale (e.g. a calibration T-pose).
    events : sequence of :class:`kaihara_kf.events.Event` or (E,) int, optional
        What ``logical`` shows (:func:`kaihara_kf.events.detect_events`; the pipeline passes
        them). Absent: the events the 17 feature curves show alone (no apex or crouch).

    Raises
    ------
    UsageError
        Unknown method, bad shapes, non-finite values or parameters, nothing left to choose.
    """
    req = validate(values, count=count, delta=delta, gamma=gamma, fps=fps, max_count=max_count, method=method,
                   positions=positions, ignore=ignore, events=events, methods=METHODS,
                   default_method=DEFAULT_METHOD, default_delta_s=DEFAULT_DELTA_S,
                   default_gamma_s=DEFAULT_GAMMA_S, cap=MAX_COUNT)
    return SELECTORS[req.method](req)
