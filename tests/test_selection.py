"""Keyframe selection: the paper's formulas, the baseline, the adaptive count, and event scores."""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf import selection
from kaihara_kf.errors import UsageError
from kaihara_kf.events import detect_events, score_frames
from kaihara_kf.pipeline import analyse_file
from kaihara_kf.selection import greedy_keyframes, select_keyframes, smooth, uniform_frames


def _smooth_direct(C, delta):
    """SPEC 3.1 written out literally, one frame at a time."""
    F = C.shape[0]
    out = np.zeros_like(C)
    for p in range(F):
        num, den = 0.0, 0.0
        for i in range(F):
            if abs(i - p) <= delta:
                w = np.exp(-((p - i) ** 2) / delta**2)
                num, den = num + C[i] * w, den + w
        out[p] = num / den
    return out


@pytest.mark.parametrize("delta", [1.0, 2.5, 7.0, 40.0])
def test_smoothing_matches_the_formula(delta):
    C = np.random.default_rng(3).normal(size=(30, 4))
    np.testing.assert_allclose(smooth(C, delta), _smooth_direct(C, delta), atol=1e-12)


def test_greedy_loop_matches_the_formula():
    rng = np.random.default_rng(5)
    C = np.cumsum(rng.normal(size=(80, 3)), axis=0)
    Cbar = smooth(C, 6.0)
    picks, _ = greedy_keyframes(C, Cbar, 4.0, 5)
    # literal re-implementation of SPEC 3.2
    cur = Cbar.copy()
    expected = []
    for _ in range(5):
        d = np.linalg.norm(C - cur, axis=1)
        p = int(np.argmax(d))
        expected.append(p)
        for q in range(80):
            a = np.exp(-((q - p) ** 2) / 16.0)
            cur[q] = a * C[q] + (1 - a) * cur[q]
    assert picks.tolist() == expected


def test_uniform_frames_are_evenly_spaced():
    u = uniform_frames(100, 4)
    assert u.tolist() == [12, 37, 62, 87]
    assert uniform_frames(3, 10).tolist() == [0, 1, 2]


def test_count_and_bad_parameters():
    C = np.random.default_rng(0).normal(size=(50, 17))
    assert select_keyframes(C, count=7).count == 7
    assert select_keyframes(C, count=500).count == 50
    with pytest.raises(UsageError):
        select_keyframes(C, count=0)
    with pytest.raises(UsageError):
        select_keyframes(C, delta=-1)
    with pytest.raises(UsageError):
        select_keyframes(np.zeros((0, 17)))


def test_selection_is_sorted_unique_and_deterministic(cmu_dir):
    a = analyse_file(cmu_dir / "05_06.amc").selection
    b = analyse_file(cmu_dir / "05_06.amc").selection
    assert a.keyframes.tolist() == b.keyframes.tolist()
    assert a.keyframes.tolist() == sorted(set(a.keyframes.tolist()))
    assert sorted(a.pick_order.tolist()) == a.keyframes.tolist()


def test_adaptive_count_is_bounded_and_grows_with_length(cmu_dir):
    short = analyse_file(cmu_dir / "09_06.amc").selection   # 141 frames
    long = analyse_file(cmu_dir / "135_06.amc").selection   # 3261 frames
    assert selection.MIN_COUNT <= short.count < long.count <= selection.MAX_COUNT
    assert short.auto_count and long.auto_count


def test_defaults_are_in_seconds(cmu_dir):
    a = analyse_file(cmu_dir / "02_01.amc").selection
    b = analyse_file(cmu_dir / "02_01.amc", fps=60).selection
    assert a.delta == pytest.approx(2 * b.delta) and a.gamma == pytest.approx(2 * b.gamma)


def test_jump_keyframes_mark_crouch_takeoff_flight_and_landing(cmu_dir):
    """The paper's jump: the chosen frames include the deepest crouch, take-off, a frame in
    the air and the landing."""
    a = analyse_file(cmu_dir / "13_39.amc")
    events = detect_events(a.poses, a.features)
    tol = int(0.1 * a.clip.fps)
    for kind in ("crouch", "liftoff", "touchdown"):
        chosen = [e for e in events if e.kind == kind]
        assert chosen, kind
        assert score_frames(chosen, a.selection.keyframes, tol)["hits"] == len(chosen), kind
    f = a.features
    lowest_foot = np.minimum(f.column("lfoot_height"), f.column("rfoot_height"))
    assert lowest_foot[a.selection.keyframes].max() > 0.15  # a keyframe with both feet in the air


def test_logical_keyframes_cover_more_events_than_uniform(cmu_dir):
    hits_logical = hits_uniform = 0
    for clip_id in ("13_39", "05_06", "131_04", "61_01", "90_30", "01_01"):
        a = analyse_file(cmu_dir / f"{clip_id}.amc")
        events = detect_events(a.poses, a.features)
        tol = int(0.1 * a.clip.fps)
        hits_logical += score_frames(events, a.selection.keyframes, tol)["hits"]
        hits_uniform += score_frames(events, a.selection.uniform, tol)["hits"]
    assert hits_logical > 1.3 * hits_uniform
