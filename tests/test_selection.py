"""Keyframe selection: the paper's formulas, the baseline, the adaptive count, and event scores."""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf import selection
from kaihara_kf.errors import UsageError
from kaihara_kf.events import detect_events, detect_feature_events, score_frames
from kaihara_kf.pipeline import analyze_file
from kaihara_kf.selection import greedy_keyframes, select_keyframes, smooth, uniform_frames


def detect_events_of_features(values):
    return detect_feature_events(values, 120.0)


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
    a = analyze_file(cmu_dir / "05_06.amc").selection
    b = analyze_file(cmu_dir / "05_06.amc").selection
    assert a.keyframes.tolist() == b.keyframes.tolist()
    assert a.keyframes.tolist() == sorted(set(a.keyframes.tolist()))
    assert sorted(a.pick_order.tolist()) == a.keyframes.tolist()


def test_adaptive_count_is_bounded_and_grows_with_length(cmu_dir):
    short = analyze_file(cmu_dir / "09_06.amc").selection   # 141 frames
    long = analyze_file(cmu_dir / "135_06.amc").selection   # 3261 frames
    assert selection.MIN_COUNT <= short.count < long.count <= selection.MAX_COUNT
    assert short.auto_count and long.auto_count


def test_defaults_are_in_seconds(cmu_dir):
    a = analyze_file(cmu_dir / "02_01.amc").selection
    b = analyze_file(cmu_dir / "02_01.amc", fps=60).selection
    assert a.delta == pytest.approx(2 * b.delta) and a.gamma == pytest.approx(2 * b.gamma)


def test_jump_keyframes_mark_crouch_takeoff_flight_and_landing(cmu_dir):
    """The paper's jump: the chosen frames include the deepest crouch, take-off, a frame in
    the air and the landing."""
    a = analyze_file(cmu_dir / "13_39.amc")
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
        a = analyze_file(cmu_dir / f"{clip_id}.amc")
        events = detect_events(a.poses, a.features)
        tol = int(0.1 * a.clip.fps)
        hits_logical += score_frames(events, a.selection.keyframes, tol)["hits"]
        hits_uniform += score_frames(events, a.selection.uniform, tol)["hits"]
    assert hits_logical > 1.3 * hits_uniform


# --- methods, the cover programme, ignore, robustness ------------------------------------

from dataclasses import replace  # noqa: E402

from kaihara_kf.pipeline import analyze, keyframes_report, load_clip  # noqa: E402
from kaihara_kf.selection import interpolation, interpolation_error, logical_moments  # noqa: E402
from kaihara_kf.selection.interpolation import PrefixSums  # noqa: E402


def test_methods_are_registered_and_recorded():
    assert selection.DEFAULT_METHOD == "logical"
    assert {"logical", "cover", "kaihara", "uniform"} <= set(selection.METHODS)
    assert tuple(selection.SELECTORS) == selection.METHODS and all(map(callable, selection.SELECTORS.values()))
    C = np.cumsum(np.random.default_rng(1).normal(size=(200, 17)), axis=0) * 0.01
    for m in selection.METHODS:
        sel = select_keyframes(C, method=m, count=6)
        assert sel.method == m and sel.count == 6
        assert np.all(np.isfinite(sel.score)) and sel.score.shape == (200,)
    assert select_keyframes(C).method == "logical"
    with pytest.raises(UsageError) as err:
        select_keyframes(C, method="nope")
    assert err.value.option == "method" and "--" not in str(err.value)


def test_kaihara_by_name_is_the_spec_loop(cmu_dir):
    a = analyze_file(cmu_dir / "05_06.amc", method="kaihara")
    fps = a.clip.fps
    picks, d = greedy_keyframes(a.features.values, smooth(a.features.values, 0.15 * fps), 0.10 * fps, a.selection.count)
    assert a.selection.pick_order.tolist() == picks.tolist()
    np.testing.assert_array_equal(a.selection.score, d)  # the strip shows d(p) for kaihara


