"""The automatic camera: travel runs across the image, every joint stays in its tile."""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf.render.camera import choose_view, facing_directions, frame_tiles, parse_view
from kaihara_kf.errors import UsageError
from kaihara_kf.render.figures import build_body
from kaihara_kf.pipeline import sheet_input
from kaihara_kf.render.scenes import Scene
from kaihara_kf.render.floor import local_ground
from kaihara_kf.render.plan import _anchor, plan_tiles

CLIPS = ("02_01", "13_39", "05_06")


@pytest.fixture(scope="module")
def analyses(cmu_dir):
    from kaihara_kf.pipeline import analyze_file

    return {c: analyze_file(cmu_dir / f"{c}.amc") for c in CLIPS}


def _view(a, view="auto", elevation=14.0):
    p = a.poses
    body = build_body(p.names, p.parents, p.positions, landmarks=p.landmarks)
    return body, choose_view(p.positions, root=p.landmarks["root"], landmarks=p.landmarks, sides=body.sides,
                             size=body.size, view=view, elevation=elevation)


def test_parse_view():
    assert parse_view("auto") == ("auto", None, None)
    assert parse_view(" Side ") == ("side", None, None)
    assert parse_view("90,15") == ("fixed", 90.0, 15.0)
    assert parse_view("-45.5,0") == ("fixed", -45.5, 0.0)
    for bad in ("diagonal", "90", "1,2,3", "a,b", "10,95", "nan,10"):
        with pytest.raises(UsageError, match="^view: ") as info:
            parse_view(bad)
        assert info.value.option == "view"


def test_walk_travel_runs_across_the_image_left_to_right(analyses):
    a = analyses["02_01"]
    _, v = _view(a)
    root = a.poses.point("root")
    travel = root[-1] - root[0]
    travel[1] = 0
    travel /= np.linalg.norm(travel)
    assert v.mode == "auto" and "travel" in v.reason
    assert abs(float(travel @ v.back)) < 0.1  # looking perpendicular to the travel
    assert float(travel @ v.right) > 0.95  # so it runs across the image, left to right
    assert v.elevation == pytest.approx(14.0)  # slightly from above
    assert v.up[1] > 0.9


def _horizontal(v):
    h = v * np.array([1.0, 0.0, 1.0])
    return h / np.linalg.norm(h)


def test_jump_in_place_is_seen_from_the_side(analyses):
    # Knees bend and arms swing forward and back: that motion runs across the image.
    a = analyses["13_39"]
    _, v = _view(a)
    assert "in place" in v.reason and "joint motion" in v.reason
    face = _horizontal(facing_directions(a.poses.positions, a.poses.landmarks).mean(axis=0))
    assert abs(float(face @ _horizontal(v.back))) < 0.35


def _external(*parts):
    from conftest import SHARED, _require  # the shared data rule: skip locally, fail in CI

    return _require(SHARED / "data" / "external").joinpath(*parts)


def test_squat_in_place_is_filmed_from_the_side():
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(_external("hdm05", "HDM_mm_squat1Reps_037_120.amc"), _external("hdm05", "HDM_mm.asf"))
    _, v = _view(a)
    assert "in place" in v.reason
    # The knees' forward motion relative to the root: the main horizontal direction of
    # their midpoint's motion (the midpoint, since in this wide squat they also spread apart).
    p = a.poses
    knees = [p.names.index("lfemur"), p.names.index("rfemur")]  # ASF: a bone's end = the knee
    mid = p.positions[:, knees].mean(axis=1) - p.positions[:, p.landmarks["root"]]
    rel = mid[:, [0, 2]] - mid[:, [0, 2]].mean(axis=0)
    w, vec = np.linalg.eigh(rel.T @ rel)
    knee_axis = np.array([vec[0, -1], 0.0, vec[1, -1]])
    assert w[-1] > 4 * w[0]  # the knees really move along one direction
    assert abs(float(knee_axis @ _horizontal(v.back))) < 0.3  # viewing direction ⟂ knee motion
    assert abs(float(knee_axis @ v.right)) > 0.95  # the knees move across the image
    face = _horizontal(facing_directions(p.positions, p.landmarks).mean(axis=0))
    assert abs(float(face @ _horizontal(v.back))) < 0.3  # seen from the side


def test_static_pose_falls_back_to_the_spread_and_sees_the_front():
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(_external("cmu-fairmotion", "pfnn_hierarchy.bvh"))  # 60 identical T-pose frames
    _, v = _view(a)
    assert "spread" in v.reason
    face = _horizontal(facing_directions(a.poses.positions, a.poses.landmarks).mean(axis=0))
    assert float(face @ _horizontal(v.back)) > 0.9  # camera in front: the T-pose's arms run across


