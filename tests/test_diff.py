"""kaihara_kf.diff: alignment and comparison of two versions of a motion, on real CMU clips
and edits of them written into tmp_path (tests/_motion_edits.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from _motion_edits import (add_to_channel, bvh_every_other_frame, copy_clip, edit_amc, rename_acclaim,
                           scale_asf_length, turn_and_move_root)
from kaihara_kf.diff import DEFAULT_TOLERANCE_M, compare, diff_files, read_version
from kaihara_kf.diff.align import body_frames, facing
from kaihara_kf.diff.compare import changed_ranges
from kaihara_kf.rotations import axis_matrix

TOL = DEFAULT_TOLERANCE_M


@pytest.fixture(scope="module")
def walk(cmu_dir) -> Path:
    return cmu_dir / "02_01.amc"


@pytest.fixture(scope="module")
def walk_version(walk):
    return read_version(walk)


def _trim_amc(text: str, start: int, stop: int | None = None) -> str:
    """The AMC with only frames [start, stop), renumbered from 1."""
    head, frames, current = [], [], None
    for line in text.splitlines():
        tokens = line.split()
        if len(tokens) == 1 and tokens[0].isdigit():
            current = []
            frames.append(current)
        elif current is None:
            head.append(line)
        else:
            current.append(line)
    out = list(head)
    for i, lines in enumerate(frames[start:stop]):
        out += [str(i + 1), *lines]
    return "\n".join(out) + "\n"


# --- the same motion --------------------------------------------------------------


def test_a_file_against_itself_is_the_same(walk, walk_version, tmp_path):
    copy = copy_clip(walk, tmp_path)
    result = diff_files(walk, copy)
    assert result.same and result.exit_status == 0 and result.reasons == ()
    assert result.match.method == "names" and result.match.n_matched == 27  # the drawn body of a CMU skeleton
    assert result.pose_per_frame.max() < 1e-9 and result.placement.max_m == 0.0
    assert result.ranges == () and result.joints == () and result.parts == ()
    assert result.timeline.n_frames == walk_version.n_frames and result.timing.offset_s == 0.0
    assert not result.skeleton.changed and result.skeleton.renamed == ()


def test_renamed_bones_are_the_same_motion_and_listed(walk, tmp_path):
    asf = walk.with_name("02.asf").read_text()
    names = {"lfemur": "LeftThigh", "ltibia": "LeftShin", "rfemur": "RightThigh", "rtibia": "RightShin",
             "lhumerus": "LeftUpperArm", "head": "Skull", "lowerback": "Waist"}
    new_asf, new_amc = rename_acclaim(asf, walk.read_text(), names)
    result = diff_files(walk, copy_clip(walk, tmp_path, amc_text=new_amc, asf_text=new_asf))
    assert result.exit_status == 0, result.reasons
    assert result.match.method == "structure"
    assert set(result.match.renamed) == set(names.items())
    assert result.skeleton.removed == () and result.skeleton.added == ()
    assert result.pose_per_frame.max() < 1e-9


def test_every_bone_renamed_still_matches_the_whole_body(walk, walk_version, tmp_path):
    asf = walk.with_name("02.asf").read_text()
    names = {n: f"bone{i:02d}" for i, n in enumerate(walk_version.poses.names[1:], start=1)}
    new_asf, new_amc = rename_acclaim(asf, walk.read_text(), names)
    result = diff_files(walk, copy_clip(walk, tmp_path, amc_text=new_amc, asf_text=new_asf))
    assert result.same, result.reasons
    assert result.match.n_matched == 27 and len(result.match.renamed) == 26  # all but the root
    assert all(new == names[old] for old, new in result.match.renamed)


# --- pose against placement ----------------------------------------------------------


def test_turned_and_moved_capture_changes_placement_not_pose(walk, walk_version, tmp_path):
    edit = turn_and_move_root(walk_version.clip.skeleton, 30.0, (1.0, 0.0, 0.5))
    new = copy_clip(walk, tmp_path, amc_text=edit_amc(walk.read_text(), edit))
    # The edit really turned the whole body: NEW's positions are OLD's turned and shifted.
    new_version = read_version(new)
    Y = axis_matrix("y", np.radians(30.0))
    expected = walk_version.poses.positions @ Y.T + np.array([1.0, 0.0, 0.5])
    assert np.abs(new_version.poses.positions - expected).max() < 1e-6

    result = compare(walk_version, new_version)
    assert result.exit_status == 1
    assert result.pose_per_frame.max() < 1e-6 and result.ranges == ()
    assert len(result.reasons) == 1 and result.reasons[0].startswith("placement changed")
    fit = result.placement.fit
    assert fit.yaw_deg == pytest.approx(30.0, abs=1e-4)
    assert fit.translation_m == pytest.approx((1.0, 0.0, 0.5), abs=1e-5)
    assert fit.residual_m < 1e-5 and fit.scale == pytest.approx(1.0, abs=1e-6)
    assert result.placement.facing_max_deg == pytest.approx(30.0, abs=1e-4)
    assert np.allclose(result.facing_change_deg, 30.0, atol=1e-4)
    assert result.placement.ranges and result.placement.ranges[0].start == 0


def test_facing_is_the_pelvis_turn_about_the_vertical(walk_version):
    pos = walk_version.poses.positions
    lm = walk_version.poses.landmarks
    for yaw in (-170.0, -45.0, 10.0, 90.0):
        turned = pos @ axis_matrix("y", np.radians(yaw)).T
        delta = np.degrees(np.angle(np.exp(1j * (facing(turned, lm) - facing(pos, lm)))))
        assert np.allclose(delta, yaw, atol=1e-9)
    frames = body_frames(pos, lm)
    assert np.abs(frames.local[:, lm["root"]]).max() == 0.0


# --- a local edit -------------------------------------------------------------------------


def test_a_thigh_edit_is_found_in_its_frames_and_leg(walk, walk_version, tmp_path):
    # lfemur's first channel (rx) +20° over frames 100-149, with 3-frame ramps at both ends.
    def ramp(frame):
        return 20.0 * min(1.0, (frame - 99) / 3, (150 - frame) / 3)
    edit = add_to_channel("lfemur", 0, ramp, range(100, 150))
    new = copy_clip(walk, tmp_path, amc_text=edit_amc(walk.read_text(), edit))
    result = diff_files(walk, new)
    assert result.exit_status == 1
    assert len(result.ranges) == 1, [(r.start, r.end) for r in result.ranges]
    rng = result.ranges[0]
    assert abs(rng.start - 100) <= 5 and abs(rng.end - 149) <= 5
    assert rng.start_s == pytest.approx(rng.start / 120.0)
    assert rng.parts[0].part == "left leg" and {p.part for p in rng.parts} == {"left leg"}
    assert {j.part for j in rng.joints} == {"left leg"} and rng.joints[0].name == "ltoes"
    assert rng.bones[0].bone == "lfemur" and rng.bones[0].turn_deg == pytest.approx(20.0, abs=0.01)
    assert all(b.part == "left leg" for b in rng.bones)
    assert 100 <= rng.peak_frame <= 149
    # Nothing else changed: placement, skeleton, the right leg.
    assert result.placement.max_m < 1e-9 and not result.skeleton.changed
    per_frame = result.pose_per_frame
    assert per_frame[:95].max() < 1e-9 and per_frame[155:].max() < 1e-9
    right = [k for k, p in enumerate(result.match.part) if p == "right leg"]
    assert result.pose_deviation[:, right].max() < 1e-9


def test_changed_ranges_merges_small_gaps():
    over = np.zeros(40, dtype=bool)
    over[[3, 4, 5, 8, 9, 20, 30, 31]] = True
    assert changed_ranges(over) == [(3, 9), (20, 20), (30, 31)]
    assert changed_ranges(over, gap=0) == [(3, 5), (8, 9), (20, 20), (30, 31)]
    assert changed_ranges(np.zeros(5, dtype=bool)) == []


# --- skeleton and timing changes ---------------------------------------------------------


def test_a_longer_shin_is_a_length_change_not_a_pose_change(walk, walk_version, tmp_path):
    asf = walk.with_name("02.asf").read_text()
    units = 0.05 / walk_version.clip.skeleton.length_to_metres  # 5 cm in file units
    result = diff_files(walk, copy_clip(walk, tmp_path, asf_text=scale_asf_length(asf, "ltibia", units)))
    assert result.exit_status == 1
    assert result.pose_per_frame.max() < 1e-9  # NEW's pose laid on OLD's lengths
    assert result.raw_pose_deviation.max() == pytest.approx(0.05, abs=1e-6)  # the foot below the knee moved
    (change,) = result.skeleton.lengths
    assert change.bone == "ltibia" and change.part == "left leg"
    assert change.change_m == pytest.approx(0.05, abs=1e-6)
    assert result.reasons == ("1 bone length changed",)


def test_frames_cut_at_the_start_are_lined_up(walk, walk_version, tmp_path):
    new = copy_clip(walk, tmp_path, amc_text=_trim_amc(walk.read_text(), 30))
    result = diff_files(walk, new)
    assert result.timeline.searched and result.timing.offset_s == pytest.approx(30 / 120)
    assert result.timing.old_only_s == pytest.approx((0.25, 0.0))
    assert result.pose_per_frame.max() < 1e-9 and result.placement.max_m < 1e-9
    assert result.timing.duration_changed and result.exit_status == 1
    assert result.reasons == ("duration 2.858 s -> 2.608 s",)


def test_frames_cut_at_the_end_and_added_back(walk, tmp_path):
    short = copy_clip(walk, tmp_path, amc_text=_trim_amc(walk.read_text(), 0, 300))
    for old, new, side in ((walk, short, "old_only_s"), (short, walk, "new_only_s")):
        result = diff_files(old, new)
        assert result.timing.offset_s == 0.0 and result.timeline.n_frames == 300
        assert getattr(result.timing, side) == pytest.approx((0.0, 43 / 120))
        assert result.pose_per_frame.max() < 1e-9 and result.exit_status == 1


def test_different_frame_rates_compare_the_same_moments_both_ways(cmu_bvh_dir, tmp_path):
    full = cmu_bvh_dir / "16_15.bvh"
    half = tmp_path / "16_15_60fps.bvh"
    half.write_text(bvh_every_other_frame(full.read_text()))
    for old, new in ((full, half), (half, full)):
        result = diff_files(old, new)
        assert result.timeline.rate == 60.0 and result.timing.rate_changed
        assert result.timeline.n_frames == 236
        assert result.same, result.reasons  # a rate change alone is the same motion
        assert result.pose_per_frame.max() < 1e-9
    assert np.array_equal(result.timeline.frames, np.arange(0, 471, 2))  # NEW (120 fps) frame numbers


# --- an AMC against its BVH conversions ----------------------------------------------------


def test_imusim_16_15_bvh_is_the_amc_on_every_fourth_frame(cmu_dir, cmu_bvh_dir):
    """IMUSim's 16_15.bvh is the AMC sampled every 4th frame (30 Hz) and interpolated back
    to 120 Hz: the diff finds it equal there and different in between, where the
    AMC's first two frames hold a zeroed left arm (the capture's glitch) and fast
    moves bend away from the interpolation."""
    result = diff_files(cmu_dir / "16_15.amc", cmu_bvh_dir / "16_15.bvh")
    assert result.match.method == "geometry" and result.match.n_matched == 27
    assert result.skeleton.removed == () and result.skeleton.added == () and result.skeleton.lengths == ()
    # ASF names bone ends, this BVH names bone starts: each point is its parent's name one level down.
    pairs = dict(result.match.renamed)
    assert pairs["lfemur"] == "ltibia" and pairs["lhipjoint"] == "lfemur" and pairs["head"] == "head_end"
    per_frame = result.pose_per_frame
    assert per_frame[::4].max() < 1e-4  # the sampled frames: equal to the printed digits
    assert per_frame[8:].max() < 0.025 and np.median(per_frame) < 0.005
    first = result.ranges[0]
    assert (first.start, first.end) == (1, 7) and first.parts[0].part == "left arm" and first.peak_m > 0.4
    assert all(r.n_frames <= 13 for r in result.ranges)
    assert result.placement.max_m < 1e-4
    assert result.exit_status == 1


@pytest.mark.parametrize("trial, scale", [("02_01", 1.0631), ("05_06", 1.0753)])
def test_tmoco_bvh_conversions_are_retargets(cmu_dir, cmu_bvh_dir, trial, scale):
    """TMoCo's 02_01.bvh and 05_06.bvh are not re-exports of the AMC: they are retargets onto
    subject 01's skeleton (its bone lengths), with the root path scaled exactly, six body bones
    written with zero length (thorax, head, both wrists, both toes) and the pose re-solved.
    The diff says so instead of calling them the same motion."""
    result = diff_files(cmu_dir / f"{trial}.amc", cmu_bvh_dir / f"{trial}.bvh")
    assert result.match.method == "geometry"
    # Zero-length bones in the BVH leave OLD points without a place of their own in NEW.
    assert {"head", "ltoes", "rtoes"} <= set(result.skeleton.removed)
    assert result.skeleton.added == ()
    # Joints that exist in both are paired with their namesakes.
    pairs = dict(result.match.renamed)
    assert pairs["lfemur"] == "LeftLeg" and pairs["rtibia"] == "RightFoot" and pairs["lhumerus"] == "LeftForeArm"
    assert len(result.skeleton.lengths) >= 8
    fit = result.placement.fit
    assert fit.scale == pytest.approx(scale, abs=1e-3) and fit.scaled_residual_m < 1e-4
    assert fit.residual_m > 0.05
    assert result.pose_per_frame.max() > 0.05 and result.exit_status == 1
