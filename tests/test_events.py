"""The motion-event detector: each kind against ground truth, hysteresis, minimum phase length.

Ground truth for the jump comes from the sample generator's own timing (tools/make_sample.py:
crouch from 0.35 s to its lowest at 0.95 s, take-off at 1.20 s, ballistic flight with the
apex at 1.20 + v/g s, landing at 1.70 s, lowest again at landing + 0.28 s), not from the
detector or from any selection.
"""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf import sample_path
from kaihara_kf.content.contact import detect_support, flight_phases, hysteresis, latch
from kaihara_kf.events import (BODY_KINDS, DEFAULT_THRESHOLDS, GROUPS, KINDS, Event, Thresholds, _debounce,
                               body_events, detect_events, detect_feature_events, event_frames)
from kaihara_kf.features import FEATURE_NAMES
from kaihara_kf.pipeline import analyze_file

FPS = 120.0


@pytest.fixture(scope="module")
def jump():
    a = analyze_file(sample_path("sample_02"))
    return a, detect_events(a.poses, a.features)


def _frames(events, kind, what=None):
    return sorted(e.frame for e in events if e.kind == kind and (what is None or e.what == what))


def test_sample_jump_events_match_the_generators_timing(jump):
    a, events = jump
    g = 9.81
    vy, rise = 2.35, 0.05  # take-off speed, take-off height above landing height (the generator's)
    t_to = 1.20
    t_ld = t_to + (vy + np.sqrt(vy * vy + 2 * g * rise)) / g
    for foot in ("lfoot", "rfoot"):
        (up,) = _frames(events, "liftoff", foot)
        (down,) = _frames(events, "touchdown", foot)
        # the toes leave the floor a little after the push-off ends; both within 0.05 s
        assert 0 <= up / FPS - t_to <= 0.05
        assert abs(down / FPS - t_ld) <= 0.05
    (apex,) = _frames(events, "apex")
    assert abs(apex / FPS - (t_to + vy / g)) <= 1.5 / FPS
    crouch = _frames(events, "crouch")
    assert len(crouch) == 2
    assert abs(crouch[0] / FPS - 0.95) <= 2 / FPS and abs(crouch[1] / FPS - (t_ld + 0.28)) <= 2 / FPS
    # the hips start to drop at 0.35 s (a smooth Hermite start): the onset is where they are 10 %
    # of the way down, and only one, before the take-off (after the landing the touchdown is it)
    (start,) = _frames(events, "crouch_start")
    root = a.poses.point("root")[:, 1]
    top, low = root[:40].max(), root[crouch[0]]
    assert 0.35 < start / FPS < 0.55
    assert root[start] >= top - 0.1 * (top - low) > root[start + 1]
    # the arms swing up past the chest before the take-off and come down before the landing
    for hand in ("lhand", "rhand"):
        assert len(_frames(events, "raise", hand)) == 1 and len(_frames(events, "lower", hand)) == 1
        assert _frames(events, "raise", hand)[0] < up < _frames(events, "lower", hand)[0] < down


def test_events_are_sorted_and_of_known_kinds(cmu_dir):
    for clip in ("02_01", "13_39", "90_30"):
        a = analyze_file(cmu_dir / f"{clip}.amc")
        events = detect_events(a.poses, a.features)
        assert events and [e.frame for e in events] == sorted(e.frame for e in events)
        assert {e.kind for e in events} <= set(KINDS)
        assert all(0 <= e.frame < a.clip.n_frames for e in events)
    assert set(BODY_KINDS) | set(GROUPS["pass"]) | set(GROUPS["chest"]) == set(KINDS)


def test_walks_have_contacts_and_passes_but_no_flight(cmu_dir):
    # 07_05's floor drifts 5.5 cm over the clip: with one floor for the clip and height alone
    # its feet "flew" (an apex and a crouch around it); the local floor and a slow foot see steps
    for clip in ("02_01", "07_05", "16_15"):
        a = analyze_file(cmu_dir / f"{clip}.amc")
        events = detect_events(a.poses, a.features)
        kinds = {e.kind for e in events}
        assert {"touchdown", "liftoff", "pass"} <= kinds, clip
        assert "apex" not in kinds, clip  # one foot is always on the floor
        for foot in ("lfoot", "rfoot"):  # a touch-down of each foot every stride (07_05 is slow: 1.6 s)
            downs = np.diff(_frames(events, "touchdown", foot)) / a.clip.fps
            assert downs.size >= 2 and np.all((downs > 0.7) & (downs < 2.0)), (clip, foot, downs)


def test_runs_and_jumps_have_one_apex_in_each_ballistic_flight(cmu_dir):
    """A run's strides and a jump are airborne: an apex inside each flight phase, at its highest hips."""
    for clip, flights in (("09_06", 3), ("16_35", 3), ("02_03", 3), ("13_39", 1), ("01_01", 10)):
        a = analyze_file(cmu_dir / f"{clip}.amc")
        events = detect_events(a.poses, a.features)
        phases = detect_support(a.poses).flights
        apex = _frames(events, "apex")
        assert len(phases) == len(apex) == flights, (clip, phases, apex)
        root = a.poses.point("root")[:, 1]
        for (start, stop), top in zip(phases, apex):
            assert start < top < stop and root[top] == root[start:stop].max(), clip
            # the phase begins with the feet lifting off and ends with a foot touching down
            assert start in _frames(events, "liftoff") and stop in _frames(events, "touchdown"), clip


