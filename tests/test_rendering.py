"""Real offscreen OpenGL (OSMesa; EGL once): figures in every tile, determinism, errors, the CLI."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli, run_python
from PIL import Image

from kaihara_kf.pipeline import render_analysis, sheet_input
from kaihara_kf.render.scenes import Scene

def _run(args, env=None, code=None):
    return run_python(code, env=env) if code else run_cli(*args, env=env)


@pytest.fixture(scope="module")
def renderer():
    from kaihara_kf.render.backend import get_renderer

    return get_renderer("osmesa")


def test_one_renderer_per_process(renderer):
    from kaihara_kf.render.backend import Renderer, get_renderer

    assert get_renderer() is renderer and get_renderer("osmesa") is renderer
    assert isinstance(renderer, Renderer) and renderer.name == "osmesa"


@pytest.mark.parametrize("clip", ["02_01", "13_39", "05_06"])
def test_figure_in_and_inside_every_tile(cmu_dir, renderer, clip):
    from kaihara_kf.pipeline import analyze_file

    a = analyze_file(cmu_dir / f"{clip}.amc")
    s = render_analysis(a, renderer=renderer)
    arr = np.asarray(Image.open(io.BytesIO(s.png)).convert("RGB")).astype(int)
    bg = np.array(Scene().tile.background)
    assert len(s.sidecar["tiles"]) == 2 * a.selection.count
    for tile in s.sidecar["tiles"]:
        x0, y0, x1, y1 = tile["box"]
        crop = arr[y0:y1, x0:x1]
        figure = np.abs(crop - bg).sum(axis=-1) > 90  # coloured limbs, not the faint shadow
        assert figure.mean() > 0.02, tile  # a real figure in every tile
        # Fully inside: the outermost pixel ring is background (shadow at most).
        ring = np.concatenate([figure[0], figure[-1], figure[:, 0], figure[:, -1]])
        assert not ring.any(), tile


def test_render_alpha_and_colours(walk_analysis, renderer):
    """The backend returns premultiplied RGBA with a transparent background and both side colours."""
    from kaihara_kf.render.camera import choose_view, frame_tiles
    from kaihara_kf.render.figures import build_body, build_figures
    from kaihara_kf.render.backend import RenderRequest

    p = walk_analysis.poses
    body = build_body(p.names, p.parents, p.positions, landmarks=p.landmarks)
    view = choose_view(p.positions, landmarks=p.landmarks, size=body.size)
    colours = np.array([[0.5, 0.5, 0.5], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    figs = build_figures(body, p.positions[[50]], colours)
    cam = frame_tiles(view, [figs[0].extent_points()], p.positions[[50], 0], 120, 160, 0.1)
    rgba = renderer.render(RenderRequest(figures=tuple(figs), camera=cam))
    assert rgba.shape == (160, 120, 4) and rgba.dtype == np.uint8
    alpha = rgba[..., 3]
    assert alpha[0].max() == 0 and alpha[:, 0].max() == 0 and 0.03 < (alpha > 0).mean() < 0.5
    assert (rgba[..., :3] <= alpha[..., None]).all()  # premultiplied
    solid = alpha == 255
    blue = solid & (rgba[..., 2] > 2 * rgba[..., 0])
    red = solid & (rgba[..., 0] > 2 * rgba[..., 2])
    assert blue.sum() > 50 and red.sum() > 50  # left and right limbs in their own colours
    # Reused context, other tile sizes, same answer for the same request.
    again = renderer.render(RenderRequest(figures=tuple(figs), camera=cam))
    assert np.array_equal(rgba, again)


def test_same_input_same_bytes_in_process_and_across_processes(walk_analysis, renderer, tmp_path, walk_path):
    a = render_analysis(walk_analysis, scene="thumbnail", layout="strip", renderer=renderer).png
    # Other sheets in between (other sizes, many draws) must not change the next one's bytes.
    render_analysis(walk_analysis, renderer=renderer)
    render_analysis(walk_analysis, layout="overlay", renderer=renderer)
    b = render_analysis(walk_analysis, scene="thumbnail", layout="strip", renderer=renderer).png
    assert a == b
    outs = []
    for i in range(3):
        out = tmp_path / f"t{i}.png"
        r = _run(["thumbnail", str(walk_path), "-o", str(out)])
        assert r.returncode == 0, r.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1] == outs[2] == a


@pytest.mark.wheel
def test_render_cli_writes_sheet_and_sidecar(walk_path, tmp_path):
    out = tmp_path / "sheet.png"
    r = _run(["render", str(walk_path), "-o", str(out), "--layout", "overlay", "--view", "auto",
              "--count", "5", "--json"])
    assert r.returncode == 0, r.stderr
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["params"]["count"] == 5 and len(side["keyframes"]) == 5
    assert side["layout"] == "overlay" and side["camera"]["mode"] == "auto" and side["scene"]["name"] == "default"
    img = Image.open(out)
    assert img.size == (side["image"]["width"], side["image"]["height"])


@pytest.mark.parametrize("cues", [[], ["--trails", "--ghosts", "2"]], ids=["plain", "trails+ghosts"])
def test_egl_backend_gives_the_same_bytes_as_osmesa(jump_path, tmp_path, cues):
    outs = {}
    for backend in ("egl", "osmesa"):
        out = tmp_path / f"{backend}.png"
        r = _run(["render", str(jump_path), "-o", str(out), "--backend", backend, *cues])
        assert r.returncode == 0, r.stderr
        outs[backend] = out.read_bytes()
    assert Image.open(io.BytesIO(outs["egl"])).size[0] > 200
    assert outs["egl"] == outs["osmesa"]
    if cues:  # the cues were drawn: not the plain sheet
        plain = tmp_path / "plain.png"
        assert _run(["render", str(jump_path), "-o", str(plain)]).returncode == 0
        assert plain.read_bytes() != outs["osmesa"]


def test_level_of_detail_looks_like_full_detail(walk_analysis, renderer):
    """The sheet's tessellation (from its scale) against the fixed full detail: the same picture."""
    import dataclasses

    from kaihara_kf.render.atlas import render_tiles
    from kaihara_kf.render.figures import FULL_DETAIL
    from kaihara_kf.render.plan import plan_sheet

    scene = Scene()
    plan = plan_sheet(sheet_input(walk_analysis), scene, "grid")
    assert plan.detail.triangles(plan.body) < 0.7 * FULL_DETAIL.triangles(plan.body)
    lod = render_tiles(plan, scene, renderer).atlas.astype(int)
    full = render_tiles(dataclasses.replace(plan, detail=FULL_DETAIL), scene, renderer).atlas.astype(int)
    diff = np.abs(lod - full)
    covered = (full[..., 3] > 0) | (lod[..., 3] > 0)
    assert diff.mean() < 1.0 and diff[covered].mean() < 8.0
    # Outlines agree within a fraction of a pixel: few pixels change coverage a lot.
    assert (np.abs(lod[..., 3] - full[..., 3]) > 128).mean() < 0.002


