"""Sheet composition with the no-GL FakeRenderer: layouts, labels' space, determinism, sidecars."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image

from kaihara_kf.errors import UsageError
from kaihara_kf.pipeline import render_analysis, sheet_input, summarize, write_summary
from kaihara_kf.render.backend import FakeRenderer, Renderer, get_renderer
from kaihara_kf.render.scenes import Scene, load_scene, scene_from_mapping
from kaihara_kf.render.sheet import display_offsets, render_sheet


@pytest.fixture(scope="module")
def walk_analysis_6(walk_clip):
    """The walk's :class:`Analysis` with exactly six keyframes."""
    from kaihara_kf.pipeline import analyze

    return analyze(walk_clip, count=6)


@pytest.fixture(scope="module")
def jump(jump_path):
    from kaihara_kf.pipeline import analyze_file

    return analyze_file(jump_path)


def _png(result):
    img = Image.open(io.BytesIO(result.png))
    assert img.format == "PNG" and img.size == tuple(result.size)
    return np.asarray(img.convert("RGB"))


def _assert_figures_inside(result, scene_bg):
    arr = _png(result)
    for tile in result.tiles:
        x0, y0, x1, y1 = tile.box
        assert tile.figure_box is not None, tile  # non-empty figure in every tile
        fx0, fy0, fx1, fy1 = tile.figure_box
        w, h = x1 - x0, y1 - y0
        assert fx0 >= 1 and fy0 >= 1 and fx1 <= w - 1 and fy1 <= h - 1, tile  # fully inside
        crop = arr[y0:y1, x0:x1]
        assert (np.abs(crop.astype(int) - scene_bg).sum(axis=-1) > 60).mean() > 0.01  # figure drawn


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
    _assert_figures_inside(res, Scene().tile.background)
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
    _assert_figures_inside(res, load_scene("thumbnail").tile.background)


def test_overlay_poses_do_not_overlap_and_keep_time_order(walk_analysis_6, jump):
    for a in (walk_analysis_6, jump):
        res = render_sheet(sheet_input(a), Scene(), layout="overlay", renderer=FakeRenderer())
        assert len(res.tiles) == 1 and res.tiles[0].row == "overlay"
        spans = res.spans
        assert len(spans) == a.selection.count
        for (a0, a1), (b0, b1) in zip(spans, spans[1:]):
            assert b0 > a1  # left to right in time order, no overlap
        _assert_figures_inside(res, Scene().tile.background)


def test_display_offsets_push_apart_and_pull_in():
    lo, hi = np.array([0.0, 0.1, 5.0]), np.array([1.0, 1.1, 6.0])
    off = display_offsets(lo, hi, gap=0.1, max_gap=0.5)
    placed_lo, placed_hi = lo + off, hi + off
    gaps = placed_lo[1:] - placed_hi[:-1]
    np.testing.assert_allclose(gaps, [0.1, 0.5])
    # Real spacing within the range is kept.
    off = display_offsets(np.array([0.0, 1.3]), np.array([1.0, 2.3]), gap=0.1, max_gap=0.5)
    np.testing.assert_allclose(off, 0.0)


def test_same_input_same_bytes(walk_analysis_6):
    a = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=FakeRenderer()).png
    b = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=FakeRenderer()).png
    assert a == b
    assert b"tIME" not in a and b"tEXt" not in a and b"iTXt" not in a


def test_scene_controls_look(walk_analysis_6):
    paper = load_scene("paper")
    res = render_sheet(sheet_input(walk_analysis_6), paper, renderer=FakeRenderer())
    arr = _png(res)
    assert tuple(arr[0, 0]) == (255, 255, 255)
    assert len({t.box[1] for t in res.tiles}) == 2  # keyframes row above evenly spaced row
    no_header = scene_from_mapping({"sheet": {"header": False, "plot": False}})
    small = render_sheet(sheet_input(walk_analysis_6), no_header, renderer=FakeRenderer())
    assert small.size[1] < res.size[1] and small.tiles[0].box[1] < 40
    for kind in ("grid", "none"):
        s = scene_from_mapping({"floor": {"kind": kind}})
        res = render_sheet(sheet_input(walk_analysis_6), s, renderer=FakeRenderer())
        _assert_figures_inside(res, s.tile.background)