def test_the_events_and_the_content_tags_count_the_same_flights(cmu_dir):
    """One definition: on every CMU clip the sheet's apexes are the gallery's flights, one each."""
    from kaihara_kf.content import describe

    for amc in sorted(cmu_dir.glob("*.amc")):
        a = analyze_file(amc, method="uniform")
        apex = _frames(detect_events(a.poses, a.features), "apex")
        tags = describe(a).tags
        assert len(apex) == tags.measures["flights"], amc.stem
        assert ("flight" in tags) == bool(apex), amc.stem


def test_hands_on_the_floor_are_contacts(cmu_dir):
    """05_06 starts with a cartwheel-like move (a hand planted, pivoting); the sample bends down
    with both hands on the floor (tools/make_sample.py)."""
    a = analyze_file(cmu_dir / "05_06.amc")
    events = detect_events(a.poses, a.features)
    hands = [e for e in events if e.what in ("lhand", "rhand") and e.kind in ("touchdown", "liftoff")]
    assert hands and hands[0].kind == "touchdown" and hands[0].frame / a.clip.fps < 2.0, hands
    a = analyze_file(sample_path("sample_03"))
    events = detect_events(a.poses, a.features)
    for hand in ("lhand", "rhand"):
        (down,), (up,) = _frames(events, "touchdown", hand), _frames(events, "liftoff", hand)
        assert a.poses.point(hand)[down:up, 1].max() - a.poses.point(hand)[:, 1].min() < 0.14
    assert not _frames(events, "apex")


def _parabola_phase(accel_g: float, n: int = 300, a: int = 100, b: int = 160) -> np.ndarray:
    """Hips at 1 m, a free-fall-like arc of ``accel_g`` between frames a and b (rising, then falling)."""
    t = (np.arange(n) - (a + b - 1) / 2) / FPS
    y = np.ones(n)
    inside = slice(a, b)
    y[inside] += -0.5 * accel_g * 9.81 * (t[inside] ** 2 - t[a] ** 2)
    return y


def test_a_flight_is_a_ballistic_phase_between_two_contacts():
    touching = np.ones(300, dtype=bool)
    touching[100:160] = False
    for g, is_flight in ((1.0, True), (0.6, True), (1.4, True), (0.0, False), (0.3, False), (2.0, False),
                         (-1.0, False)):
        got = flight_phases(touching, _parabola_phase(g), FPS)
        assert (got.tolist() == [[100, 160]]) == is_flight, g
    # nothing touches from the clip's start, or up to its end: not known to be a flight
    early, late = touching.copy(), touching.copy()
    early[:160] = False
    late[100:] = False
    assert flight_phases(early, _parabola_phase(1.0), FPS).size == 0
    assert flight_phases(late, _parabola_phase(1.0), FPS).size == 0
    # shorter than min_phase_s (or three frames): no flight, however it falls
    short = np.ones(300, dtype=bool)
    short[100:105] = False
    assert flight_phases(short, _parabola_phase(1.0, a=100, b=105), FPS).size == 0
    # several phases at once, each judged on its own
    two = touching.copy()
    two[200:240] = False
    y = _parabola_phase(1.0) + _parabola_phase(0.0, a=200, b=240) - 1.0
    assert flight_phases(two, y, FPS).tolist() == [[100, 160]]


def test_a_foot_touches_when_low_and_slow():
    """Latch: down when some point is low and slow, up when every point is high or fast."""
    on, off = np.zeros(10, dtype=bool), np.zeros(10, dtype=bool)
    on[[2, 7]] = True
    off[[4]] = True
    assert latch(on, off, False).tolist() == [0, 0, 1, 1, 0, 0, 0, 1, 1, 1]
    assert latch(np.zeros(3, dtype=bool), np.zeros(3, dtype=bool), True).tolist() == [1, 1, 1]
    np.testing.assert_array_equal(hysteresis(np.array([0.2, 0.09, 0.12, 0.15, 0.12]), 0.10, 0.14),
                                  [False, True, True, False, False])


def test_running_flights_have_an_apex_and_a_stance_crouch_between_them(cmu_dir):
    a = analyze_file(cmu_dir / "16_35.amc")  # a run: flight phases between the steps
    events = detect_events(a.poses, a.features)
    apex, crouch = _frames(events, "apex"), _frames(events, "crouch")
    assert len(apex) >= 2
    root = a.poses.point("root")[:, 1]
    for a0, a1 in zip(apex, apex[1:]):  # between two flights the hips are lowest in the stance
        inside = [c for c in crouch if a0 < c < a1]
        assert len(inside) == 1 and root[inside[0]] == pytest.approx(root[a0:a1].min())


