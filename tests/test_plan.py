"""The plan: which frames each layout shows, what is framed, and tiles that grow for small figures."""

from __future__ import annotations


import numpy as np
import pytest

from _sheet_util import assert_figures_inside
from kaihara_kf.pipeline import sheet_input
from kaihara_kf.render.backend import FakeRenderer
from kaihara_kf.render.plan import (CARD_POSES, MAX_TILE_GROWTH, STRIP_COLUMNS, display_offsets, plan_sheet,
                                    plan_tiles)
from kaihara_kf.render.scenes import Scene, load_scene, scene_from_mapping
from kaihara_kf.render.sheet import SheetInput, render_sheet


def test_display_offsets_push_apart_and_pull_in():
    lo, hi = np.array([0.0, 0.1, 5.0]), np.array([1.0, 1.1, 6.0])
    off = display_offsets(lo, hi, gap=0.1, max_gap=0.5)
    placed_lo, placed_hi = lo + off, hi + off
    gaps = placed_lo[1:] - placed_hi[:-1]
    np.testing.assert_allclose(gaps, [0.1, 0.5])
    # Real spacing within the range is kept.
    off = display_offsets(np.array([0.0, 1.3]), np.array([1.0, 2.3]), gap=0.1, max_gap=0.5)
    np.testing.assert_allclose(off, 0.0)


def test_strip_of_many_keyframes_shows_the_most_important(cmu_dir):
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(cmu_dir / "135_06.amc", count=40)
    inp = sheet_input(a)
    res = render_sheet(inp, load_scene("thumbnail"), renderer=FakeRenderer())
    shown = [t.frame for t in res.tiles]
    n = 2 * STRIP_COLUMNS
    assert len(shown) == n and shown == sorted(shown)  # time order
    assert set(shown) == set(a.selection.pick_order[:n].tolist())  # the first picked


def _synthetic_input(with_mask: bool):
    """A walking stick body with a floor-level root node far behind it and a long finger tip."""
    names = ("Reference", "Hips", "Spine", "Head", "LeftUpLeg", "LeftFoot", "RightUpLeg", "RightFoot",
             "LeftHand", "LeftFingerTip")
    parents = np.array([-1, 0, 1, 2, 1, 4, 1, 6, 2, 8])
    F = 60
    t = np.arange(F) / 30.0
    pose = np.array([[0, 0, 0], [0, 1.0, 0], [0, 1.5, 0], [0, 1.75, 0], [0, 1.0, 0.1], [0, 0.05, 0.1],
                     [0, 1.0, -0.1], [0, 0.05, -0.1], [0.1, 1.1, 0.25], [0.1, 1.1, 0.27]], float)
    pos = np.repeat(pose[None], F, axis=0)
    pos[:, 1:, 0] += t[:, None] * 1.2  # the body walks along +x; the reference node stays behind
    pos[:, 5, 0] += 0.2 * np.sin(6 * t)
    pos[:, 7, 0] -= 0.2 * np.sin(6 * t)
    pos[:, 0, 0] = -3.0  # the reference node stays 3 m behind the start
    pos[:, 9, 1] -= 2.1  # a finger tip two metres long, through the floor
    body = np.ones(len(names), bool)
    body[[0, 9]] = False
    return SheetInput(name="synthetic", fps=30.0, positions=pos, names=names, parents=parents,
                      landmarks={"root": 1, "head": 3}, keyframes=np.array([5, 30, 55]),
                      uniform=np.array([0, 29, 59]), score=np.abs(np.sin(t)), ground=0.0,
                      params={"method": "kaihara"}, body=body if with_mask else None)


def test_points_outside_the_body_are_neither_drawn_nor_framed():
    scene = Scene()
    masked = plan_sheet(_synthetic_input(True), scene, "grid")
    full = plan_sheet(_synthetic_input(False), scene, "grid")
    # The far reference node and the finger tip no longer shrink every figure to fit them.
    assert masked.camera.metres_per_pixel < 0.8 * full.camera.metres_per_pixel
    for t, fig in enumerate(masked.figures):
        assert {0, 9}.isdisjoint(masked.body.segments.ravel().tolist())
        px = masked.camera.project(fig.points, t)
        inside = (px[:, 0] >= 0) & (px[:, 0] <= masked.camera.width) & (px[:, 1] >= 0) & (px[:, 1] <= masked.camera.height)
        assert inside[masked.body.drawn].all() and not inside[[0, 9]].any()
    res = render_sheet(_synthetic_input(True), scene, renderer=FakeRenderer())
    assert_figures_inside(res, scene.tile.background)


