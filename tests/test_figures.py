"""Capsule figures: sides from names, sizes from the skeleton, exact instanced transforms."""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf.render.figures import (CENTRE, FULL_DETAIL, LEFT, RIGHT, build_body, build_figures, choose_detail,
                                figure_trimesh, mesh_arrays, point_sides, ring_count, skeleton_size, unit_mesh,
                                unit_meshes)

COLOURS = np.array([[0.5, 0.5, 0.5], [0.1, 0.3, 0.9], [0.9, 0.4, 0.1]])


def test_cmu_sides(walk_poses):
    sides = dict(zip(walk_poses.names, point_sides(walk_poses.names, walk_poses.parents)))
    for n in ("lhipjoint", "lfemur", "ltoes", "lclavicle", "lhumerus", "lhand", "lthumb", "lfingers"):
        assert sides[n] == LEFT, n
        assert sides["r" + n[1:]] == RIGHT, n
    for n in ("root", "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head"):
        assert sides[n] == CENTRE, n


@pytest.mark.parametrize("name, side", [
    ("LeftHand", LEFT), ("RightFoot", RIGHT), ("leftupleg", LEFT), ("LHipJoint", LEFT), ("RThumb", RIGHT),
    ("L_Hand", LEFT), ("r_knee", RIGHT), ("Hand.L", LEFT), ("hand_r", RIGHT), ("mixamorig:LeftArm", LEFT),
    ("RIGHTSHOULDER", RIGHT), ("Hips", CENTRE), ("Spine1", CENTRE), ("LowerBack", CENTRE), ("Neck", CENTRE),
    ("Head", CENTRE), ("Root", CENTRE),
])
def test_bvh_style_sides(name, side):
    assert point_sides([name], np.array([-1]))[0] == side


def test_end_sites_take_their_parents_side():
    names = ["Hips", "LeftFoot", "End Site", "Spine", "End Site", "RightHand", "RightHand_end"]
    parents = np.array([-1, 0, 1, 0, 3, 3, 5])
    assert point_sides(names, parents).tolist() == [CENTRE, LEFT, LEFT, CENTRE, CENTRE, RIGHT, RIGHT]


def test_size_and_radius_follow_the_skeleton(walk_poses):
    size = skeleton_size(walk_poses.positions, walk_poses.parents)
    assert 1.8 < size < 2.8  # fingertip to toe of an adult (about 1.4 x height), metres
    half = build_body(walk_poses.names, walk_poses.parents, walk_poses.positions * 0.5,
                      landmarks=walk_poses.landmarks, radius=0.02)
    full = build_body(walk_poses.names, walk_poses.parents, walk_poses.positions,
                      landmarks=walk_poses.landmarks, radius=0.02)
    assert half.size == pytest.approx(full.size / 2)
    assert half.radius == pytest.approx(full.radius / 2) and full.radius == pytest.approx(0.02 * size)
    assert 0.07 < full.head_radius < 0.14  # a plausible head
    assert full.head == walk_poses.landmarks["head"]


def test_transforms_place_unit_meshes_exactly(walk_poses):
    body = build_body(walk_poses.names, walk_poses.parents, walk_poses.positions, landmarks=walk_poses.landmarks)
    frames = walk_poses.positions[[0, 100, 200]]
    figs = build_figures(body, frames, COLOURS)
    assert len(figs) == 3
    for fig, pos in zip(figs, frames):
        m = fig.limb_transforms
        a, b = pos[body.segments[:, 0]], pos[body.segments[:, 1]]
        base = m[:, :3, 3]
        tip = base + m[:, :3, 2]
        np.testing.assert_allclose(base, a, atol=1e-12)
        np.testing.assert_allclose(tip, b, atol=1e-12)
        # The unit radius maps to the body's radius, perpendicular to the bone.
        np.testing.assert_allclose(np.linalg.norm(m[:, :3, 0], axis=1), body.radius)
        np.testing.assert_allclose(np.einsum("bi,bi->b", m[:, :3, 0], m[:, :3, 2]), 0, atol=1e-12)
        np.testing.assert_allclose(fig.joint_transforms[:, :3, 3], pos)
        assert fig.head_transform[0, 0] == pytest.approx(body.head_radius)
    # Instancing: a figure is a handful of (mesh, colour) groups, not one mesh per bone.
    parts = figs[0].parts()
    assert len(parts) <= 6
    assert sum(len(t) for k, _, t in parts if k[0] == "cylinder") == len(body.segments)
    assert sum(len(t) for k, _, t in parts if k[0] == "sphere") == walk_poses.positions.shape[1] + 1
    # A head finer than the joints is its own group.
    fine = choose_detail(body, 0.002)
    assert fine.head_key != fine.joint_key
    assert sum(len(t) for k, _, t in figs[0].parts(fine) if k == fine.head_key) == 1


