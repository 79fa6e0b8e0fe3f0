"""The 17 features: definitions, signs and the ground estimate on real clips."""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf.errors import MappingError
from kaihara_kf.features import FEATURE_NAMES, compute_features, estimate_ground, facing_normals
from kaihara_kf.kinematics import forward_kinematics
from kaihara_kf.model import Poses
from kaihara_kf.pipeline import analyze_file, load_clip


def test_seventeen_named_columns(walk_features):
    feats = walk_features
    assert feats.values.shape[1] == 17 and len(FEATURE_NAMES) == 17 and len(set(FEATURE_NAMES)) == 17
    assert np.isfinite(feats.values).all()


def test_distance_feature_is_euclidean(walk_poses, walk_features):
    poses, feats = walk_poses, walk_features
    d = np.linalg.norm(poses.point("lhand") - poses.point("rhand"), axis=1)
    np.testing.assert_allclose(feats.column("lhand_rhand_distance"), d)


def test_facing_is_direction_of_travel_on_walk(walk_poses):
    poses = walk_poses
    travel = poses.point("root")[-1] - poses.point("root")[0]
    travel[1] = 0
    facing = facing_normals(poses).mean(axis=0)
    assert np.dot(facing, travel) / np.linalg.norm(travel) / np.linalg.norm(facing) > 0.9


def test_feet_alternate_in_front_on_walk(walk_features):
    feats = walk_features
    for name in ("ltoes_front_of_rleg", "rtoes_front_of_lleg"):
        col = feats.column(name)
        assert col.max() > 0.15 and col.min() < -0.15, name  # a stride puts each foot ~0.3 m ahead/behind
        assert np.count_nonzero(np.diff(np.sign(col))) >= 3, name


def test_hands_below_chest_and_feet_touch_floor_on_walk(walk_features):
    feats = walk_features
    assert np.all(feats.column("lhand_above_chest") < 0) and np.all(feats.column("rhand_above_chest") < 0)
    for foot in ("lfoot_height", "rfoot_height"):
        h = feats.column(foot)
        assert h.min() < 0.08 and h.max() > 0.12  # planted and swung


def test_front_sign_follows_hand_position(walk_poses, walk_features):
    poses, feats = walk_poses, walk_features
    root, lc, rc = poses.point("root"), poses.point("lclavicle"), poses.point("rclavicle")
    facing = facing_normals(poses)
    moved = poses.positions.copy()
    moved[:, poses.landmarks["lhand"]] = root + 0.5 * facing  # half a metre in front of the pelvis
    shifted = Poses(moved, poses.names, poses.parents, poses.landmarks, poses.fps)
    np.testing.assert_allclose(compute_features(shifted).column("lhand_front_of_body"), 0.5, atol=1e-9)
    del lc, rc


def test_jump_leaves_the_ground(jump_path):
    analysis = analyze_file(jump_path)
    f = analysis.features
    both = np.minimum(f.column("lfoot_height"), f.column("rfoot_height"))
    assert both.max() > 0.2  # both feet well off the floor at the top of the jump
    assert np.percentile(both, 20) < 0.08  # standing before and after


def test_ground_is_robust_to_flight_and_hands_on_floor(cmu_dir):
    for clip_id in ("13_39", "05_06", "02_01"):
        poses = forward_kinematics(load_clip(cmu_dir / f"{clip_id}.amc"))
        lowest = poses.positions[:, :, 1].min(axis=1)
        g = estimate_ground(poses)
        assert abs(g - np.median(lowest)) < 0.1, clip_id
        assert np.mean(lowest < g - 0.03) < 0.02, clip_id  # almost nothing is under the floor


def test_missing_landmark_is_a_mapping_error(walk_poses):
    poses = walk_poses
    landmarks = {k: v for k, v in poses.landmarks.items() if k != "lhand"}
    broken = Poses(poses.positions, poses.names, poses.parents, landmarks, poses.fps, source="x.bvh")
    with pytest.raises(MappingError, match="lhand.*mapping file") as info:
        compute_features(broken)
    assert info.value.option == "mapping"