@pytest.mark.parametrize("args, env, words", [
    (["--backend", "osmesa"], {"PYOPENGL_PLATFORM": "egl"}, "PYOPENGL_PLATFORM=egl conflicts"),
    ([], {"PYOPENGL_PLATFORM": "glx"}, "PYOPENGL_PLATFORM=glx"),
    (["--view", "diagonal"], {}, "--view"),
    (["--scene", "nope"], {}, "no scene named 'nope'"),
])
def test_cli_errors_are_one_line_exit_2(walk_path, tmp_path, args, env, words):
    r = _run(["render", str(walk_path), "-o", str(tmp_path / "x.png"), *args], env=env)
    assert r.returncode == 2, r.stderr
    assert words in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "x.png").exists()


def test_bad_scene_file_is_rejected_naming_file_and_key(walk_path, tmp_path):
    bad = tmp_path / "mine.toml"
    bad.write_text("[figure]\ncolour = '#ff0000'\n")
    r = _run(["render", str(walk_path), "-o", str(tmp_path / "x.png"), "--scene", str(bad)])
    assert r.returncode == 2 and "mine.toml" in r.stderr and "'figure.colour'" in r.stderr


def test_missing_osmesa_says_what_to_install(walk_path, tmp_path):
    code = (
        "import ctypes, sys\n"
        "orig = ctypes.CDLL.__init__\n"
        "def init(self, name, *a, **k):\n"
        "    if name and 'osmesa' in str(name).lower():\n"
        "        raise OSError(str(name) + ': cannot open shared object file')\n"
        "    orig(self, name, *a, **k)\n"
        "ctypes.CDLL.__init__ = init\n"
        "from kaihara_kf.cli import main\n"
        f"sys.exit(main(['thumbnail', {str(walk_path)!r}, '-o', {str(tmp_path / 'x.png')!r}]))\n"
    )
    r = _run([], code=code)
    assert r.returncode == 2, r.stderr
    assert "apt-get install libosmesa6" in r.stderr and r.stderr.count("\n") == 1