def test_unit_meshes_are_low_poly_with_unit_normals():
    cyl, sph = unit_meshes()
    assert unit_meshes()[1] is unit_meshes()[1]  # built once
    assert len(cyl.faces) <= 64 and len(sph.faces) <= 256
    np.testing.assert_allclose(np.linalg.norm(sph.vertex_normals, axis=1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(sph.vertices, axis=1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(cyl.vertices[:, :2], axis=1), 1.0)
    assert cyl.vertices[:, 2].min() == 0 and cyl.vertices[:, 2].max() == 1
    # Outward winding: face normals agree with the vertex normals.
    fn = sph.face_normals
    centroid = sph.vertices[sph.faces].mean(axis=1)
    assert (np.einsum("fi,fi->f", fn, centroid) > 0).all()
    assert sph.is_watertight


def test_fades_mix_toward_the_background(walk_poses):
    body = build_body(walk_poses.names, walk_poses.parents, walk_poses.positions)
    figs = build_figures(body, walk_poses.positions[[0, 1]], COLOURS, fades=[1.0, 0.0], fade_to=[1, 1, 1])
    np.testing.assert_allclose(figs[0].colours, 1.0)
    np.testing.assert_allclose(figs[1].colours, COLOURS)


def test_figure_trimesh_bounds_the_pose(walk_poses):
    body = build_body(walk_poses.names, walk_poses.parents, walk_poses.positions, landmarks=walk_poses.landmarks)
    fig = build_figures(body, walk_poses.positions[:1], COLOURS)[0]
    mesh = figure_trimesh(fig)
    lo, hi = mesh.bounds
    assert (lo <= fig.points.min(axis=0) + 1e-9).all() and (hi >= fig.points.max(axis=0) - 1e-9).all()


def test_tessellation_follows_the_size_on_screen(walk_poses):
    body = build_body(walk_poses.names, walk_poses.parents, walk_poses.positions, landmarks=walk_poses.landmarks)
    # A polygon with ring_count sides stays within the tolerance of its circle; one
    # pair of sides fewer would not (unless clamped at the minimum).
    for r_px in (2.0, 5.0, 13.0, 40.0):
        n = ring_count(r_px, 0.2)
        assert r_px * (1 - np.cos(np.pi / n)) <= 0.2 + 1e-12
        if n > 6:
            assert r_px * (1 - np.cos(np.pi / (n - 2))) > 0.2
    coarse, fine = choose_detail(body, 0.03), choose_detail(body, 0.005)
    assert coarse.triangles(body) < fine.triangles(body)
    # At the default sheet's scale (~1 cm a pixel) a 5-pixel joint needs far fewer than 168 triangles.
    d = choose_detail(body, 0.01)
    assert 2 * d.joint_cols * (d.joint_rows - 1) <= 120 < 2 * 12 * 7
    assert d.triangles(body) < FULL_DETAIL.triangles(body)
    # The head, three times a joint's size, gets the finer mesh.
    assert d.head_cols > d.joint_cols


def test_mesh_levels_are_closed_and_round():
    for key in (("sphere", 3, 6), ("sphere", 5, 10), ("sphere", 10, 20)):
        v, n, f = mesh_arrays(key)
        assert len(f) == 2 * key[2] * (key[1] - 1)
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-6)
        m = unit_mesh(key)
        assert m.is_watertight and unit_mesh(key) is m
        centroid = m.vertices[m.faces].mean(axis=1)
        assert (np.einsum("fi,fi->f", m.face_normals, centroid) > 0).all()
    v, n, f = mesh_arrays(("cylinder", 14))
    assert len(f) == 28 and not v.flags.writeable


def test_points_outside_the_body_are_not_drawn():
    # A synthetic skeleton: a floor-level root node under the hips, a body, a finger tip.
    names = ["Reference", "Hips", "Spine", "Head", "LeftUpLeg", "LeftFoot", "RightUpLeg", "RightFoot",
             "LeftHand", "LeftFingerTip"]
    parents = np.array([-1, 0, 1, 2, 1, 4, 1, 6, 2, 8])
    pose = np.array([[0, 0, 0], [0, 1.0, 0], [0, 1.5, 0], [0, 1.7, 0], [0.1, 1.0, 0], [0.1, 0.05, 0],
                     [-0.1, 1.0, 0], [-0.1, 0.05, 0], [0.5, 1.4, 0], [0.9, 1.4, 0]])
    pos = np.repeat(pose[None], 3, axis=0)
    drawn = np.ones(10, bool)
    drawn[[0, 9]] = False
    all_points = build_body(names, parents, pos)
    body = build_body(names, parents, pos, drawn=drawn)
    assert {0, 9}.isdisjoint(body.segments.ravel().tolist())
    assert len(body.segments) == len(all_points.segments) - 2
    assert body.size < all_points.size  # the finger tip no longer lengthens the body
    fig = build_figures(body, pos[:1], COLOURS)[0]
    c, _ = fig.extent_points()
    assert not np.isin(c[:, None, :], pose[[0, 9]][None]).all(axis=-1).any()
    n_joints = sum(len(t) for k, _, t in fig.parts() if k[0] == "sphere")
    assert n_joints == 8 + 1  # drawn points and the head
    # Nothing marked: everything is drawn rather than an empty tile.
    assert build_body(names, parents, pos, drawn=np.zeros(10, bool)).drawn.all()