@pytest.mark.parametrize("chunk", [32_768, 7])
def test_span_errors_match_the_direct_sum(chunk, monkeypatch):
    # chunk 7: the prefix sums are built over many chunks (as on long clips)
    monkeypatch.setattr(interpolation, "CHUNK", chunk)
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.normal(size=(70, 6)), axis=0)
    w = np.ones(70)
    w[10:14] = 0.0
    sums = PrefixSums(x, w)
    a = np.array([0, 3, 9, 20, 0, 40])
    b = np.array([5, 30, 15, 69, 69, 41])
    got = sums.span(a, b)
    for k in range(a.size):
        t = np.arange(a[k] + 1, b[k])
        line = x[a[k]] + (t - a[k])[:, None] / (b[k] - a[k]) * (x[b[k]] - x[a[k]])
        assert got[k] == pytest.approx(float(np.sum(w[t, None] * (x[t] - line) ** 2)), rel=1e-9, abs=1e-9)
    head, tail = sums.held(np.array([25]))
    assert head[0] == pytest.approx(float(np.sum(w[:25, None] * (x[:25] - x[25]) ** 2)), rel=1e-9)
    assert tail[0] == pytest.approx(float(np.sum(w[26:, None] * (x[26:] - x[25]) ** 2)), rel=1e-9)


def test_default_score_is_the_interpolation_error_it_minimises(cmu_dir):
    from kaihara_kf.pipeline import body_relative_positions

    a = analyze_file(cmu_dir / "13_39.amc")
    rel = body_relative_positions(a.poses)
    assert rel.shape[1] == int(a.poses.body.sum()) < a.poses.positions.shape[1]  # no finger tips
    k = a.selection.keyframes
    np.testing.assert_allclose(a.selection.score, interpolation_error(rel, k))
    assert np.all(a.selection.score[k] < 1e-12)  # the keyframes themselves are exact
    # literal per-frame check at one frame between two keyframes
    f = (k[2] + k[3]) // 2
    u = (f - k[2]) / (k[3] - k[2])
    rec = rel[k[2]] + u * (rel[k[3]] - rel[k[2]])
    assert a.selection.score[f] == pytest.approx(np.sqrt(np.mean(np.sum((rel[f] - rec) ** 2, axis=1))))


def test_logical_moments_mark_feature_changes(cmu_dir):
    a = analyze_file(cmu_dir / "13_39.amc")
    mo = logical_moments(a.features.values)
    events = detect_events(a.poses, a.features)
    tol = int(0.1 * a.clip.fps)
    touch = [e for e in events if e.kind in ("touchdown", "liftoff")]
    assert touch and score_frames(touch, mo, tol)["hits"] == len(touch)
    assert logical_moments(np.zeros((50, 3))).size == 0  # other columns: no moments


@pytest.mark.parametrize("method", ["logical", "cover", "kaihara", "uniform"])
def test_ignored_frames_are_never_chosen(cmu_dir, method):
    a = analyze_file(cmu_dir / "02_01.amc")
    rel = a.poses.positions - a.poses.point("root")[:, None, :]
    n = a.clip.n_frames
    ignore = np.zeros(n, dtype=bool)
    ignore[:60] = True  # e.g. a calibration T-pose at the start
    ignore[200:210] = True
    events = detect_events(a.poses, a.features)  # some fall in the ignored frames
    assert any(ignore[e.frame] for e in events)
    for count in (None, 8):
        sel = select_keyframes(a.features.values, fps=a.clip.fps, method=method, positions=rel, ignore=ignore,
                               count=count, events=events)
        assert not ignore[sel.keyframes].any() and not ignore[sel.uniform].any()
        assert np.all(sel.score[ignore] == 0.0) and np.all(np.isfinite(sel.score))
        assert sel.keyframes.min() < 60 + n / sel.count * 1.5 or method == "kaihara"
    with pytest.raises(UsageError):
        select_keyframes(a.features.values, method=method, ignore=np.ones(n, dtype=bool))
    with pytest.raises(UsageError):
        select_keyframes(a.features.values, method=method, ignore=np.ones(n - 1, dtype=bool))


def test_kaihara_without_ignore_mask_is_unchanged(cmu_dir):
    a = analyze_file(cmu_dir / "61_01.amc", method="kaihara")
    b = select_keyframes(a.features.values, fps=a.clip.fps, method="kaihara",
                         ignore=np.zeros(a.clip.n_frames, dtype=bool))
    assert a.selection.pick_order.tolist() == b.pick_order.tolist()


