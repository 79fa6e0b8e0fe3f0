"""The page and its text: header, captions and plot titles that fit, fonts, counts in words."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from kaihara_kf.pipeline import sheet_input
from kaihara_kf.render.backend import FakeRenderer
from kaihara_kf.render.labels import load_font, text_width, wrap
from kaihara_kf.render.plan import STRIP_COLUMNS, plan_sheet
from kaihara_kf.render.plot import nice_step, score_title
from kaihara_kf.render.scenes import Scene, load_scene
from kaihara_kf.render.sheet import render_sheet


def _png(result):
    img = Image.open(io.BytesIO(result.png))
    assert img.format == "PNG" and img.size == tuple(result.size)
    return np.asarray(img.convert("RGB"))


def test_font_fallback_when_dejavu_is_absent(walk_analysis_6, monkeypatch):
    from kaihara_kf.render import labels

    labels.load_font.cache_clear()
    monkeypatch.setattr(labels, "FONT_CANDIDATES", ("/nonexistent/DejaVuSans{}.ttf",))
    try:
        res = render_sheet(sheet_input(walk_analysis_6), Scene(), renderer=FakeRenderer())
        assert len(res.png) > 1000
    finally:
        labels.load_font.cache_clear()


def test_long_strip_wraps_into_two_rows_without_cut_labels(cmu_dir):
    from kaihara_kf.pipeline import analyze_file
    from kaihara_kf.render import page as pg

    a = analyze_file(cmu_dir / "135_06.amc")  # 24 keyframes: once a 2116 px strip with "f1287 · 10…"
    scene = load_scene("thumbnail")
    res = render_sheet(sheet_input(a), scene, renderer=FakeRenderer())
    rows = sorted({t.box[1] for t in res.tiles})
    assert len(rows) == 2 and len(res.tiles) == 24
    assert max(sum(1 for t in res.tiles if t.box[1] == y) for y in rows) <= STRIP_COLUMNS
    assert res.size[0] < 1100
    # Every caption fits its tile whole: the layout never shortens one with an ellipsis.
    page = pg.layout_page(sheet_input(a), plan_sheet(sheet_input(a), scene, "strip"), scene)
    captions = [t.text for t in page.texts if t.font == "label" and "s" in t.text and "keyframes" not in t.text]
    assert captions and not any("…" in c for c in captions)
    font = load_font(scene.labels.size)
    for t in page.texts:
        assert "…" not in t.text or t.y < 40, t  # only the header may be cut
    for pl in page.placements:
        caption = [t for t in page.texts if t.y > pl.y + scene.tile.height and pl.x <= t.x < pl.x + scene.tile.width
                   and t.y < pl.y + scene.tile.height + 20]
        right = max(t.x + text_width(font, t.text) for t in caption)
        assert right <= pl.x + scene.tile.width + 1, caption


def test_header_names_the_method_and_the_plot_its_score(walk_analysis_6):
    from kaihara_kf.render import page as pg

    inp = sheet_input(walk_analysis_6)
    plan = plan_sheet(inp, Scene(), "grid")
    page = pg.layout_page(inp, plan, Scene())
    assert any(f"method {walk_analysis_6.selection.method}" in t.text for t in page.texts)
    from kaihara_kf import selection

    expected = getattr(selection, "SCORE_LABELS", {}).get(walk_analysis_6.selection.method,
                                                          f"selection score ({walk_analysis_6.selection.method})")
    assert score_title(inp) == expected
    labelled = sheet_input(walk_analysis_6)
    labelled.params.update(score_label="feature deviation d(p)", score_unit="m")
    assert score_title(labelled) == "feature deviation d(p) (m)"


def test_score_plot_is_bounded_for_any_fps_and_shows_nan(walk_analysis_6):
    import dataclasses

    for fps in (1e-200, 1e-3, 1.0, 1e4):
        assert 0 < nice_step((walk_analysis_6.poses.positions.shape[0] - 1) / fps) * 11 >= (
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




# --- issue #28: a one-keyframe sheet, counts in words --------------------------------------

def _header(page, below: int):
    return [t for t in page.texts if t.y < below]


def test_one_keyframe_thumbnail_is_as_wide_as_its_header(assets_dir):
    """Once 92 px wide with its header cut into a column ("1 keyframes (…", "view auto (az …")."""
    from kaihara_kf.pipeline import analyze_file
    from kaihara_kf.render import page as pg

    a = analyze_file(assets_dir / "sample_02.amc", count=1)
    inp, scene = sheet_input(a), load_scene("thumbnail")
    plan = plan_sheet(inp, scene, "strip")
    page = pg.layout_page(inp, plan, scene)
    (tile,) = page.placements
    header = _header(page, tile.y)
    title, facts = header[0], [t for t in header if t.font == "label" and t.text not in ("left", "right")]
    assert title.text == "sample_02"  # whole, beside the colour key
    assert len(facts) == pg.HEADER_LINES and not any("…" in t.text for t in header)
    text = " · ".join(t.text for t in facts)
    assert "· 1 keyframe ·" in text and "keyframes" not in text and "view auto (az" in text
    font = load_font(scene.labels.size)
    W = page.size[0]
    assert all(t.x + text_width(font, t.text) <= W - scene.sheet.padding for t in facts)
    assert W > 2 * (scene.tile.width + scene.sheet.padding)  # not the 92 px column
    # The single tile stands in the middle of the wider page, its caption whole.
    assert abs((tile.x + plan.camera.width / 2) - W / 2) <= 1
    res = render_sheet(inp, scene, renderer=FakeRenderer())
    assert res.size == page.size and len(res.tiles) == 1


def test_the_header_widens_a_sheet_only_as_far_as_it_needs(walk_analysis_6):
    from kaihara_kf.render import page as pg

    inp, scene = sheet_input(walk_analysis_6), load_scene("thumbnail")
    page = pg.layout_page(inp, plan_sheet(inp, scene, "strip"), scene)
    tiles_w = 6 * scene.tile.width + 5 * scene.sheet.padding
    assert page.size[0] == tiles_w + 2 * scene.sheet.padding  # six tiles: the tiles set the width
    font = load_font(scene.labels.size)
    parts = ["a" * 30, "b" * 30, "c" * 30]
    w2 = pg._header_width(font, parts, 2)
    assert len(wrap(font, parts, w2)) == 2 and len(wrap(font, parts, w2 - 1)) == 3


def test_counts_read_singular_for_one():
    import dataclasses

    from kaihara_kf.render import page as pg
    from kaihara_kf.render.sheet import SheetInput

    F = 40
    pos = np.zeros((F, 3, 3))
    pos[:, 1, 1], pos[:, 2, 1], pos[:, 2, 0] = 1.0, 1.7, np.linspace(0, 1, F)
    score = np.linspace(0, 1, F)
    score[7] = np.nan
    inp = SheetInput(name="one", fps=20.0, positions=pos, names=("Hips", "Spine", "Head"), parents=np.array([-1, 0, 1]),
                     landmarks={"root": 0}, keyframes=np.array([20]), uniform=np.array([20]), score=score, ground=0.0,
                     params={"method": "kaihara", "delta_frames": 1.0, "gamma_frames": 1.0})
    grid = pg._header_parts(inp, plan_sheet(inp, Scene(), "grid"))
    assert "1 keyframe" in grid and "40 frames" in grid and "δ 1, γ 1 frame" in grid
    assert score_title(inp).endswith("· 1 frame without a finite score (red)")
    assert "1 key pose" in pg._header_parts(inp, plan_sheet(inp, Scene(), "card"))
    one_frame = dataclasses.replace(inp, positions=pos[:1], score=score[:1], keyframes=np.array([0]),
                                    uniform=np.array([0]))
    assert "1 frame" in pg._header_parts(one_frame, plan_sheet(one_frame, Scene(), "grid"))
