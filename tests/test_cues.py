"""Motion cues (issue #26): trails of the hands and feet, the root path, ghosts — geometry, pixels, sidecar.

The keyframes here come from explicit frames or from ``method="kaihara"`` with a
count, and the assertions are properties any sensible selection keeps (a kick's
trail is on the kicking foot; a planted foot gets none), so a new default selection
does not move them.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
from PIL import Image

from kaihara_kf.pipeline import analyze_file, render_analysis, sheet_input
from kaihara_kf.render.backend import FakeRenderer
from kaihara_kf.render.cues import (AUTO_TRAIL_LAYOUTS, TRAIL_MIN_MOVE_M, CueSettings, plan_cues, previous_frames,
                                    resolve_cues)
from kaihara_kf.render.plan import plan_sheet
from kaihara_kf.render.scenes import Scene, load_scene


def _external(*parts):
    from conftest import SHARED, _require  # the shared data rule: skip locally, fail in CI

    return _require(SHARED / "data" / "external").joinpath(*parts)


@pytest.fixture(scope="module")
def kick():
    """Bandai-Namco's ``kick_normal_001`` (30 fps, cm): kicks with one leg, standing on the other."""
    return analyze_file(_external("bandai-namco", "dataset-1_kick_normal_001.bvh"), method="kaihara", count=8)


@pytest.fixture(scope="module")
def renderer():
    from kaihara_kf.render.backend import get_renderer

    return get_renderer("osmesa")


def _feet(inp):
    """``(kicking, standing)`` toe landmarks, from the data: the kicking toes rise highest."""
    lm = inp.landmarks
    high = {n: float(inp.positions[:, lm[n], 1].max() - inp.ground) for n in ("ltoes", "rtoes")}
    kicking = max(high, key=high.get)
    return kicking, ("ltoes" if kicking == "rtoes" else "rtoes"), high


def _apex_input(kick):
    """The kick's sheet input with two explicit keyframes: 0.5 s before the kick's apex, and the apex."""
    inp = sheet_input(kick)
    kicking, _, _ = _feet(inp)
    apex = int(np.argmax(inp.positions[:, inp.landmarks[kicking], 1]))
    before = apex - int(round(0.5 * inp.fps))
    frames = np.array([before, apex], dtype=np.int64)
    return dataclasses.replace(inp, keyframes=frames, uniform=frames, pick_order=frames), apex


def test_a_kicks_trail_is_on_the_kicking_foot_and_the_planted_foot_has_none(kick):
    inp, apex = _apex_input(kick)
    kicking, standing, high = _feet(inp)
    assert high[kicking] > 0.8 and high[standing] < 0.15  # a high kick, the other foot on the floor
    plan = plan_sheet(inp, Scene(), "grid")
    cues = plan_cues(inp, plan, CueSettings(trails=True))
    at_apex = [t for t in cues.trails if t.frame == apex and plan.rows[t.tile] == "keyframes"]
    names = {t.name for t in at_apex}
    assert kicking in names and standing not in names
    trail = next(t for t in at_apex if t.name == kicking)
    # Over the half second before the apex, the kicking toes travel well over half a metre,
    # on the kicking side, from the previous keyframe to this one, ending at the toes.
    assert trail.start == apex - int(round(0.5 * inp.fps)) and trail.length_m > 0.6
    toes = inp.landmarks[kicking]
    assert trail.side == int(plan.body.sides[toes]) != 0
    assert np.allclose(trail.points[-1], inp.positions[apex, toes])
    steps = np.linalg.norm(np.diff(inp.positions[trail.start:apex + 1, toes], axis=0), axis=1).sum()
    assert trail.length_m == pytest.approx(steps)
    # The planted foot really is still there: it stays within the threshold of its place.
    foot = inp.positions[trail.start:apex + 1, inp.landmarks[standing]]
    assert np.linalg.norm(foot - foot[-1], axis=1).max() < TRAIL_MIN_MOVE_M