def test_still_clip_gets_one_keyframe_and_a_warning(cmu_dir):
    clip = load_clip(cmu_dir / "02_01.amc")
    still = replace(clip, values=np.repeat(clip.values[100:101], 240, axis=0))
    for method in ("logical", "cover", "uniform"):
        a = analyze(still, method=method)
        assert a.selection.count == 1
        assert a.selection.warnings and "no motion" in a.selection.warnings[0]
        report = keyframes_report(a)
        assert any("no motion" in w for w in report["warnings"])
        assert report["params"]["method"] == method
    moving = analyze(clip)
    assert not moving.selection.warnings and moving.selection.count > 1


def test_bad_input_is_a_usage_error():
    C = np.cumsum(np.random.default_rng(4).normal(size=(100, 17)), axis=0)
    bad = C.copy()
    bad[5, 3] = np.nan
    for kwargs in (dict(values=bad), dict(values=C, positions=np.zeros((99, 4, 3))),
                   dict(values=C, positions=np.full((100, 4, 3), np.inf)), dict(values=C, fps=0.0),
                   dict(values=C, gamma=float("inf"))):
        values = kwargs.pop("values")
        with pytest.raises(UsageError):
            select_keyframes(values, **kwargs)


@pytest.mark.parametrize("width", [0.5, 7.3, 100_000.0])
def test_extreme_widths_stay_finite(width):
    C = np.cumsum(np.random.default_rng(6).normal(size=(400, 17)), axis=0)
    for method in selection.METHODS:
        sel = select_keyframes(C, delta=width, gamma=width, method=method)
        assert np.all(np.isfinite(sel.score)) and 1 <= sel.count <= selection.MAX_COUNT
        assert sel.keyframes.tolist() == sorted(set(sel.keyframes.tolist()))


def test_wide_smoothing_by_fft_matches_the_formula():
    C = np.random.default_rng(7).normal(size=(3000, 17))
    delta = 1200.0  # 3000 × 2401 × 17 multiply-adds: past the direct path's limit
    i = np.arange(3000)
    w = np.exp(-((i[:, None] - i[None, :]) ** 2) / delta**2) * (np.abs(i[:, None] - i[None, :]) <= delta)
    expected = (w @ C) / w.sum(axis=1)[:, None]
    np.testing.assert_allclose(smooth(C, delta), expected, atol=1e-9)


def test_every_method_names_its_score():
    assert set(selection.SCORE_LABELS) == set(selection.METHODS)


@pytest.mark.parametrize("method", ["logical", "cover"])
def test_beyond_the_programme_count_is_evenly_spaced_with_a_warning(method):
    C = np.cumsum(np.random.default_rng(8).normal(size=(3000, 17)), axis=0) * 0.01
    n = selection.MAX_PROGRAMME_COUNT + 1
    sel = select_keyframes(C, count=n, method=method)
    assert sel.count == n and sel.keyframes.tolist() == uniform_frames(3000, n).tolist()
    assert sel.warnings and "evenly spaced" in sel.warnings[0] and method in sel.warnings[0]


def test_cover_optimum_on_a_small_clip_matches_brute_force():
    """With no moments the programme is the exact optimum over its candidates under the
    gap, end and separation constraints; on a short clip every frame is a candidate."""
    from itertools import combinations

    rng = np.random.default_rng(9)
    x = np.cumsum(rng.normal(size=(16, 2, 3)), axis=0)
    count = 2 * 2  # 4 keyframes: spacing 4 frames, grid every frame
    keys = selection.cover_keyframes(x, count, fps=80.0)  # keyframes at least 0.05 s = 4 frames apart
    spacing = 16 / count

    def sse(k):
        return float(np.sum(interpolation_error(x, np.array(k)) ** 2))

    ok = [k for k in combinations(range(16), count)
          if np.diff(k).max() <= 3 * spacing and k[0] <= 1.5 * spacing and 15 - k[-1] <= 1.5 * spacing
          and np.diff(k).min() >= 4]
    best = min(ok, key=sse)
    assert min(combinations(range(16), count), key=sse) not in ok  # the separation constrains here
    assert np.diff(keys).min() >= 4
    assert sse(keys) == pytest.approx(sse(best), rel=1e-9)


