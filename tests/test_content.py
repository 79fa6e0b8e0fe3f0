"""Content tags and the descriptor on real CMU clips (kaihara_kf.content).

What each CMU trial is (``../shared/data/cmu/SOURCES.md``, the CMU index): walks
02_01, 07_05 (slow), 16_15; runs 02_03, 09_06, 16_35 (run/jog); jumps 13_39 (in
place) and 01_01 (forward jumps, turn around); 05_06 a dance with a cartwheel-like
start.
"""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from conftest import REPO
from kaihara_kf.content import DIMENSIONS, TAG_NAMES, TAGS, describe
from kaihara_kf.content.descriptor import SLOTS
from kaihara_kf.features import compute_features
from kaihara_kf.pipeline import analyze_file

WALKS = ("02_01", "07_05", "16_15")
RUNS = ("02_03", "09_06", "16_35")


@pytest.fixture(scope="module")
def described(cmu_dir):
    cache = {}

    def get(trial):
        if trial not in cache:
            analysis = analyze_file(cmu_dir / f"{trial}.amc", method="uniform")
            cache[trial] = (analysis, describe(analysis))
        return cache[trial]
    return get


def test_a_jump_and_a_run_have_flight_a_walk_does_not(described):
    for trial in ("13_39", *RUNS):
        tags = described(trial)[1].tags
        assert "flight" in tags and tags.measures["flights"] >= 1, trial
    # a run's strides are airborne: one phase per stride, 0.1 to 0.3 s each
    for trial in RUNS:
        m = described(trial)[1].tags.measures
        assert 0.08 <= m["flight_s"] / m["flights"] <= 0.3, (trial, m)
    # the jump in place: one flight, long (over 0.3 s), after a crouch
    jump = described("13_39")[1].tags
    assert jump.measures["flights"] == 1 and jump.measures["flight_s"] > 0.3
    assert "crouch" in jump and "in_place" in jump and "travels" not in jump
    for trial in WALKS:  # 07_05's floor drifts 5 cm: a height-only contact sees it fly
        tags = described(trial)[1].tags
        assert "flight" not in tags and tags.measures["flights"] == 0, trial


def test_steps_on_walks_and_runs_agree_with_the_legs_crossing(described):
    """Steps come from foot contacts; the legs' crossings (feature 12 changing sign) are an
    independent count of the same strides."""
    for trial in WALKS + RUNS:
        analysis, content = described(trial)
        m = content.tags.measures
        front = analysis.features.column("ltoes_front_of_rleg")
        crossings = np.count_nonzero(np.diff(np.sign(front[np.abs(front) > 0.03])))
        assert abs(m["steps"] - crossings) <= 1, (trial, m["steps"], crossings)
        assert "steps" in content.tags and "travels" in content.tags, trial
        cadence = m["steps"] / m["duration_s"]
        assert (1.3 <= cadence <= 2.4) if trial in WALKS else (2.2 <= cadence <= 3.6), (trial, cadence)


def test_distance_of_a_straight_walk_is_its_displacement(described):
    for trial in WALKS:
        analysis, content = described(trial)
        root = analysis.poses.point("root")[:, [0, 2]]
        net = float(np.linalg.norm(root[-1] - root[0]))
        assert net * 0.9 <= content.tags.measures["distance_m"] <= net * 1.05, trial
        assert "turns" not in content.tags and content.tags.measures["turn_deg"] < 90, trial


def test_turns_hand_on_floor_hands_up(described):
    assert "turns" in described("01_01")[1].tags  # "forward jumps, turn around"
    assert "hand_on_floor" in described("05_06")[1].tags  # cartwheel-like start
    for trial in WALKS + RUNS + ("13_39",):
        tags = described(trial)[1].tags
        assert not {"hand_on_floor", "on_floor", "hands_up", "still"} & set(tags.names), (trial, tags.names)


def _with_positions(analysis, positions):
    poses = replace(analysis.poses, positions=positions)
    return replace(analysis, poses=poses, features=compute_features(poses), calibration_frames=0)


