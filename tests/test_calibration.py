"""Calibration frames (issue 28): a rest pose at the start and the lead-in from it into the motion.

The clips are the humanoid of ``tests/_bvh_synth.py`` walking in place at 30 fps, with a
T-pose (its rest pose: every rotation zero, arms out) held for some frames and then blended
linearly into the walk's first frame, as captures that start in a T-pose do.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import _bvh_synth as S
from conftest import run_cli
from kaihara_kf.calibration import calibration_warning, detect_calibration_frames
from kaihara_kf.io import read_motion_bytes
from kaihara_kf.kinematics import forward_kinematics
from kaihara_kf.pipeline import analyze, keyframes_report

WALK = S.walk_values(frames=240)


def _lead_in(hold: int, blend: int, walk: np.ndarray = WALK) -> np.ndarray:
    """``hold`` T-pose frames, then ``blend`` frames from it to the walk's first frame, then the walk."""
    rest = walk[:1].copy()
    rest[:, 3:] = 0.0  # every rotation zero; the root keeps its place
    t = (np.arange(1, blend + 1) / (blend + 1))[:, None]
    return np.vstack([np.repeat(rest, hold, axis=0), (1 - t) * rest + t * walk[:1], walk])


def _clip(values, name="tpose.bvh"):
    return read_motion_bytes(S.humanoid_bvh(values), name)


def _distance_to_walk(clip, frames) -> np.ndarray:
    """Mean body-point distance (m) of each frame to its nearest walk frame."""
    p = forward_kinematics(clip)
    rel = p.positions[:, p.body] - p.positions[:, [p.landmarks["root"]]]
    walk = rel[-len(WALK):]
    return np.array([np.linalg.norm(walk - rel[f], axis=-1).mean(axis=-1).min() for f in frames])


@pytest.mark.parametrize("hold, blend", [(1, 15), (3, 15), (10, 30), (1, 45)])
def test_the_whole_lead_in_is_calibration_and_left_out_of_the_keyframes(hold, blend):
    clip = _clip(_lead_in(hold, blend))
    analysis = analyze(clip)
    report = keyframes_report(analysis)
    n = report["calibration_frames"]
    assert n == analysis.calibration_frames == detect_calibration_frames(clip, forward_kinematics(clip))
    # The rest pose and every blend frame still far (> 5 cm) from the walk's poses; none of the walk.
    far = _distance_to_walk(clip, range(hold + blend)) > 0.05
    assert n == (hold + blend if far.all() else int(np.argmin(far)))
    assert hold + 0.5 * blend <= n <= hold + blend
    assert min(report["keyframes"]) >= n  # the selection leaves the lead-in out
    assert [w for w in report["warnings"] if "calibration" in w] == [
        f"tpose: frames 0-{n - 1} are calibration (a rest pose and the lead-in from it, still far from the "
        "motion's poses): left out of the keyframes"]


def test_before_the_lead_in_counted_its_frames_were_keyframes():
    # What the issue saw: only frame 0 left out, and the T-pose-like blend frames chosen.
    clip = _clip(_lead_in(1, 30))
    analysis = analyze(clip)
    n = analysis.calibration_frames
    assert n > 1
    from kaihara_kf.selection import select_keyframes

    ignore = np.arange(clip.n_frames) < 1
    old = select_keyframes(analysis.features.values, fps=clip.fps, ignore=ignore)
    assert any(1 <= k < n for k in old.keyframes)  # a lead-in frame, were only frame 0 calibration
    assert not any(k < n for k in analysis.selection.keyframes)


def test_a_t_pose_then_the_motion_at_once_is_one_frame():
    clip = _clip(_lead_in(1, 0))
    assert detect_calibration_frames(clip, forward_kinematics(clip)) == 1
    assert calibration_warning("tpose.bvh", 1) == ("tpose.bvh: frame 0 is a calibration pose (rest pose, far from "
                                                   "the motion): left out of the keyframes")


def test_a_motion_that_starts_at_once_has_none():
    assert detect_calibration_frames(_clip(WALK), forward_kinematics(_clip(WALK))) == 0


def test_a_rest_pose_the_motion_returns_to_is_no_calibration():
    # T-pose, a walk, and a T-pose again in the middle: frame 0 is a pose of the motion.
    values = _lead_in(1, 0)
    values = np.vstack([values[:121], np.repeat(values[:1], 20, axis=0), values[121:]])
    clip = _clip(values)
    assert detect_calibration_frames(clip, forward_kinematics(clip)) == 0


def test_the_lead_in_is_at_most_a_quarter_of_the_clip():
    # A lead-in of 65 frames before 100 of walk: past a quarter (41 frames) it is the "motion".
    clip = _clip(_lead_in(5, 60, walk=WALK[:100]))
    assert 5 <= detect_calibration_frames(clip, forward_kinematics(clip)) <= clip.n_frames // 4


def test_sidecar_and_inspect_report_the_range(tmp_path):
    path = tmp_path / "tpose.bvh"
    path.write_bytes(S.humanoid_bvh(_lead_in(10, 30)))
    proc = run_cli("select", path, "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    n = report["calibration_frames"]
    assert n > 10 and min(report["keyframes"]) >= n
    assert f"frames 0-{n - 1} are calibration" in proc.stderr
    info = json.loads(run_cli("inspect", path, "--json").stdout)
    assert info["calibration_frames"] == n