def test_plan_tiles_frames_given_frames_as_a_grid_does(walk_analysis_6):
    inp, scene = sheet_input(walk_analysis_6), Scene()
    grid = plan_sheet(inp, scene, "grid")
    tiles = plan_tiles(inp, scene, grid.frames)
    assert tiles.frames.tolist() == grid.frames.tolist() and len(tiles.figures) == len(grid.frames)
    assert tiles.camera.metres_per_pixel == grid.camera.metres_per_pixel
    with pytest.raises(TypeError):
        iter(tiles)  # a plan is read by attribute, not unpacked


def _lying_input(lying_length: float = 2.6) -> SheetInput:
    """A stick body standing for 40 frames, then lying along +x with its arms stretched past its head."""
    names = ("Hips", "Spine", "Head", "LeftUpLeg", "LeftFoot", "RightUpLeg", "RightFoot", "LeftHand", "RightHand")
    parents = np.array([-1, 0, 1, 0, 3, 0, 5, 1, 1])
    stand = np.array([[0, 1.0, 0], [0, 1.5, 0], [0, 1.75, 0], [0, 1.0, 0.1], [0, 0.05, 0.1],
                      [0, 1.0, -0.1], [0, 0.05, -0.1], [0.05, 1.1, 0.25], [0.05, 1.1, -0.25]], float)
    k = lying_length / 2.6  # the lying body's length along x, arms included
    lie = np.array([[0, 0.12, 0], [0.5 * k, 0.12, 0], [0.75 * k, 0.12, 0], [-0.05, 0.12, 0.1], [-1.0 * k, 0.1, 0.1],
                    [-0.05, 0.12, -0.1], [-1.0 * k, 0.1, -0.1], [1.6 * k, 0.12, 0.2], [1.6 * k, 0.12, -0.2]], float)
    F = 80
    pos = np.concatenate([np.repeat(stand[None], 40, axis=0), np.repeat(lie[None], 40, axis=0)])
    t = np.arange(F) / 30.0
    return SheetInput(name="lying", fps=30.0, positions=pos, names=names, parents=parents,
                      landmarks={"root": 0, "head": 2}, keyframes=np.array([10, 30, 60]),
                      uniform=np.array([0, 40, 79]), score=np.abs(np.sin(t)), ground=0.0,
                      params={"method": "cover"})


def _tallest_figure_px(result) -> int:
    """Height of the tallest drawn figure (its pixels' box in the renderer's alpha), in pixels."""
    return max(t.figure_box[3] - t.figure_box[1] for t in result.tiles if t.figure_box)


@pytest.mark.parametrize("backend", ["fake", "osmesa"])
def test_min_figure_height_grows_the_tiles_until_the_tallest_figure_is_that_tall(backend):
    from kaihara_kf.render.backend import get_renderer

    renderer = get_renderer(backend)
    inp = _lying_input()
    card = load_scene("card")
    assert card.tile.min_figure_height == 100  # the card's rule lives in scenes/card.toml
    fixed = scene_from_mapping({"sheet": {"layout": "card", "padding": 6, "plot": False, "uniform_row": False},
                                "tile": {"width": 120, "height": 168, "margin": 0.05}, "labels": {"size": 11}})
    small = render_sheet(inp, fixed, renderer=renderer)
    grown = render_sheet(inp, card, renderer=renderer)
    assert small.camera["tile_px"] == [120, 168] and _tallest_figure_px(small) < 90
    w, h = grown.camera["tile_px"]
    assert 120 < w <= 120 * MAX_TILE_GROWTH + 1 and 168 < h <= 168 * MAX_TILE_GROWTH + 1
    assert abs(w / h - 120 / 168) < 0.01  # grown, not reshaped
    assert 100 <= _tallest_figure_px(grown) <= 106
    assert len(grown.tiles) == 3 and grown.size[0] == 3 * w + 4 * 6  # rows of three, as wide as they are
    assert_figures_inside(grown, card.tile.background)
    # The same key works for the other layouts; a very long pose stops at the growth bound.
    for layout in ("grid", "strip", "overlay"):
        res = render_sheet(inp, card, layout=layout, renderer=renderer)
        assert _tallest_figure_px(res) >= 100, layout
    huge = render_sheet(_lying_input(12.0), card, renderer=renderer)
    assert huge.camera["tile_px"] == [300, 420]  # 2.5 x 120 x 168


def test_card_layout_shows_the_most_important_poses(cmu_dir):
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(cmu_dir / "135_06.amc")
    plan = plan_sheet(sheet_input(a), load_scene("card"), "card")
    assert len(plan.keyframes) == CARD_POSES and plan.keyframes.tolist() == sorted(plan.keyframes.tolist())
    assert set(plan.keyframes.tolist()) == set(a.selection.pick_order[:CARD_POSES].tolist())
    assert plan.rows == ("keyframes",) * CARD_POSES