def test_imports_stay_light_and_set_no_environment():
    code = (
        "import os, sys\n"
        "import kaihara_kf, kaihara_kf.render.sheet, kaihara_kf.render.backend, kaihara_kf.render.camera, kaihara_kf.render.figures\n"
        "import kaihara_kf.render.plan, kaihara_kf.render.atlas, kaihara_kf.render.floor, kaihara_kf.render.compose\n"
        "import kaihara_kf.render.page, kaihara_kf.render.png, kaihara_kf.render.preview\n"
        "import kaihara_kf.render.scenes, kaihara_kf.pipeline\n"
        "heavy = [m for m in ('OpenGL', 'pyrender', 'trimesh', 'PIL') if m in sys.modules]\n"
        "print(heavy, os.environ.get('PYOPENGL_PLATFORM'))\n"
    )
    r = _run([], code=code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[] None"


def test_demo(tmp_path, cmu_dir):
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _run(["demo", "-o", str(tmp_path / "none"), "--assets", str(empty)])
    assert r.returncode == 2 and "no sample clips" in r.stderr
    samples = tmp_path / "samples"
    samples.mkdir()
    for name in ("02.asf", "02_01.amc"):  # copies: the archive reads no link out of its folder
        (samples / name).write_bytes((cmu_dir / name).read_bytes())
    r = _run(["demo", "-o", str(tmp_path / "demo"), "--assets", str(samples), "--workers", "1"])
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "demo" / "02_01.png").is_file() and (tmp_path / "demo" / "02_01.json").is_file()
    index = Path(r.stdout.strip().splitlines()[-1])
    assert index == tmp_path / "demo" / "index.html" and index.is_file()


@pytest.mark.wheel
def test_demo_on_the_builtin_sample(tmp_path, assets_dir):
    # The README's demo command: the archive path on assets/, with or without ../shared.
    clips = sorted(p.stem for p in assets_dir.glob("*.amc"))
    assert len(clips) == 3
    r = _run(["demo", "-o", str(tmp_path / "builtin")])
    assert r.returncode == 0, r.stderr
    assert sorted(p.stem for p in (tmp_path / "builtin").glob("*.png") if "." not in p.stem) == clips
    assert sorted(p.name for p in (tmp_path / "builtin").glob("*.card.png")) == [f"{c}.card.png" for c in clips]
    assert r.stdout.strip().splitlines()[-1].endswith("index.html")