def test_lying_on_the_floor_and_still(described):
    """A real standing pose laid on its back (rotated about the body's left-right axis, put on the
    floor) is on the floor and not crouching; a real pose held still is still."""
    analysis, _ = described("02_01")
    feats = analysis.features
    # the walk's frame with the legs closest together: the nearest it comes to standing
    stride = np.abs(feats.column("ltoes_front_of_rleg")) + np.abs(feats.column("rtoes_front_of_lleg"))
    frame = int(np.argmin(stride))
    held = np.repeat(analysis.poses.positions[frame:frame + 1], 240, axis=0)
    still = describe(_with_positions(analysis, held)).tags
    assert "still" in still and "in_place" in still and "flight" not in still, still.names
    # lie down: rotate +y (up) onto the walking direction's horizontal normal
    lateral = analysis.poses.point("lclavicle")[frame] - analysis.poses.point("rclavicle")[frame]
    lateral[1] = 0
    axis = lateral / np.linalg.norm(lateral)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + k + k @ k  # 90° about the axis (Rodrigues)
    lying = (held - held[0, 0]) @ rot.T
    lying[..., 1] -= lying[..., 1].min()
    tags = describe(_with_positions(analysis, lying)).tags
    assert "on_floor" in tags and "crouch" not in tags and tags.measures["floor_s"] == pytest.approx(2.0), tags


def test_tags_ignore_leading_calibration_frames(cmu_bvh_dir):
    """CMU's BVH conversions of 02_01 and 16_15 tag like their AMC originals (another rig, another
    unit, possibly a T-pose first)."""
    for trial in ("02_01", "16_15"):
        bvh = describe(analyze_file(cmu_bvh_dir / f"{trial}.bvh", method="uniform")).tags
        assert set(bvh.names) >= {"steps", "travels"} and "flight" not in bvh, (trial, bvh.names)


def test_descriptor_is_small_finite_and_mirror_invariant(described):
    analysis, content = described("02_01")
    assert content.descriptor.dtype == np.float32 and content.descriptor.shape == (DIMENSIONS,)
    assert DIMENSIONS == len(SLOTS) <= 64 and np.isfinite(content.descriptor).all()
    # the mirror image (x -> -x, left and right landmarks swapped) is the same motion
    poses = analysis.poses
    swapped = {}
    for name, i in poses.landmarks.items():
        other = "r" + name[1:] if name.startswith("l") else "l" + name[1:] if name.startswith("r") else name
        swapped[other if other in poses.landmarks and name != "root" else name] = i
    mirrored = poses.positions * np.array([-1.0, 1.0, 1.0])
    mposes = replace(poses, positions=mirrored, landmarks=swapped)
    mirror = describe(replace(analysis, poses=mposes, features=compute_features(mposes)))
    np.testing.assert_allclose(mirror.descriptor, content.descriptor, atol=1e-5)
    assert mirror.tags.names == content.tags.names


def test_descriptor_of_a_clip_played_twice_is_nearly_the_same(described):
    analysis, content = described("09_06")
    pos = analysis.poses.positions
    # the second pass starts where the first ended (shifted by the run's displacement)
    shift = pos[-1, 0] - pos[0, 0]
    shift[1] = 0
    twice = np.concatenate((pos, pos[1:] + shift))
    again = describe(_with_positions(analysis, twice)).descriptor
    other_run = described("16_35")[1].descriptor
    assert np.linalg.norm(again - content.descriptor) < 0.5 * np.linalg.norm(other_run - content.descriptor)


def test_readme_defines_every_tag_with_its_threshold():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    rows = dict(re.findall(r"^\| `([a-z_]+)` \| [^|]+ \| (.+?) \|$", readme, flags=re.M))
    for spec in TAGS:
        assert rows.get(spec.name) == spec.describe(), spec.name
    assert set(rows) >= set(TAG_NAMES)