def test_with_a_real_selection_the_kicking_foot_has_the_longer_trail(kick):
    inp = sheet_input(kick)
    kicking, standing, _ = _feet(inp)
    plan = plan_sheet(inp, Scene(), "grid")
    cues = plan_cues(inp, plan, CueSettings(trails=True))
    by_tile: dict = {}
    for t in cues.trails:
        by_tile.setdefault(t.tile, {})[t.name] = t.length_m
    assert any(kicking in d for d in by_tile.values())
    for tile, d in by_tile.items():  # wherever the standing foot shuffled, the kicking one moved more
        if standing in d:
            assert d.get(kicking, 0.0) > d[standing], (tile, d)


def test_a_static_clip_has_no_trails_and_no_root_path():
    a = analyze_file(_external("cmu-fairmotion", "pfnn_hierarchy.bvh"))  # 60 identical T-pose frames
    inp = sheet_input(a)
    for layout in ("grid", "overlay"):
        plan = plan_sheet(inp, Scene(), layout)
        cues = plan_cues(inp, plan, CueSettings(trails=True, root_path=True))
        assert cues.trails == () and cues.root_path is None
    res = render_analysis(a, layout="grid", trails=True, renderer=FakeRenderer())
    assert all(t["trails"] == [] for t in res.sidecar["tiles"]) and res.sidecar["motion"]["root_path"] is False


def test_overlay_trails_join_the_poses_at_their_display_places(walk_analysis):
    inp = sheet_input(walk_analysis)
    plan = plan_sheet(inp, Scene(), "overlay")
    cues = plan_cues(inp, plan, resolve_cues(Scene(), "overlay"))
    assert cues.trails and cues.root_path is not None
    k = plan.keyframes.tolist()
    for t in cues.trails:
        i = k.index(t.frame)
        assert np.allclose(t.points[-1], plan.figures[i].points[t.point])  # ends at this pose's hand or foot
        if i > 0:
            assert t.start == k[i - 1]
            assert np.allclose(t.points[0], plan.figures[i - 1].points[t.point])  # starts at the previous pose's
    # The root path passes under every pose, at its display place.
    root = inp.landmarks["root"]
    assert np.allclose(cues.root_path.marks[:, [0, 2]], np.stack([f.points[root] for f in plan.figures])[:, [0, 2]])


def test_previous_frames_follow_each_row(walk_analysis):
    inp = sheet_input(walk_analysis)
    plan = plan_sheet(inp, Scene(), "grid")
    prev = previous_frames(inp, plan)
    k, u = np.asarray(inp.keyframes), np.asarray(inp.uniform)
    rows = np.array(plan.rows)
    assert prev[rows == "keyframes"].tolist() == [0] + k[:-1].tolist()
    assert prev[rows == "uniform"].tolist() == [0] + u[:-1].tolist()


def test_where_cues_are_on_by_default():
    sc = Scene()
    for layout in ("grid", "strip", "overlay", "card"):
        c = resolve_cues(sc, layout)
        assert c.trails == (layout in AUTO_TRAIL_LAYOUTS) and c.ghosts == 0
        assert c.root_path == (layout == "overlay")  # the card: trails, but no root path under the feet
    assert resolve_cues(sc, "grid", trails=True).root_path and not resolve_cues(sc, "overlay", trails=False).any
    assert resolve_cues(sc, "grid", ghosts=3) == CueSettings(ghosts=3)
    no_floor = dataclasses.replace(sc, floor=dataclasses.replace(sc.floor, kind="none"))
    assert not resolve_cues(no_floor, "grid", trails=True).root_path  # tiles: the path needs a floor
    assert resolve_cues(no_floor, "overlay").root_path
    off = dataclasses.replace(sc, motion=dataclasses.replace(sc.motion, trails="off", ghosts=2))
    assert resolve_cues(off, "overlay") == CueSettings(ghosts=2)