def test_threads_share_one_renderer(walk_analysis, renderer):
    import threading

    ref = render_analysis(walk_analysis, scene="thumbnail", renderer=renderer).png
    out = []
    threads = [threading.Thread(target=lambda: out.append(render_analysis(walk_analysis, scene="thumbnail",
                                                                           renderer=renderer).png))
               for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert out == [ref] * 3


_GL_BOOKKEEPING = """
import sys
from kaihara_kf.pipeline import analyze_file, render_analysis
from kaihara_kf.render.backend import get_renderer, release_renderers

r = get_renderer(sys.argv[1])
from OpenGL import contextdata  # after get_renderer has chosen the platform
walk = analyze_file(sys.argv[2])
def counts():
    pyr = r._renderer
    return (len(contextdata.storedPointers), sum(len(v) for v in contextdata.storedPointers.values()),
            len(contextdata.storedWeakPointers), len(pyr._program_cache._program_cache), len(pyr._meshes),
            len(pyr._mesh_textures), len(pyr._shadow_textures))
render_analysis(walk, scene="thumbnail", renderer=r)
first = counts()
for _ in range(3):
    render_analysis(walk, scene="thumbnail", renderer=r)
    if counts() != first:
        sys.exit(f"{r.calls} tiles in: {counts()} != {first}")
release_renderers()
if contextdata.storedPointers or contextdata.storedWeakPointers:
    sys.exit("a closed context left PyOpenGL references behind")
"""


@pytest.mark.parametrize("backend", ["osmesa", "egl"])
def test_gl_bookkeeping_does_not_grow_per_tile(walk_path, backend):
    # PyOpenGL's per-context references (36 per tile, all keyed by one context) and
    # pyrender's caches once grew with every tile drawn: slower and bigger per sheet.
    # Counts, not timings; a fresh process so earlier tests' contexts do not count.
    r = _run([], code=f"import sys; sys.argv[1:] = [{backend!r}, {str(walk_path)!r}]\n"
                        + _GL_BOOKKEEPING)
    assert r.returncode == 0, r.stderr


@pytest.mark.wheel
def test_a_sheet_loads_neither_networkx_nor_all_of_trimesh(walk_path):
    # pyrender imports both whole (a third of a thumbnail's start); drawing needs neither
    # (render.backend.pyrender_backend._defer_import). Asked for, they load as usual.
    code = ("import sys\n"
            "from kaihara_kf.pipeline import summarize\n"
            f"summarize({str(walk_path)!r}, scene='thumbnail')\n"
            "def loaded(name):\n"
            "    return name in sys.modules and '__version__' in vars(sys.modules[name])\n"
            "print(loaded('networkx'), loaded('trimesh'), 'trimesh.transformations' in sys.modules)\n"
            "import trimesh, networkx\n"
            "print(trimesh.creation.box().is_watertight, networkx.DiGraph().is_directed(), loaded('trimesh'))\n")
    r = run_python(code, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "False", "True", "True", "True", "True"], r.stdout


def test_pyrender_scenes_without_networkx_keep_their_node_tree(renderer):
    import networkx
    import pyrender

    rng = np.random.default_rng(3)
    scene = pyrender.Scene()
    nodes, graph = [], networkx.DiGraph()
    graph.add_node("world")
    for i in range(12):  # a random tree, each node a random rigid pose
        pose = np.eye(4)
        pose[:3, 3] = rng.normal(size=3)
        pose[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        parent = nodes[int(rng.integers(len(nodes)))] if nodes and i % 3 else None
        node = pyrender.Node(matrix=pose, camera=pyrender.OrthographicCamera(1.0, 1.0))
        scene.add_node(node, parent_node=parent)
        graph.add_edge(node, "world" if parent is None else parent)
        nodes.append(node)
    for node in nodes:
        want = np.eye(4)
        for n in networkx.shortest_path(graph, node, "world")[:-1]:
            want = n.matrix @ want
        np.testing.assert_allclose(scene.get_pose(node), want)
    victim = nodes[0]
    scene.remove_node(victim)  # with its subtree, as pyrender does it
    gone = networkx.ancestors(graph, victim) | {victim}
    assert scene.nodes == set(nodes) - gone