def test_unknown_layout_is_a_usage_error(walk_analysis_6):
    with pytest.raises(UsageError, match="layout"):
        render_sheet(sheet_input(walk_analysis_6), Scene(), layout="mosaic", renderer=FakeRenderer())


def test_font_fallback_when_dejavu_is_absent(walk_analysis_6, monkeypatch):
    from kaihara_kf.render import sheet

    sheet.load_font.cache_clear()
    monkeypatch.setattr(sheet, "FONT_CANDIDATES", ("/nonexistent/DejaVuSans{}.ttf",))
    try:
        res = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=FakeRenderer())
        assert len(res.png) > 1000
    finally:
        sheet.load_font.cache_clear()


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

def test_long_strip_wraps_into_two_rows_without_cut_labels(cmu_dir):
    from kaihara_kf.render import sheet
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(cmu_dir / "135_06.amc")  # 24 keyframes: once a 2116 px strip with "f1287 · 10…"
    scene = load_scene("thumbnail")
    res = render_sheet(sheet_input(a), scene, renderer=FakeRenderer())
    rows = sorted({t.box[1] for t in res.tiles})
    assert len(rows) == 2 and len(res.tiles) == 24
    assert max(sum(1 for t in res.tiles if t.box[1] == y) for y in rows) <= sheet.STRIP_COLUMNS
    assert res.size[0] < 1100
    # Every caption fits its tile whole: the layout never shortens one with an ellipsis.
    page = sheet.layout_page(sheet_input(a), sheet.plan_sheet(sheet_input(a), scene, "strip"), scene)
    captions = [t.text for t in page.texts if t.font == "label" and "s" in t.text and "keyframes" not in t.text]
    assert captions and not any("…" in c for c in captions)
    font = sheet.load_font(scene.labels.size)
    for t in page.texts:
        assert "…" not in t.text or t.y < 40, t  # only the header may be cut
    for pl in page.placements:
        caption = [t for t in page.texts if t.y > pl.y + scene.tile.height and pl.x <= t.x < pl.x + scene.tile.width
                   and t.y < pl.y + scene.tile.height + 20]
        right = max(t.x + sheet._text_w(font, t.text) for t in caption)
        assert right <= pl.x + scene.tile.width + 1, caption


def test_strip_of_many_keyframes_shows_the_most_important(cmu_dir):
    from kaihara_kf.render import sheet
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(cmu_dir / "135_06.amc", count=40)
    inp = sheet_input(a)
    res = render_sheet(inp, load_scene("thumbnail"), renderer=FakeRenderer())
    shown = [t.frame for t in res.tiles]
    n = 2 * sheet.STRIP_COLUMNS
    assert len(shown) == n and shown == sorted(shown)  # time order
    assert set(shown) == set(a.selection.pick_order[:n].tolist())  # the first picked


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


def _synthetic_input(with_mask: bool):
    """A walking stick body with a floor-level root node far behind it and a long finger tip."""
    from kaihara_kf.render.sheet import SheetInput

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
    from kaihara_kf.render import sheet

    scene = Scene()
    masked = sheet.plan_sheet(_synthetic_input(True), scene, "grid")
    full = sheet.plan_sheet(_synthetic_input(False), scene, "grid")
    # The far reference node and the finger tip no longer shrink every figure to fit them.
    assert masked.camera.metres_per_pixel < 0.8 * full.camera.metres_per_pixel
    for t, fig in enumerate(masked.figures):
        assert {0, 9}.isdisjoint(masked.body.segments.ravel().tolist())
        px = masked.camera.project(fig.points, t)
        inside = (px[:, 0] >= 0) & (px[:, 0] <= masked.camera.width) & (px[:, 1] >= 0) & (px[:, 1] <= masked.camera.height)
        assert inside[masked.body.drawn].all() and not inside[[0, 9]].any()
    res = render_sheet(_synthetic_input(True), scene, renderer=FakeRenderer())
    _assert_figures_inside(res, scene.tile.background)


