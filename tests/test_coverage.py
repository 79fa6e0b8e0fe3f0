"""The default selection shows the events and covers every CMU clip (issues 10 and 19).

On every clip in ``../shared/data/cmu/``, at the events' own count (as many keyframes as
detected events), at the adaptive count and at three keyframes per second, against evenly
spaced frames of the same count:

* mean root-relative joint error of linear interpolation between keyframes never worse
  (the default's guarantee) and, at the events' count, 0.85× or better on average;
* no gap between consecutive keyframes over 3 even spacings, first and last keyframe
  within 1.5 spacings of the clip's ends, no two keyframes closer than 0.05 s;
* events (``events.py``) hit at ±0.1 s: 90 % at the events' count; clearly more than
  evenly spaced frames at the adaptive count and at three per second.

The interpolation error is computed here, frame by frame, independently of the library's own.
``cover`` (0.2.0's default, kept by name) is held to its own targets of issue 10.
"""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf import selection
from kaihara_kf.events import detect_events, score_frames
from kaihara_kf.pipeline import body_relative_positions


def _joint_error(rel, keys):
    """Mean over frames and joints of |joint − linear interpolation| (metres), frame by frame."""
    keys = sorted(int(k) for k in keys)
    total = 0.0
    for f in range(rel.shape[0]):
        if f <= keys[0]:
            rec = rel[keys[0]]
        elif f >= keys[-1]:
            rec = rel[keys[-1]]
        else:
            i = int(np.searchsorted(keys, f, side="right")) - 1
            a, b = keys[i], keys[i + 1]
            rec = rel[a] + (f - a) / (b - a) * (rel[b] - rel[a])
        total += float(np.linalg.norm(rel[f] - rec, axis=1).mean())
    return total / rel.shape[0]


@pytest.fixture(scope="module")
def clips(cmu_dir, analysis_of):
    out = []
    for amc in sorted(cmu_dir.glob("*.amc")):
        a = analysis_of(amc)
        out.append((amc.stem, a, detect_events(a.poses, a.features)))
    assert len(out) >= 19
    return out


def _measure(clips, count_rule, method=None):
    rows = []
    for name, a, events in clips:
        n, fps = a.clip.n_frames, a.clip.fps
        rel = body_relative_positions(a.poses)
        count = count_rule(n, fps, events)
        sel = a.selection if count is None and method is None else selection.select_keyframes(
            a.features.values, count=count, fps=fps, positions=rel, events=events, method=method)
        assert sel.method == (method or selection.DEFAULT_METHOD)
        even = selection.uniform_frames(n, sel.count)
        tol = int(round(0.1 * fps))
        keys = np.sort(sel.keyframes)
        spacing = n / keys.size
        rows.append(dict(
            name=name, ratio=_joint_error(rel, keys) / _joint_error(rel, even),
            gap=float(np.diff(keys).max()) / spacing, first=keys[0] / spacing, last=(n - 1 - keys[-1]) / spacing,
            closest=float(np.diff(keys).min()) / fps,
            hits=score_frames(events, keys, tol)["hits"], even_hits=score_frames(events, even, tol)["hits"],
            events=len(events)))
    return rows


def _check(rows, *, min_hit, over_even=0.0, mean_ratio=1.0, min_gap_s=0.05, min_clip_hit=0.0):
    for r in rows:
        assert r["ratio"] <= 1.0 + 1e-6, r
        assert r["gap"] <= 3.0, r
        assert r["first"] <= 1.5 and r["last"] <= 1.5, r
        assert r["closest"] >= min_gap_s - 1e-9, r
    assert np.mean([r["ratio"] for r in rows]) <= mean_ratio
    events = sum(r["events"] for r in rows)
    hit = sum(r["hits"] for r in rows) / events
    even = sum(r["even_hits"] for r in rows) / events
    assert hit >= min_hit and hit >= even + over_even, (hit, even)
    per_clip = np.mean([r["hits"] / r["events"] for r in rows if r["events"]])
    assert per_clip >= min_clip_hit, per_clip


def test_at_the_events_count_every_event_is_shown_and_the_clip_covered(clips):
    # issue 19's targets: ≥ 90 % of events hit on average, error ≤ 1.0× evenly spaced on every
    # clip and ≤ 0.85× on average
    _check(_measure(clips, lambda n, fps, events: len(events)), min_hit=0.9, mean_ratio=0.85)


def test_adaptive_count_shows_the_events_and_covers(clips):
    # the paper's method at its adaptive count hits 46 % of these events, evenly spaced frames 36 %.
    # All events pooled, the long clips held at the cap of 24 keyframes weigh most, and since
    # contact is low *and* slow on a local floor they have up to 90 % more events (the salsas'
    # low steps, 17_10's boxer hops: 207 -> 389), so the pooled rate is 64 % (75 % with the
    # earlier height-only contacts); per clip it is 85 % (87 %).
    _check(_measure(clips, lambda n, fps, events: None), min_hit=0.6, over_even=0.25, min_clip_hit=0.8)


def test_three_per_second_shows_the_events_and_covers(clips):
    _check(_measure(clips, lambda n, fps, events: int(min(selection.MAX_COUNT, max(3, round(3 * n / fps))))),
           min_hit=0.6, over_even=0.2)


def test_cover_keeps_its_own_targets(clips):
    """0.2.0's default: never worse than evenly spaced, 0.9× on average, 10 points more events.

    ``cover`` is rewarded at flips of the features, whose foot heights stand on one floor: it
    matched the earlier height-only contacts by construction (15 points over evenly spaced
    frames) and matches the low-and-slow contacts less (pooled 50 %, evenly spaced 36 %)."""
    rows = _measure(clips, lambda n, fps, events: None, method="cover")
    _check(rows, min_hit=0.45, over_even=0.1, mean_ratio=0.9)


def test_the_issue_clips_get_keyframes_in_every_phase(clips):
    """05_06 had none after 4.5 s of 7.4 s, 90_30 none in its first 4.3 s (the paper's loop)."""
    by = {name: a for name, a, _ in clips}
    k = by["05_06"].selection.keyframes / by["05_06"].clip.fps
    assert k.max() > 6.5
    k = by["90_30"].selection.keyframes / by["90_30"].clip.fps
    assert k.min() < 1.5
