"""The default method, ``logical``: events first, the clip covered, a count a person reads (issue 19)."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest

from kaihara_kf import sample_path, selection
from kaihara_kf.events import BODY_KINDS, detect_events, detect_feature_events, score_frames
from kaihara_kf.pipeline import analyze_file, body_relative_positions
from kaihara_kf.selection import importance_order, interpolation_error, logical_keyframes, select_keyframes
from kaihara_kf.selection import logical as logical_method
from kaihara_kf.selection.count import moment_frames

# The held-out detector of benchmarks/score_events.py: the same definitions, other constants.
from kaihara_kf.events import Thresholds

HELD_OUT = Thresholds(foot_on_m=0.08, foot_off_m=0.12, foot_slow_m_s=0.5, foot_fast_m_s=0.8, hand_on_m=0.08,
                      hand_off_m=0.12, pass_m=0.05, min_phase_s=0.1, flight_low_g=0.6, flight_high_g=1.4,
                      crouch_drop_m=0.10, dip_m=0.05, onset_fraction=0.2, crouch_window_s=1.0)


def _mean_error(rel, keys):
    """Mean over frames and points of |point − its linear interpolation|, span by span (metres)."""
    keys = np.sort(np.asarray(keys))
    total = np.linalg.norm(rel[:keys[0]] - rel[keys[0]], axis=2).sum()
    total += np.linalg.norm(rel[keys[-1] + 1:] - rel[keys[-1]], axis=2).sum()
    for a, b in zip(keys[:-1], keys[1:]):
        u = (np.arange(a, b) - a)[:, None, None] / (b - a)
        total += np.linalg.norm(rel[a:b] - (rel[a] + u * (rel[b] - rel[a])), axis=2).sum()
    return total / (rel.shape[0] * rel.shape[1])


def _near(keys, frame, fps, tol_s=0.1):
    return np.min(np.abs(np.asarray(keys) - frame)) <= round(tol_s * fps)


@pytest.fixture(scope="module")
def sample_jump():
    a = analyze_file(sample_path("sample_02"))
    return a, detect_events(a.poses, a.features)


def test_the_walk_is_not_the_evenly_spaced_grid(cmu_dir):
    """02_01 got exactly frames 13, 39, 65, 92, … (the paper's comparison row) by the old default."""
    a = analyze_file(cmu_dir / "02_01.amc")
    sel = a.selection
    assert sel.method == "logical"
    grid = selection.uniform_frames(a.clip.n_frames, sel.count)
    off_grid = np.min(np.abs(sel.keyframes[:, None] - grid[None, :]), axis=1)
    assert np.sum(off_grid >= 4) >= sel.count // 2, (sel.keyframes, grid)
    events = detect_events(a.poses, a.features)
    tol = round(0.1 * a.clip.fps)
    assert score_frames(events, sel.keyframes, tol)["hits"] >= 0.9 * len(events)


def test_the_sample_jump_shows_take_off_apex_and_landing_in_at_most_12(sample_jump):
    a, events = sample_jump
    sel = a.selection
    assert sel.auto_count and sel.count <= 12
    fps = a.clip.fps
    for kind in ("liftoff", "apex", "touchdown", "crouch", "crouch_start"):
        frames = [e.frame for e in events if e.kind == kind]
        assert frames, kind
        assert all(_near(sel.keyframes, f, fps) for f in frames), (kind, frames, sel.keyframes)
    # and so does its gallery card (the first six of the ranking)
    card = sel.pick_order[:6]
    for kind in ("liftoff", "apex", "touchdown"):
        assert any(_near(card, e.frame, fps) for e in events if e.kind == kind), (kind, card)


@pytest.mark.slow
def test_no_two_keyframes_closer_than_a_twentieth_of_a_second(cmu_dir, analysis_of):
    for amc in sorted(cmu_dir.glob("*.amc")):
        a = analysis_of(amc)
        events = detect_events(a.poses, a.features)
        rel = body_relative_positions(a.poses)
        for count in (None, len(events), 24):
            sel = a.selection if count is None else select_keyframes(
                a.features.values, count=count, fps=a.clip.fps, positions=rel, events=events)
            assert np.diff(sel.keyframes).min() >= 0.05 * a.clip.fps, (amc.stem, count, sel.keyframes)


@pytest.mark.parametrize("clip", ["02_01", "13_39", "01_01"])  # a walk, a jump, a long mixed clip
def test_event_and_error_targets_at_the_events_count(cmu_dir, clip, analysis_of):
    """≥ 90 % of the events within ±0.1 s (also of a detector with other thresholds), error no
    worse than evenly spaced frames of the same count."""
    a = analysis_of(cmu_dir / f"{clip}.amc")
    events = detect_events(a.poses, a.features)
    rel = body_relative_positions(a.poses)
    sel = select_keyframes(a.features.values, count=len(events), fps=a.clip.fps, positions=rel, events=events)
    tol = round(0.1 * a.clip.fps)
    assert score_frames(events, sel.keyframes, tol)["hit_rate"] >= 0.9
    held_out = detect_events(a.poses, a.features, HELD_OUT)
    assert score_frames(held_out, sel.keyframes, tol)["hit_rate"] >= 0.9
    even = selection.uniform_frames(a.clip.n_frames, sel.count)
    assert _mean_error(rel, sel.keyframes) <= _mean_error(rel, even)


def test_the_three_clips_average_well_under_evenly_spaced(cmu_dir, analysis_of):
    ratios = []
    for clip in ("02_01", "13_39", "01_01"):
        a = analysis_of(cmu_dir / f"{clip}.amc")
        events = detect_events(a.poses, a.features)
        rel = body_relative_positions(a.poses)
        keys = select_keyframes(a.features.values, count=len(events), fps=a.clip.fps, positions=rel,
                                events=events).keyframes
        ratios.append(_mean_error(rel, keys) / _mean_error(rel, selection.uniform_frames(a.clip.n_frames, keys.size)))
    assert np.mean(ratios) <= 0.85, ratios


def test_the_adaptive_count_is_read_at_a_glance(cmu_dir, analysis_of):
    paths = sorted(cmu_dir.glob("*.amc")) + [sample_path(f"sample_0{i}") for i in (1, 2, 3)]
    for path in paths:
        a = analysis_of(path)
        events = detect_events(a.poses, a.features)
        sel = a.selection
        moments = moment_frames([e.frame for e in events], round(0.1 * a.clip.fps))
        assert min(moments.size, selection.MAX_COUNT) <= sel.count <= selection.MAX_COUNT, path
        if len(events) <= 24:
            assert sel.count <= 1.3 * len(events) + 1, (path, sel.count, len(events))
        if moments.size > selection.MAX_COUNT:  # long clips keep the cap
            assert sel.count == selection.MAX_COUNT
    a = analyze_file(cmu_dir / "13_39.amc", count=7)  # a count asked for wins
    assert a.selection.count == 7 and not a.selection.auto_count


def test_events_within_a_tenth_of_a_second_count_once():
    assert moment_frames(np.array([100, 105, 124, 125, 160]), 12).tolist() == [112, 137, 172]
    assert moment_frames(np.array([], dtype=np.int64), 12).size == 0
    assert moment_frames(np.arange(0, 1000, 5), 12, limit=3).size == 3


def test_the_ranking_leads_with_the_events(cmu_dir, sample_jump):
    """Body events (contact, apex, crouch) first, then the other events, then coverage."""
    for a, events in [sample_jump] + [(x, detect_events(x.poses, x.features)) for x in
                                      (analyze_file(cmu_dir / f"{c}.amc") for c in ("02_01", "05_06"))]:
        sel = a.selection
        tol = round(0.1 * a.clip.fps)

        def tier(k):
            near = [e for e in events if abs(e.frame - k) <= tol]
            return 0 if any(e.kind in BODY_KINDS for e in near) else 1 if near else 2

        tiers = [tier(k) for k in sel.pick_order]
        assert tiers == sorted(tiers), tiers
        assert sorted(sel.pick_order.tolist()) == sel.keyframes.tolist()


def test_importance_order_takes_public_types_and_is_the_greedy_drop(cmu_dir):
    a = analyze_file(cmu_dir / "05_06.amc")
    rel = body_relative_positions(a.poses)
    events = detect_events(a.poses, a.features)
    sel = a.selection
    assert importance_order(rel, sel.keyframes, events=events, fps=a.clip.fps).tolist() == sel.pick_order.tolist()
    # without events: drop, one at a time, the keyframe whose loss adds the least error (literally)
    keys = sel.keyframes[:10]

    def sse(k):
        return float(np.sum(interpolation_error(rel, np.array(sorted(k))) ** 2))

    alive, dropped = list(keys), []
    while len(alive) > 1:
        cost = [sse(alive[:i] + alive[i + 1:]) for i in range(len(alive))]
        dropped.append(alive.pop(int(np.argmin(cost))))
    assert importance_order(rel, keys).tolist() == alive + dropped[::-1]


def test_logical_keyframes_is_the_selection(cmu_dir):
    a = analyze_file(cmu_dir / "13_39.amc")
    rel = body_relative_positions(a.poses)
    events = detect_events(a.poses, a.features)
    keys = logical_keyframes(rel, 9, events, fps=a.clip.fps)
    sel = select_keyframes(a.features.values, count=9, fps=a.clip.fps, positions=rel, events=events)
    assert keys.tolist() == sel.keyframes.tolist()


def test_the_programme_is_the_exact_optimum_of_its_objective(monkeypatch):
    """Every frame a candidate (a short clip): the programme's keyframes minimise squared error
    − reward per event shown + distance cost, each event counted once, under the gap, end and
    separation bounds — the objective written out here from its definition."""
    monkeypatch.setattr(logical_method, "ERROR_BOUND", None)
    rng = np.random.default_rng(4)
    n, count, fps = 18, 4, 40.0  # window round(0.1 × 40) = 4 frames, separation ceil(0.05 × 40) = 2
    x = np.cumsum(rng.normal(size=(n, 2, 3)), axis=0)
    events = np.array([2, 3, 9, 15, 16])
    window, sep, spacing = 4, 2, n / count

    def sse(k):
        return float(np.sum(interpolation_error(x, np.array(k)) ** 2))

    scale = sse(selection.uniform_frames(n, count))

    def objective(k):
        d = np.min(np.abs(events[:, None] - np.array(k)[None, :]), axis=1)
        shown = d <= window
        reward = np.sum(logical_method.HIT_REWARD - logical_method.DISTANCE_COST * d[shown] / (window + 1))
        return sse(k) / scale - reward / count

    ok = [k for k in combinations(range(n), count)
          if np.diff(k).max() <= 3 * spacing and k[0] <= 1.5 * spacing and n - 1 - k[-1] <= 1.5 * spacing
          and np.diff(k).min() >= sep]
    best = min(ok, key=objective)
    keys = logical_keyframes(x, count, events, fps=fps)
    assert objective(tuple(keys)) == pytest.approx(objective(best), rel=1e-9, abs=1e-12)
    assert np.diff(keys).min() >= sep


def test_never_worse_than_evenly_spaced_frames(cmu_dir):
    """Where showing every event would reconstruct the clip worse than evenly spaced frames of the
    same count, the reward is lowered until it does not (at worst: evenly spaced frames)."""
    a = analyze_file(cmu_dir / "16_15.amc")
    rel = body_relative_positions(a.poses)
    events = detect_events(a.poses, a.features)
    for count in (6, 12, 20):
        keys = select_keyframes(a.features.values, count=count, fps=a.clip.fps, positions=rel,
                                events=events).keyframes
        even = selection.uniform_frames(a.clip.n_frames, count)
        assert _mean_error(rel, keys) <= _mean_error(rel, even) * (1 + 1e-9)


def test_without_events_the_features_show_them(cmu_dir):
    """A library caller with the features only: contact (from the height curves), passing and the
    chest from the curves. Passing and the chest are the same events as with the poses; contact
    from heights alone is not the detector's (no local floor, no speed), so it is checked against
    the curves' own contacts."""
    a = analyze_file(cmu_dir / "02_01.amc")
    sel = select_keyframes(a.features.values, fps=a.clip.fps)
    assert sel.method == "logical" and 3 <= sel.count <= selection.MAX_COUNT
    tol = round(0.1 * a.clip.fps)
    curves = detect_feature_events(a.features.values, a.clip.fps)
    contact = [e for e in curves if e.kind in ("touchdown", "liftoff")]
    assert contact and score_frames(contact, sel.keyframes, tol)["hit_rate"] >= 0.7
    limbs = [e for e in detect_events(a.poses, a.features) if e.kind in ("pass", "raise", "lower")]
    assert limbs and [e for e in curves if e.kind in ("pass", "raise", "lower")] == limbs
    assert score_frames(limbs, sel.keyframes, tol)["hit_rate"] >= 0.7


def test_a_moving_clip_without_events_gets_one_keyframe_and_says_so():
    """1.3 × 0 events + 1: one keyframe, and a warning that says how to see more."""
    t = np.arange(600) / 120.0
    positions = 0.3 * np.stack([np.sin(t), np.cos(t)], axis=1)[:, :, None] * np.ones((1, 1, 3))
    sel = select_keyframes(np.zeros((600, 17)), positions=positions, events=[])
    assert sel.count == 1 and "no motion events" in sel.warnings[0] and "--" not in sel.warnings[0]
    assert select_keyframes(np.zeros((600, 17)), positions=positions, events=[], count=5).count == 5