def test_widths_given_to_a_method_that_ignores_them_are_reported():
    C = np.cumsum(np.random.default_rng(10).normal(size=(300, 17)), axis=0) * 0.01
    assert any("kaihara method only" in w for w in select_keyframes(C, delta=9.0).warnings)
    assert not select_keyframes(C).warnings
    assert not select_keyframes(C, delta=9.0, method="kaihara").warnings


@pytest.mark.slow
@pytest.mark.parametrize("method", ["logical", "cover"])
def test_a_long_clip_runs_in_bounded_memory(method):
    """200k frames: the programme's memory beyond the inputs stays linear with a small constant.

    Before, the span table and candidate set grew with frames x moments (and (F, D) float64
    prefix-sum tables and float64 (F, P, 3) temporaries were built per check); here the peak
    of what the selection allocates must stay within a few times the positions' size.
    """
    import tracemalloc

    n, p = 200_000, 4
    t = np.arange(n) / 120.0
    rng = np.random.default_rng(5)
    phase = rng.uniform(0, 2 * np.pi, size=(1, p, 3))
    positions = 0.3 * np.sin(2 * np.pi * 0.7 * t[:, None, None] + phase) + 0.05 * np.sin(0.01 * t)[:, None, None]
    values = np.zeros((n, 17))
    # front/back and height features that flip often: many logical moments (thousands of peaks)
    from kaihara_kf.features import FEATURE_NAMES

    signed = ("lhand_front_of_body", "rhand_front_of_body", "lhand_above_chest", "rhand_above_chest",
              "ltoes_front_of_rleg", "rtoes_front_of_lleg")
    for k, name in enumerate(signed):
        values[:, FEATURE_NAMES.index(name)] = 0.1 * np.sin(2 * np.pi * 1.3 * t + k)
    for k, name in enumerate(("lhand_height", "rhand_height", "lfoot_height", "rfoot_height")):
        values[:, FEATURE_NAMES.index(name)] = 0.05 + 0.05 * np.sin(2 * np.pi * 0.9 * t + k)
    assert selection.logical_moments(values).size > 1000
    events = detect_events_of_features(values)  # outside the traced part, as the pipeline does
    assert len(events) > 1000
    tracemalloc.start()
    try:
        sel = select_keyframes(values, fps=120.0, positions=positions, method=method, events=events)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert sel.method == method and sel.keyframes.size == selection.MAX_COUNT
    assert np.diff(sel.keyframes).min() >= 0.05 * 120
    assert np.all(np.diff(sel.keyframes) > 0)
    assert sel.score.shape == (n,)
    # positions are 19 MB; the previous code peaked at far more than 4x that (F x D tables,
    # float64 (F, P, 3) copies, a band table growing with moments squared)
    assert peak < 4 * positions.nbytes, f"peak {peak / 1e6:.0f} MB"


def test_the_default_ranks_its_keyframes_so_a_card_still_covers_the_clip(cmu_dir):
    """The card and capped strips show the first six of pick_order: they must span the motion."""
    from kaihara_kf.pipeline import body_relative_positions

    for clip in ("01_01", "05_06", "02_01"):
        a = analyze_file(cmu_dir / f"{clip}.amc")
        sel = a.selection
        assert sorted(sel.pick_order.tolist()) == sel.keyframes.tolist()
        top = np.sort(sel.pick_order[:6])
        # (01_01's six span 49 % of its keyframes' range since contact is low and slow: its
        # middle jumps reconstruct most; 05_06 86 %, 02_01 100 %)
        assert top[-1] - top[0] >= 0.45 * (sel.keyframes[-1] - sel.keyframes[0]), (clip, top, sel.keyframes)
        # Each prefix reconstructs the clip better than the next shorter one.
        rel = body_relative_positions(a.poses)
        errs = [interpolation_error(rel, np.sort(sel.pick_order[:k])).mean() for k in (2, 4, 6, 12)]
        assert all(e1 >= e2 for e1, e2 in zip(errs, errs[1:])), (clip, errs)