def _features(n: int, **columns) -> np.ndarray:
    values = np.zeros((n, len(FEATURE_NAMES)))
    values[:, [FEATURE_NAMES.index(k) for k in ("lhand_height", "rhand_height")]] = 1.0  # hands in the air
    for name, col in columns.items():
        values[:, FEATURE_NAMES.index(name)] = col
    return values


def test_noise_inside_the_hysteresis_band_makes_no_events():
    rng = np.random.default_rng(0)
    n = 600
    on, off = DEFAULT_THRESHOLDS.height_only_foot_on_m, DEFAULT_THRESHOLDS.height_only_foot_off_m
    hover = (on + off) / 2 + rng.uniform(-0.4, 0.4, n) * (off - on)  # never below on nor above off
    assert detect_feature_events(_features(n, lfoot_height=hover), FPS) == []
    # a clean lift with noise larger than the band's half-width: one lift-off, one touch-down
    step = np.where((np.arange(n) > 200) & (np.arange(n) < 400), 0.3, 0.0) + rng.normal(0, 0.01, n)
    events = detect_feature_events(_features(n, lfoot_height=step), FPS)
    assert [(e.kind, e.what) for e in events] == [("liftoff", "lfoot"), ("touchdown", "lfoot")]
    assert abs(events[0].frame - 201) <= 2 and abs(events[1].frame - 400) <= 2


def test_a_phase_shorter_than_the_minimum_is_not_an_event():
    n = 400
    short = int(DEFAULT_THRESHOLDS.min_phase_s * FPS) - 1
    blip = np.zeros(n)
    blip[100:100 + short] = 0.3
    assert detect_feature_events(_features(n, lfoot_height=blip), FPS) == []
    blip[100:100 + short + 2] = 0.3
    assert len(detect_feature_events(_features(n, lfoot_height=blip), FPS)) == 2


def test_raise_lower_and_pass_from_the_signed_features():
    n = 264  # 2.2 s of a cosine with a 2 s period, 0.2 m either side of the plane
    wave = 0.2 * np.cos(np.pi * np.arange(n) / FPS)
    events = detect_feature_events(_features(n, lhand_above_chest=wave, rtoes_front_of_lleg=-wave), FPS)
    got = [(e.kind, e.what, e.frame) for e in events]
    cross = np.arcsin(0.03 / 0.2) / np.pi  # the band's edges (±3 cm) are crossed this long after the zero
    expect = [("pass", "rfoot", 0.5 + cross), ("lower", "lhand", 0.5 + cross),
              ("pass", "rfoot", 1.5 + cross), ("raise", "lhand", 1.5 + cross)]
    assert [g[:2] for g in got] == [e[:2] for e in expect]
    for (_, _, frame), (_, _, t) in zip(got, expect):
        assert abs(frame / FPS - t) <= 1.5 / FPS
    assert not {"apex", "crouch", "crouch_start"} & {e.kind for e in events}  # no hips: no flight, no crouch


def test_other_thresholds_move_or_drop_events_but_keep_the_definitions(cmu_dir):
    a = analyze_file(cmu_dir / "13_39.amc")
    # a foot's lift-off is decided by height or speed, whichever comes first: move both
    strict = Thresholds(foot_on_m=0.03, foot_off_m=0.16, foot_slow_m_s=0.3, foot_fast_m_s=1.5, min_phase_s=0.1)
    base = detect_events(a.poses, a.features)
    other = detect_events(a.poses, a.features, strict)
    up = [_frames(ev, "liftoff", "lfoot")[0] for ev in (base, other)]
    down = [_frames(ev, "touchdown", "lfoot")[0] for ev in (base, other)]
    # lifted only above 16 cm or faster than 1.5 m/s: later; down only below 3 cm and slower
    # than 0.3 m/s: later too; the same single flight
    assert up[1] > up[0] and down[1] > down[0]
    assert len(_frames(other, "apex")) == 1 and abs(_frames(base, "apex")[0] - _frames(other, "apex")[0]) <= 1


def test_debounce_is_the_left_to_right_merge():
    def sequential(state, min_len):
        state = state.copy()
        change = np.flatnonzero(np.diff(state.astype(np.int8))) + 1
        bounds = np.concatenate(([0], change, [state.size]))
        for a, b in zip(bounds[:-1], bounds[1:]):
            if b - a < min_len and a > 0 and b < state.size:
                state[a:b] = state[a - 1]
        return state

    rng = np.random.default_rng(1)
    for _ in range(500):
        s = rng.random(int(rng.integers(1, 80))) < rng.uniform(0.1, 0.9)
        m = int(rng.integers(1, 7))
        np.testing.assert_array_equal(_debounce(s, m), sequential(s, m))


def test_event_frames_and_body_flags():
    events = [Event(30, "pass", "lhand"), Event(10, "liftoff", "lfoot"), Event(20, "apex", "body")]
    assert event_frames(events).tolist() == [10, 20, 30]
    assert body_events(events).tolist() == [True, True, False]
    assert event_frames(np.array([5, 1])).tolist() == [1, 5] and body_events([5, 1]).tolist() == [True, True]
    assert event_frames([]).size == 0