def test_header_names_the_method_and_the_plot_its_score(walk_analysis_6):
    from kaihara_kf.render import sheet

    inp = sheet_input(walk_analysis_6)
    plan = sheet.plan_sheet(inp, Scene(), "grid")
    page = sheet.layout_page(inp, plan, Scene())
    assert any(f"method {walk_analysis_6.selection.method}" in t.text for t in page.texts)
    from kaihara_kf import selection

    expected = getattr(selection, "SCORE_LABELS", {}).get(walk_analysis_6.selection.method,
                                                          f"selection score ({walk_analysis_6.selection.method})")
    assert sheet._score_title(inp) == expected
    labelled = sheet_input(walk_analysis_6)
    labelled.params.update(score_label="feature deviation d(p)", score_unit="m")
    assert sheet._score_title(labelled) == "feature deviation d(p) (m)"


def test_score_plot_is_bounded_for_any_fps_and_shows_nan(walk_analysis_6):
    import dataclasses

    from kaihara_kf.render import sheet

    for fps in (1e-200, 1e-3, 1.0, 1e4):
        assert 0 < sheet._nice_step((walk_analysis_6.poses.positions.shape[0] - 1) / fps) * 11 >= (
            walk_analysis_6.poses.positions.shape[0] - 1) / fps
    tiny = dataclasses.replace(sheet_input(walk_analysis_6), fps=1e-200)
    res = render_sheet(tiny, load_scene("thumbnail"), layout="grid", renderer=FakeRenderer())  # once endless
    assert res.png.startswith(b"\x89PNG")
    score = np.array(walk_analysis_6.selection.score, dtype=float)
    score[40:90] = np.nan
    holed = dataclasses.replace(sheet_input(walk_analysis_6), score=score)
    clean = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=FakeRenderer())
    shown = render_sheet(holed, Scene(), renderer=FakeRenderer())
    a, b = _png(clean), _png(shown)
    y0 = max(t.box[3] for t in clean.tiles)
    diff = np.abs(a[y0:].astype(int) - b[y0:].astype(int)).sum(-1) > 30
    red = (b[y0:, :, 0].astype(int) - b[y0:, :, 2]) > 40
    assert (diff & red).sum() > 200  # the gap is marked, not drawn as zero


def test_stages_are_separate_and_deterministic(walk_analysis_6):
    from kaihara_kf.render import sheet

    inp, scene = sheet_input(walk_analysis_6), Scene()
    plan = sheet.plan_sheet(inp, scene, "grid")
    r = FakeRenderer()
    rendered = sheet.render_tiles(plan, scene, r)
    assert r.calls == rendered.passes == 1
    composed = sheet.compose_tiles(plan, rendered, scene)
    page = sheet.layout_page(inp, plan, scene)
    png, tiles = sheet.draw_page(inp, plan, composed, page, scene)
    assert png == render_sheet(inp, scene, renderer=FakeRenderer()).png
    assert [t.frame for t in tiles] == plan.frames.tolist()
    # plan_tiles still unpacks for older callers.
    body, view, figs, grounds, cam = sheet.plan_tiles(inp, scene, plan.frames)
    assert len(figs) == len(plan.frames) and cam.metres_per_pixel == plan.camera.metres_per_pixel


def test_png_writer_is_plain_and_lossless():
    from kaihara_kf.render.sheet import encode_png

    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    png = encode_png(img)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), img)
    assert png == encode_png(img) and b"tEXt" not in png and b"tIME" not in png