def _stages(inp, scene, layout, renderer, settings, ghosts=None):
    """``(plan, rendered, plain, with cues, cues)`` composed atlases, the stages run by hand."""
    from kaihara_kf.render.atlas import render_tiles
    from kaihara_kf.render.compose import Underlay, compose_tiles
    from kaihara_kf.render.ghosts import render_ghosts
    from kaihara_kf.render.strokes import draw_strokes

    plan = plan_sheet(inp, scene, layout)
    cues = plan_cues(inp, plan, settings)
    rendered = render_tiles(plan, scene, renderer)
    plain = compose_tiles(plan, rendered, scene).rgb.astype(int)
    atlas = render_ghosts(plan, ghosts, scene, renderer) if ghosts is not None else None
    under = Underlay(ghosts=atlas, ghost_alpha=ghosts.alpha if ghosts else 1.0,
                     strokes=draw_strokes(plan, cues, rendered, scene))
    return plan, rendered, plain, compose_tiles(plan, rendered, scene, under=under).rgb.astype(int), cues


def test_trail_pixels_lie_along_the_projected_path_in_the_side_colour_behind_the_figure(kick, renderer):
    inp, apex = _apex_input(kick)
    kicking, _, _ = _feet(inp)
    scene = Scene()
    plan, rendered, plain, drawn, cues = _stages(inp, scene, "grid", renderer, CueSettings(trails=True))
    changed = np.abs(drawn - plain).sum(-1) > 0
    opaque = rendered.atlas[..., 3] == 255
    assert changed.any() and not (changed & opaque).any()  # the body hides every trail
    # Every changed pixel lies within a few pixels of some projected trail.
    near = np.zeros_like(changed)
    for t in cues.trails:
        ox, oy = rendered.origins[t.tile].tolist()
        px = plan.camera.project(t.points, t.tile)
        dense = np.concatenate([np.linspace(a, b, 8, endpoint=False) for a, b in zip(px[:-1], px[1:])] + [px[-1:]])
        for x, y in np.round(dense).astype(int):
            near[max(oy + y - 4, 0):oy + y + 5, max(ox + x - 4, 0):ox + x + 5] = True
    assert not (changed & ~near).any()
    # Along the kicking toes' trail, the recent half, clear of the figure: the kicking side's colour.
    trail = next(t for t in cues.trails if t.frame == apex and t.name == kicking and plan.rows[t.tile] == "keyframes")
    side_rgb = np.array(scene.figure.right if kicking == "rtoes" else scene.figure.left)
    other_rgb = np.array(scene.figure.left if kicking == "rtoes" else scene.figure.right)
    ox, oy = rendered.origins[trail.tile].tolist()
    px = np.round(plan.camera.project(trail.points[len(trail.points) // 2:], trail.tile)).astype(int)
    samples = [(oy + y, ox + x) for x, y in px if 0 <= x < plan.camera.width and 0 <= y < plan.camera.height
               and not opaque[oy + y, ox + x]]
    assert len(samples) >= 3
    got = np.array([drawn[y, x] - plain[y, x] for y, x in samples], dtype=float)  # what the trail added
    want = side_rgb - np.array(scene.tile.background)
    cos = (got @ want) / (np.linalg.norm(got, axis=1) * np.linalg.norm(want) + 1e-9)
    assert np.median(cos) > 0.95 and np.median(np.linalg.norm(got, axis=1)) > 0.3 * np.linalg.norm(want)
    away = other_rgb - np.array(scene.tile.background)
    assert np.median((got @ away) / (np.linalg.norm(got, axis=1) * np.linalg.norm(away) + 1e-9)) < 0.9


def test_trails_fade_towards_the_past(kick, renderer):
    inp, apex = _apex_input(kick)
    kicking, _, _ = _feet(inp)
    plan, rendered, plain, drawn, cues = _stages(inp, Scene(), "grid", renderer, CueSettings(trails=True))
    trail = next(t for t in cues.trails if t.frame == apex and t.name == kicking and plan.rows[t.tile] == "keyframes")
    ox, oy = rendered.origins[trail.tile].tolist()
    px = np.round(plan.camera.project(trail.points, trail.tile)).astype(int)
    strength = []
    for x, y in px:
        if 0 <= x < plan.camera.width and 0 <= y < plan.camera.height and rendered.atlas[oy + y, ox + x, 3] == 0:
            strength.append(float(np.abs(drawn[oy + y, ox + x] - plain[oy + y, ox + x]).sum()))
    third = len(strength) // 3
    assert third >= 2 and np.mean(strength[:third]) < 0.5 * np.mean(strength[-third:])


def test_root_path_is_drawn_on_the_floor_of_every_tile(walk_analysis, renderer):
    inp = sheet_input(walk_analysis)
    scene = Scene()
    plan, rendered, plain, drawn, cues = _stages(inp, scene, "grid", renderer, CueSettings(root_path=True))
    assert cues.root_path is not None and cues.trails == ()
    changed = np.abs(drawn - plain).sum(-1) > 0
    h, w = plan.camera.height, plan.camera.width
    for t, (ox, oy) in enumerate(rendered.origins.tolist()):  # per tile
        tile = changed[oy:oy + h, ox:ox + w]
        assert tile.mean() > 0.002, t
        ys = np.nonzero(tile.any(axis=1))[0]
        # On the floor: the path's rows are the floor's, below the figure's middle.
        floor_y = plan.camera.project(np.array([[0.0, plan.grounds[t], 0.0]]) * [0, 1, 0]
                                      + plan.camera.targets[t] * [1, 0, 1], t)[0, 1]
        assert abs(np.median(ys) - floor_y) < 0.06 * h, t


def test_ghosts_are_evenly_spaced_faded_figures_behind_the_sheets(walk_analysis, renderer):
    from kaihara_kf.render.ghosts import GHOST_TOLERANCE_PX, ghost_frames, inbetween_ghosts

    assert ghost_frames(0, 100, 3).tolist() == [25, 50, 75]
    assert ghost_frames(10, 12, 3).tolist() == [11] and ghost_frames(10, 11, 3).size == 0
    inp = sheet_input(walk_analysis)
    scene = Scene()
    plan = plan_sheet(inp, scene, "grid")
    cues = plan_cues(inp, plan, CueSettings(ghosts=2))
    ghosts = inbetween_ghosts(inp, plan, scene, 2, cues.starts)
    for t, (s, f) in enumerate(zip(cues.starts.tolist(), plan.frames.tolist())):
        assert ghosts.tile_frames(t) == ghost_frames(s, f, 2).tolist()
    assert ghosts.detail.triangles(plan.body) < plan.detail.triangles(plan.body)  # cheaper than the figures
    assert GHOST_TOLERANCE_PX > 0.3
    _, rendered, plain, drawn, _ = _stages(inp, scene, "grid", renderer, CueSettings(ghosts=2), ghosts)
    changed = np.abs(drawn - plain).sum(-1) > 0
    assert changed.mean() > 0.01 and not (changed & (rendered.atlas[..., 3] == 255)).any()
    # Faded: where a ghost is over the plain white tile, it stays light.
    bg = np.array(scene.tile.background)
    clear = changed & (np.abs(plain - bg).sum(-1) == 0)
    assert clear.any() and drawn[clear].mean() > 150


def test_a_ghost_out_of_its_tile_never_shows_in_the_neighbours(walk_analysis, renderer):
    from kaihara_kf.render.ghosts import make_ghosts, render_ghosts

    inp = sheet_input(walk_analysis)
    scene = Scene()
    plan = plan_sheet(inp, scene, "strip")
    cam = plan.camera
    shift = 0.75 * 2 * cam.half_width * cam.view.right  # three quarters of a tile to the right
    ghosts = make_ghosts(plan, plan.figures[0].points + shift, [0], scene)
    assert len(ghosts.figures) == 1
    atlas = render_ghosts(plan, ghosts, scene, renderer)
    from kaihara_kf.render.atlas import render_tiles

    origins = render_tiles(plan, scene, FakeRenderer()).origins
    (ox, oy), (nx, ny) = origins[0].tolist(), origins[1].tolist()
    own, neighbour = atlas[oy:oy + cam.height, ox:ox + cam.width], atlas[ny:ny + cam.height, nx:nx + cam.width]
    assert own[..., 3].any() and own[:, -1, 3].any()  # cut at its own tile's edge
    assert not neighbour[..., 3].any() and not atlas[..., 3].sum() > own[..., 3].sum()
    far = make_ghosts(plan, plan.figures[0].points + 3 * shift, [0], scene)
    assert len(far.figures) == 0  # wholly outside its tile: not drawn


def test_sidecar_lists_trails_and_ghosts_per_tile(walk_path):
    a = analyze_file(walk_path, method="kaihara", count=5)
    plain = render_analysis(a, renderer=FakeRenderer())
    assert "trails" not in plain.sidecar["tiles"][0] and plain.sidecar["motion"]["trails"] is False
    s = render_analysis(a, renderer=FakeRenderer(), trails=True, ghosts=2)
    motion = s.sidecar["motion"]
    assert motion["trails"] and motion["ghosts"] == 2 and motion["trail_min_move_m"] == TRAIL_MIN_MOVE_M
    inp = sheet_input(a)
    plan = plan_sheet(inp, Scene(), "grid")
    cues = plan_cues(inp, plan, resolve_cues(Scene(), "grid", True, 2))
    assert motion["root_path"] == (cues.root_path is not None)
    for t, tile in enumerate(s.sidecar["tiles"]):
        assert tile["trails"] == cues.tile_trails(t)
        for tr in tile["trails"]:
            assert tr["frame"] == tile["frame"] and tr["side"] in ("left", "right") and tr["length_m"] > 0
            assert tr["point"] in ("lhand", "rhand", "ltoes", "rtoes", "lfoot", "rfoot")
        assert all(tr_f < tile["frame"] for tr_f in tile["ghosts"]) and len(tile["ghosts"]) <= 2
    assert sum(len(t["trails"]) for t in s.sidecar["tiles"]) > 0
    assert s.png != plain.png


def test_no_cues_draws_the_same_bytes_as_before(walk_analysis):
    from kaihara_kf.render.atlas import render_tiles
    from kaihara_kf.render.compose import Underlay, compose_tiles

    inp, scene = sheet_input(walk_analysis), Scene()
    plan = plan_sheet(inp, scene, "grid")
    rendered = render_tiles(plan, scene, FakeRenderer())
    a = compose_tiles(plan, rendered, scene).rgb
    b = compose_tiles(plan, rendered, scene, under=Underlay()).rgb
    assert np.array_equal(a, b)
    from kaihara_kf.render.sheet import render_sheet

    assert render_sheet(inp, scene, renderer=FakeRenderer()).png == \
        render_sheet(inp, scene, renderer=FakeRenderer(), trails=False, ghosts=0).png


def test_cue_sheets_are_deterministic_and_look_right_on_the_real_renderer(kick, renderer):
    a = render_analysis(kick, layout="overlay", ghosts=2, renderer=renderer)
    b = render_analysis(kick, layout="overlay", ghosts=2, renderer=renderer)
    assert a.png == b.png
    img = np.asarray(Image.open(io.BytesIO(a.png)).convert("RGB")).astype(int)
    right = np.array(Scene().figure.right)
    assert (np.abs(img - right).sum(-1) < 60).mean() > 0.002  # the kicking leg and its trails


def test_scene_motion_table_is_checked(tmp_path):
    from kaihara_kf.errors import SceneError

    good = tmp_path / "cues.toml"
    good.write_text('[motion]\ntrails = "on"\nroot_path = "off"\nghosts = 3\n')
    sc = load_scene(good)
    assert (sc.motion.trails, sc.motion.root_path, sc.motion.ghosts) == ("on", "off", 3)
    assert resolve_cues(sc, "grid") == CueSettings(trails=True, root_path=False, ghosts=3)
    for text, key in (('[motion]\ntrails = "sometimes"\n', "motion.trails"), ("[motion]\nghosts = 9\n", "motion.ghosts"),
                      ("[motion]\nghost = 1\n", "motion.ghost")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(SceneError) as e:
            load_scene(bad)
        assert key in str(e.value) and "bad.toml" in str(e.value)


def test_card_scene_takes_the_sheets_motion_settings():
    from kaihara_kf.render.preview import card_scene

    sc = Scene()
    off = dataclasses.replace(sc, motion=dataclasses.replace(sc.motion, trails="off"))
    assert card_scene(off).motion.trails == "off" and card_scene(sc).motion.trails == "auto"
    assert resolve_cues(card_scene(sc), "card").trails


def test_trails_and_ghosts_options_in_every_shell(walk_path, tmp_path):
    from conftest import run_cli

    from kaihara_kf.errors import UsageError
    from kaihara_kf.options import check_option

    assert check_option("trails", "true") is True and check_option("trails", "off") is False
    assert check_option("trails", False) is False and check_option("ghosts", "3") == 3
    with pytest.raises(UsageError):
        check_option("trails", "maybe")
    with pytest.raises(UsageError):
        check_option("ghosts", 9)
    out = tmp_path / "s.png"
    r = run_cli("render", str(walk_path), "-o", str(out), "--trails", "--ghosts", "1", "--count", "4",
                "--method", "kaihara", "--backend", "osmesa", "--json")
    assert r.returncode == 0, r.stderr
    import json

    side = json.loads(out.with_suffix(".json").read_text())
    assert side["motion"]["trails"] and side["motion"]["ghosts"] == 1 and "trails" in side["tiles"][0]
    r = run_cli("render", str(walk_path), "-o", str(out), "--layout", "overlay", "--no-trails", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(out.with_suffix(".json").read_text())["motion"]["trails"] is False
    r = run_cli("render", str(walk_path), "-o", str(out), "--ghosts", "12")
    assert r.returncode == 2 and "--ghosts" in r.stderr and "Traceback" not in r.stderr


def test_any_poses_can_be_drawn_as_ghosts_behind_a_sheet(walk_analysis):
    """The hook a comparison of two versions of a clip uses: the other version's poses as ghosts."""
    from kaihara_kf.render.ghosts import make_ghosts
    from kaihara_kf.render.sheet import render_sheet

    inp, scene = sheet_input(walk_analysis), Scene()
    older = inp.positions + np.array([0.0, 0.0, 0.15])  # "the old take": the same walk, 15 cm aside
    calls = []

    grey = np.full((3, 3), 0.5)

    def old_poses(plan):
        calls.append(plan)
        return make_ghosts(plan, older[plan.frames], np.arange(len(plan.frames)), scene, frames=plan.frames,
                           fades=np.zeros(len(plan.frames)), colours=grey, alpha=1.0)

    res = render_sheet(inp, scene, renderer=FakeRenderer(), ghost_poses=old_poses)
    plain = render_sheet(inp, scene, renderer=FakeRenderer())
    assert len(calls) == 1 and res.png != plain.png
    assert [t.ghosts for t in res.tiles] == [(t.frame,) for t in res.tiles]
    assert res.motion["ghosts"] == 0 and res.timings["ghosts"] > 0
    img = np.asarray(Image.open(io.BytesIO(res.png)).convert("RGB")).astype(int)
    before = np.asarray(Image.open(io.BytesIO(plain.png)).convert("RGB")).astype(int)
    added = np.abs(img - before).sum(-1) > 0
    assert (np.abs(img[added] - 128).max(axis=-1) <= 2).mean() > 0.5  # mostly the given grey, opaque
