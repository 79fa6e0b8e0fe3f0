"""Whole sheets with the no-GL FakeRenderer: layouts, the stages in order, determinism, sidecars, PNG."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image

from _sheet_util import assert_figures_inside, sheet_pixels
from kaihara_kf.errors import UsageError
from kaihara_kf.pipeline import render_analysis, sheet_input, summarize, write_summary
from kaihara_kf.render.backend import FakeRenderer, Renderer, get_renderer
from kaihara_kf.render.scenes import Scene, load_scene, scene_from_mapping
from kaihara_kf.render.sheet import render_sheet


@pytest.fixture(scope="module")
def jump(jump_path):
    from kaihara_kf.pipeline import analyze_file

    return analyze_file(jump_path)


def test_fake_renderer_satisfies_the_protocol():
    assert isinstance(FakeRenderer(), Renderer)
    assert get_renderer("fake") is get_renderer("fake")


def test_grid_shows_keyframes_above_as_many_evenly_spaced_frames(walk_analysis_6):
    r = FakeRenderer()
    res = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=r)
    k = walk_analysis_6.selection.keyframes.tolist()
    assert [t.frame for t in res.tiles if t.row == "keyframes"] == k  # time order
    assert [t.frame for t in res.tiles if t.row == "uniform"] == walk_analysis_6.selection.uniform.tolist()
    assert r.calls == 1  # every tile of the sheet in one renderer call
    key_bottom = max(t.box[3] for t in res.tiles if t.row == "keyframes")
    assert all(t.box[1] > key_bottom for t in res.tiles if t.row == "uniform")
    assert_figures_inside(res, Scene().tile.background)
    # Header above the tiles, plot below them.
    assert min(t.box[1] for t in res.tiles) > 30
    assert res.size[1] - max(t.box[3] for t in res.tiles) > Scene().sheet.plot_height


def test_grid_wraps_at_the_column_count(walk_analysis_6):
    scene = scene_from_mapping({"sheet": {"columns": 4}})
    res = render_sheet(sheet_input(walk_analysis_6), scene, renderer=FakeRenderer())
    rows = sorted({t.box[1] for t in res.tiles})
    assert len(rows) == 4  # 6 keyframes -> 2 rows, and 2 rows of evenly spaced frames


def test_strip_is_one_row_and_thumbnail_is_small(walk_analysis_6):
    res = render_sheet(sheet_input(walk_analysis_6), load_scene("thumbnail"), renderer=FakeRenderer())
    assert res.layout == "strip"
    assert len({t.box[1] for t in res.tiles}) == 1 and len(res.tiles) == walk_analysis_6.selection.count
    assert res.size[1] < 220
    assert_figures_inside(res, load_scene("thumbnail").tile.background)


def test_overlay_poses_do_not_overlap_and_keep_time_order(walk_analysis_6, jump):
    for a in (walk_analysis_6, jump):
        res = render_sheet(sheet_input(a), Scene(), layout="overlay", renderer=FakeRenderer())
        assert len(res.tiles) == 1 and res.tiles[0].row == "overlay"
        spans = res.spans
        assert len(spans) == a.selection.count
        for (a0, a1), (b0, b1) in zip(spans, spans[1:]):
            assert b0 > a1  # left to right in time order, no overlap
        assert_figures_inside(res, Scene().tile.background)


def test_same_input_same_bytes(walk_analysis_6):
    a = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=FakeRenderer()).png
    b = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=FakeRenderer()).png
    assert a == b
    assert b"tIME" not in a and b"tEXt" not in a and b"iTXt" not in a


def test_scene_controls_look(walk_analysis_6):
    paper = load_scene("paper")
    res = render_sheet(sheet_input(walk_analysis_6), paper, renderer=FakeRenderer())
    arr = sheet_pixels(res)
    assert tuple(arr[0, 0]) == (255, 255, 255)
    assert len({t.box[1] for t in res.tiles}) == 2  # keyframes row above evenly spaced row
    no_header = scene_from_mapping({"sheet": {"header": False, "plot": False}})
    small = render_sheet(sheet_input(walk_analysis_6), no_header, renderer=FakeRenderer())
    assert small.size[1] < res.size[1] and small.tiles[0].box[1] < 40
    for kind in ("grid", "none"):
        s = scene_from_mapping({"floor": {"kind": kind}})
        res = render_sheet(sheet_input(walk_analysis_6), s, renderer=FakeRenderer())
        assert_figures_inside(res, s.tile.background)


def test_unknown_layout_is_a_usage_error(walk_analysis_6):
    with pytest.raises(UsageError, match="layout"):
        render_sheet(sheet_input(walk_analysis_6), Scene(), layout="mosaic", renderer=FakeRenderer())


def test_render_analysis_sidecar_and_atomic_write(walk_analysis_6, tmp_path):
    s = render_analysis(walk_analysis_6, scene="paper", layout="strip", view="side", renderer=FakeRenderer())
    side = s.sidecar
    assert side["keyframes"] == walk_analysis_6.selection.keyframes.tolist()
    assert side["layout"] == "strip" and side["view"] == "side" and side["scene"]["name"] == "paper"
    assert side["camera"]["mode"] == "side" and side["camera"]["projection"] == "orthographic"
    assert len(side["tiles"]) == walk_analysis_6.selection.count
    json.dumps(side)
    png, js = tmp_path / "out" / "walk.png", tmp_path / "out" / "walk.json"
    write_summary(s, png, js)
    assert png.read_bytes() == s.png and json.loads(js.read_text()) == json.loads(json.dumps(side))
    assert sorted(p.name for p in png.parent.iterdir()) == ["walk.json", "walk.png"]  # no temp files left


def test_summarize_with_a_fake_renderer(walk_path):
    s = summarize(walk_path, count=4, scene="thumbnail", renderer=FakeRenderer())
    assert s.sidecar["params"]["count"] == 4 and s.png.startswith(b"\x89PNG")
    with pytest.raises(UsageError, match="^view: ") as info:
        summarize(walk_path, view="sideways", renderer=FakeRenderer())
    assert info.value.option == "view"


# --- issue #13 / #15 / #12: layouts that stay readable, the body mask, the score plot -------------

def test_card_shows_six_key_poses_large_in_time_order(cmu_dir):
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(cmu_dir / "135_06.amc")
    s = render_analysis(a, scene="card", layout="card", renderer=FakeRenderer())
    tiles = s.sidecar["tiles"]
    frames = [t["frame"] for t in tiles]
    assert len(frames) == 6 and frames == sorted(frames)
    assert set(frames) == set(a.selection.pick_order[:6].tolist())
    w, h = s.sidecar["image"]["width"], s.sidecar["image"]["height"]
    assert w <= 400 and h <= 450  # a compact card
    arr = np.asarray(Image.open(io.BytesIO(s.png)).convert("RGB")).astype(int)
    bg = np.array(load_scene("card").tile.background)
    for t in tiles:
        x0, y0, x1, y1 = t["box"]
        ys = np.nonzero((np.abs(arr[y0:y1, x0:x1] - bg).sum(-1) > 90).any(axis=1))[0]
        assert ys[-1] - ys[0] >= 100, t  # figures at least 100 px tall


def test_stages_are_separate_and_deterministic(walk_analysis_6):
    from kaihara_kf.render.atlas import render_tiles
    from kaihara_kf.render.compose import compose_tiles
    from kaihara_kf.render.page import draw_page, layout_page
    from kaihara_kf.render.plan import plan_sheet
    from kaihara_kf.render.png import encode_png

    inp, scene = sheet_input(walk_analysis_6), Scene()
    plan = plan_sheet(inp, scene, "grid")
    r = FakeRenderer()
    rendered = render_tiles(plan, scene, r)
    assert r.calls == rendered.passes == 1
    composed = compose_tiles(plan, rendered, scene)
    page = layout_page(inp, plan, scene)
    rgb, tiles = draw_page(inp, plan, composed, page, scene)
    assert rgb.shape == (page.size[1], page.size[0], 3) and rgb.dtype == np.uint8
    result = render_sheet(inp, scene, renderer=FakeRenderer())
    assert encode_png(rgb) == result.png
    assert [t.frame for t in tiles] == plan.frames.tolist() and result.tiles == tiles
    assert result.camera == plan.describe() and result.camera["tessellation"]["limb_sides"] == plan.detail.limb_sides
    assert set(result.timings) == {"plan", "cues", "render", "ghosts", "strokes", "compose", "layout", "draw", "png",
                                   "camera", "compose_total", "passes"}


def test_png_writer_is_plain_and_lossless():
    from kaihara_kf.render.png import encode_png

    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    png = encode_png(img)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), img)
    assert png == encode_png(img) and b"tEXt" not in png and b"tIME" not in png