def test_presets(analyses):
    a = analyses["02_01"]
    face = facing_directions(a.poses.positions, a.poses.landmarks).mean(axis=0)
    face /= np.linalg.norm(face)
    _, front = _view(a, "front")
    _, side = _view(a, "side")
    _, top = _view(a, "top")
    _, fixed = _view(a, "30,20")
    h = lambda v: v.back * np.array([1, 0, 1]) / np.linalg.norm(v.back * np.array([1, 0, 1]))  # noqa: E731
    assert float(h(front) @ face) > 0.99
    assert abs(float(h(side) @ face)) < 0.01 and float(side.right @ face) > 0.99  # faces screen-right
    assert top.elevation == 90 and float(top.up @ face) > 0.99  # front toward the top of the image
    assert (fixed.azimuth, fixed.elevation) == (30.0, 20.0)
    np.testing.assert_allclose(fixed.back, [np.sin(np.radians(30)) * np.cos(np.radians(20)), np.sin(np.radians(20)),
                                            np.cos(np.radians(30)) * np.cos(np.radians(20))])


def test_camera_basis_is_orthonormal_right_handed():
    from kaihara_kf.render.camera import View

    for az, el in ((0, 0), (37, 14), (-120, 60), (200, 90), (10, -30)):
        v = View("fixed", az, el)
        m = np.stack([v.right, v.up, v.back], axis=1)
        np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)


@pytest.mark.parametrize("clip", CLIPS)
@pytest.mark.parametrize("view", ["auto", "front", "side", "top", "135,30"])
def test_every_joint_inside_every_tile_with_one_scale(analyses, clip, view):
    a = analyses[clip]
    inp = sheet_input(a)
    frames = np.concatenate([inp.keyframes, inp.uniform])
    plan = plan_tiles(inp, Scene(), frames, view)
    body, v, figs, grounds, cam = plan.body, plan.view, plan.figures, plan.grounds, plan.camera
    assert v.mode == ("fixed" if "," in view else view)
    W, H = cam.width, cam.height
    r_px = body.joint_radius / cam.metres_per_pixel
    widths, tops, bottoms = [], [], []
    # Only the drawn body is framed (not finger tips or a floor-level root node).
    for t, fig in enumerate(figs):
        px = cam.project(fig.points[body.drawn], t)
        assert (px[:, 0] - r_px >= 0).all() and (px[:, 0] + r_px <= W).all(), (clip, view, t)
        assert (px[:, 1] - r_px >= 0).all() and (px[:, 1] + r_px <= H).all(), (clip, view, t)
        hx, hy = cam.project(fig.head_centre, t)
        hr = body.head_radius / cam.metres_per_pixel
        assert hr <= hx <= W - hr and hr <= hy <= H - hr
        widths.append(max(px[:, 0].max() + r_px, hx + hr) - min(px[:, 0].min() - r_px, hx - hr))
        tops.append(min(px[:, 1].min() - r_px, hy - hr))
        bottoms.append(max(px[:, 1].max() + r_px, hy + hr))
    # One scale, and not a loose one: the widest pose spans the tile's width inside the
    # margin, or the poses together span its height (the floor shadow, not measured
    # here, takes the rest; measured ≥ 0.87 on these clips, a 25 % smaller scale fails).
    usable = 1.0 - 2.0 * Scene().tile.margin
    fill = max(max(widths) / (usable * W), (max(bottoms) - min(tops)) / (usable * H))
    assert 0.8 < fill <= 1.0 / usable, (clip, view, fill)
    if view != "top":
        # One floor line for all tiles: the ground under each pose is at the same image row.
        rows = [cam.project(_anchor(f.points[body.drawn], g), t)[1] for t, (f, g) in enumerate(zip(figs, grounds))]
        assert max(rows) - min(rows) < 1e-6


def test_fit_aspect_widens_to_the_content():
    from kaihara_kf.render.camera import View

    v = View("fixed", 0.0, 0.0)
    c = np.array([[-3.0, 0.5, 0.0], [3.0, 1.5, 0.0]])
    cam = frame_tiles(v, [(c, np.full(2, 0.1))], np.zeros((1, 3)), 100, 200, 0.1, fit_aspect=True)
    assert cam.width > 3 * cam.height
    px = cam.project(c, 0)
    assert (px[:, 0] > 0).all() and (px[:, 0] < cam.width).all()


def test_local_ground_meets_standing_feet_and_keeps_flight(analyses):
    for clip in ("05_06", "13_39"):
        p = analyses[clip].poses
        g = analyses[clip].features.ground
        floor = local_ground(p.positions, g, p.fps)
        low = p.positions[:, :, 1].min(axis=1)
        # Never above the pose, never below the clip's ground unless the pose itself is.
        assert (floor <= low + 1e-12).all() and (floor >= np.minimum(g, low) - 1e-12).all()
    # 05_06 stands at frame 0 about 15 cm above the clip-wide ground estimate.
    p = analyses["05_06"].poses
    floor = local_ground(p.positions, analyses["05_06"].features.ground, p.fps)
    assert p.positions[0, :, 1].min() - floor[0] < 0.03
    # 13_39's flight: the highest lowest-point is still well above the floor under it.
    p = analyses["13_39"].poses
    floor = local_ground(p.positions, analyses["13_39"].features.ground, p.fps)
    low = p.positions[:, :, 1].min(axis=1)
    apex = int(np.argmax(low))
    assert low[apex] - floor[apex] > 0.15
