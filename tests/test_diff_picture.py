"""The diff sheet: which moments it shows (fake renderer), and what its tiles look like (real OSMesa):
NEW in its colours, OLD's grey ghost where OLD's limb was, the changed limb glowing."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from _motion_edits import add_to_channel, copy_clip, edit_amc, turn_and_move_root
from kaihara_kf.diff import diff_files, read_version
from kaihara_kf.diff.picture import GHOST_ALPHA, GHOST_RGB, MARK_ALPHA, MARK_RGB, MAX_TILES, choose_moments, render_diff
from kaihara_kf.render.scenes import Scene


@pytest.fixture(scope="module")
def walk(cmu_dir) -> Path:
    return cmu_dir / "02_01.amc"


@pytest.fixture(scope="module")
def keyframes(walk):
    from kaihara_kf.pipeline import analyze_file

    return analyze_file(walk).selection.keyframes


@pytest.fixture(scope="module")
def thigh(walk, tmp_path_factory):
    edit = add_to_channel("lfemur", 0, 20.0, range(100, 150))
    new = copy_clip(walk, tmp_path_factory.mktemp("thigh"), amc_text=edit_amc(walk.read_text(), edit))
    return diff_files(walk, new)


@pytest.fixture(scope="module")
def osmesa():
    from kaihara_kf.render.backend import get_renderer

    return get_renderer("osmesa")


def _rgb(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int64)


def _joint(result, name: str) -> int:
    return [result.new.poses.names[b] for b in result.match.new].index(name)


# --- which moments (no GL) ------------------------------------------------------------------------


def test_moments_are_the_peak_then_keyframes_inside_the_change(thigh, keyframes):
    moments = choose_moments(thigh, keyframes)
    rows = [r for r, _ in moments]
    assert rows == sorted(rows) and len(rows) <= MAX_TILES
    kinds = dict(moments)
    (peak,) = [r for r, k in moments if k == "largest"]
    assert thigh.timeline.frames[peak] == thigh.ranges[0].peak_frame
    inside = [int(k) for k in keyframes if 100 <= k <= 149]
    frames = [int(thigh.timeline.frames[r]) for r in rows]
    assert all(100 <= f <= 149 for f in frames)
    assert {int(thigh.timeline.frames[r]) for r, k in kinds.items() if k == "keyframe"} <= set(inside)


def test_moments_of_an_unchanged_clip_are_its_keyframes(walk, keyframes):
    same = diff_files(walk, walk)
    moments = choose_moments(same, keyframes)
    assert 1 <= len(moments) <= 6 and all(k == "keyframe" for _, k in moments)
    assert {int(same.timeline.frames[r]) for r, _ in moments} <= {int(k) for k in keyframes}


def test_the_fake_renderer_lays_out_one_numbered_tile_per_moment(thigh, keyframes):
    from kaihara_kf.render.backend import FakeRenderer

    pic = render_diff(thigh, keyframes=keyframes, renderer=FakeRenderer(), name="walk")
    img = _rgb(pic.png)
    assert img.shape[1::-1] == pic.size
    assert [t.frame for t in pic.tiles] == [int(thigh.timeline.frames[r]) for r, _ in choose_moments(thigh, keyframes)]
    bg = np.array(Scene().tile.background)
    for t in pic.tiles:
        x0, y0, x1, y1 = t.box
        assert 0 <= x0 < x1 <= pic.size[0] and 0 <= y0 < y1 <= pic.size[1]
        assert t.parts == ("left leg",) and t.deviation_m > 0.2
        crop = img[y0:y1, x0:x1]
        assert (np.abs(crop - bg).sum(-1) > 90).mean() > 0.02  # a figure in every tile
        inside = (t.new_px[:, 0] > x0) & (t.new_px[:, 0] < x1) & (t.new_px[:, 1] > y0) & (t.new_px[:, 1] < y1)
        assert inside.all() and ((t.old_px[:, 0] > x0) & (t.old_px[:, 0] < x1)).all()
    assert pic.ghost == "where its file puts it"


# --- what the tiles look like (OSMesa) --------------------------------------------------------------


def _near(img, xy, r: int = 2) -> np.ndarray:
    x, y = (int(round(v)) for v in xy)
    return img[y - r:y + r + 1, x - r:x + r + 1].reshape(-1, 3)


def test_new_in_colour_over_the_grey_ghost_and_the_changed_leg_glows(thigh, keyframes, osmesa):
    pic = render_diff(thigh, keyframes=keyframes, renderer=osmesa, name="walk")
    img = _rgb(pic.png)
    tile = next(t for t in pic.tiles if t.kind == "largest")
    x0, y0, x1, y1 = tile.box
    ankle = _joint(thigh, "ltibia")  # the end of the shin: the ankle
    # NEW's left ankle is drawn in NEW's left colour (blue).
    new_px = _near(img, tile.new_px[ankle])
    left = np.array(Scene().figure.left)
    assert np.abs(new_px - left).sum(-1).min() < 60, new_px
    # Where OLD's left foot was (the leg point farthest from NEW's figure): the ghost, a
    # neutral grey between the ghost colour and the white tile (no blue, orange or pink).
    leg = [k for k, p in enumerate(thigh.match.part) if p == "left leg"]
    away = max(leg, key=lambda k: np.hypot(*(tile.new_px - tile.old_px[k]).T).min())
    assert np.hypot(*(tile.new_px - tile.old_px[away]).T).min() > 15
    around = _near(img, tile.old_px[away], 4)
    neutral = (around.max(-1) - around.min(-1)) < 30
    assert neutral.all(), around  # only greys (and white) there
    lightest = 255 - GHOST_ALPHA * (255 - max(GHOST_RGB)) * 0.5
    ghost = neutral & (around.mean(-1) > 150) & (around.mean(-1) < lightest)
    assert ghost.sum() >= 20, around
    # OLD's changed bones are dashed over everything, in a dark grey: along OLD's thigh.
    dash = np.array([int(c * 0.62) for c in GHOST_RGB])
    hip, knee = tile.old_px[_joint(thigh, "lhipjoint")], tile.old_px[_joint(thigh, "lfemur")]
    on_line = np.concatenate([_near(img, hip + u * (knee - hip), 1) for u in np.linspace(0.2, 0.8, 12)])
    assert (np.abs(on_line - dash).sum(-1) < 30).sum() >= 6
    # The changed leg glows: the mark colour around NEW's left leg, nowhere near the right foot.
    crop = img[y0:y1, x0:x1]
    glow = np.array([255 + MARK_ALPHA * (c - 255) for c in MARK_RGB])
    pink = np.abs(crop - glow).sum(-1) < 45
    assert pink.sum() > 150
    ys, xs = np.nonzero(pink)
    knee = tile.new_px[_joint(thigh, "lfemur")] - np.array([x0, y0])
    right_foot = tile.new_px[_joint(thigh, "rfoot")] - np.array([x0, y0])
    d_knee = np.hypot(xs - knee[0], ys - knee[1]).min()
    assert d_knee < 15
    assert not (np.hypot(xs - right_foot[0], ys - right_foot[1]) < 4).any()
    # The same input gives the same bytes.
    assert render_diff(thigh, keyframes=keyframes, renderer=osmesa, name="walk").png == pic.png


def test_an_unchanged_clip_has_no_ghost_and_no_glow(walk, keyframes, osmesa):
    pic = render_diff(diff_files(walk, walk), keyframes=keyframes, renderer=osmesa, name="walk")
    img = _rgb(pic.png)
    glow = np.array([255 + MARK_ALPHA * (c - 255) for c in MARK_RGB])
    for t in pic.tiles:
        x0, y0, x1, y1 = t.box
        crop = img[y0:y1, x0:x1]
        assert (np.abs(crop - glow).sum(-1) < 45).sum() == 0
        assert np.allclose(t.new_px, t.old_px)


def test_a_turned_capture_shows_the_ghost_where_it_was(walk, osmesa, tmp_path):
    edit = turn_and_move_root(read_version(walk).clip.skeleton, 90.0, (0.8, 0.0, 0.0))
    moved = diff_files(walk, copy_clip(walk, tmp_path, amc_text=edit_amc(walk.read_text(), edit)))
    pic = render_diff(moved, renderer=osmesa, name="walk")
    assert pic.ghost == "where its file puts it" and pic.tiles
    img = _rgb(pic.png)
    t = pic.tiles[-1]
    head = _joint(moved, "head")
    assert np.linalg.norm(t.old_px[head] - t.new_px[head]) > 20  # the two stand apart
    ghost_px = _near(img, t.old_px[_joint(moved, "lowerback")], 1)
    assert ((ghost_px.max(-1) - ghost_px.min(-1)) < 30).all() and ghost_px.mean() < 235
