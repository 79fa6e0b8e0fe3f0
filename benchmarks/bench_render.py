"""Rendering benchmark: a default sheet for 02_01 split by stage, against bare pyrender.

    .venv/bin/python benchmarks/bench_render.py [--repeat 5] [--images docs/images]

Prints, for the default sheet of CMU 02_01 (walk):

- the stages of one sheet (analysis; camera + meshing; rendering; composition:
  floor, compositing, labels, plot, PNG), median over ``--repeat`` warm runs;
- the *bare* cost of rendering the same tiles in a minimal pyrender scene
  (the identical pyrender scenes: same instanced meshes, materials, lights,
  camera pose and viewport, built beforehand; only ``Renderer.render`` timed),
  measured in the same run, alternating with the sheet runs, on its own OSMesa
  context;
- the ratio sheet / bare (target: the whole sheet within 1.5x, interpreter
  start excluded);
- pyrender's stock ``OffscreenRenderer`` on the same tiles, for reference (one
  fixed viewport, no multisampling and no alpha: cheaper pixels, worse edges);
- ``kaihara-kf thumbnail`` wall time for 02_01 including interpreter start
  (target < 2 s on the 2-core dev machine), with ``python -c pass`` as baseline.

``--images DIR`` also writes the example sheets (02_01, 13_39, 05_06, plus the
02_01 overlay and thumbnail) there. Figures vary with machine load: compare the
ratio, not the seconds, across machines.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))
CMU = SHARED / "data" / "cmu"


def _median(xs):
    return statistics.median(xs) if xs else float("nan")


def bare_tiles(analysis, scene_name="default"):
    """The tiles a default sheet renders, as (figure, camera, tile) triples (no GL)."""
    import numpy as np

    from kaihara_kf.pipeline import sheet_input
    from kaihara_kf.scenes import load_scene
    from kaihara_kf.sheet import plan_tiles

    inp = sheet_input(analysis)
    frames = np.concatenate([inp.keyframes, inp.uniform])
    _, _, figs, _, cam = plan_tiles(inp, load_scene(scene_name), frames)
    return [(f, cam, t) for t, f in enumerate(figs)]


def bare_scenes(backend, tiles, scene):
    """The pyrender scenes of the same tiles (same meshes, camera, lights), built before timing."""
    from kaihara_kf.rendering import RenderRequest

    lights = scene.lights
    return [(backend.build_scene(RenderRequest(figures=(f,), camera=cam, tile=t, ambient=lights.ambient,
                                               key=lights.key, fill=lights.fill)), cam)
            for f, cam, t in tiles]


def time_thumbnail(repeat: int):
    exe = REPO / ".venv" / "bin" / "kaihara-kf"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "kaihara_kf"]
    out = Path("/tmp") / f"kaihara_bench_thumb_{os.getpid()}.png"
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    walls, starts = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True, env=env)
        starts.append(time.perf_counter() - t)
        t = time.perf_counter()
        subprocess.run(cmd + ["thumbnail", str(CMU / "02_01.amc"), "-o", str(out)], check=True, env=env)
        walls.append(time.perf_counter() - t)
    out.unlink(missing_ok=True)
    return walls, starts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--images", metavar="DIR", help="also write the example sheets here")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    from kaihara_kf.pipeline import analyse_file, render_analysis
    from kaihara_kf.rendering import get_renderer
    from kaihara_kf.rendering.pyrender_backend import PyrenderRenderer
    from kaihara_kf.scenes import load_scene
    from kaihara_kf.sheet import render_sheet
    from kaihara_kf.pipeline import sheet_input

    t_import = time.perf_counter() - t0
    t = time.perf_counter()
    renderer = get_renderer("osmesa")
    t_context = time.perf_counter() - t

    scene = load_scene("default")
    stages = {"analysis": [], "camera+meshing": [], "render": [], "compose+png": [], "sheet": []}

    # Bare pyrender on its own context: the same tiles' scenes, built beforehand; only
    # Renderer.render is timed. Runs alternate with the sheet runs so load changes hit both.
    bare = PyrenderRenderer("osmesa")
    pr = bare._pr
    tiles = bare_tiles(analyse_file(CMU / "02_01.amc"))
    flags = pr.RenderFlags.OFFSCREEN | pr.RenderFlags.RGBA
    bare_times = []
    first = None
    for i in range(args.repeat + 1):  # the first run compiles shaders: reported apart
        ts = time.perf_counter()
        a = analyse_file(CMU / "02_01.amc")
        ta = time.perf_counter() - ts
        tb = time.perf_counter()
        res = render_sheet(sheet_input(a), scene, renderer=renderer)
        tsheet = time.perf_counter() - tb
        scenes = bare_scenes(bare, tiles, scene)
        t = time.perf_counter()
        for sc, cam in scenes:
            bare._platform.make_current()
            bare._renderer.viewport_width, bare._renderer.viewport_height = cam.width, cam.height
            bare._renderer.render(sc, flags)
        tbare = time.perf_counter() - t
        if i == 0:
            first = (ta, tsheet, res)
            continue
        bare_times.append(tbare)
        stages["analysis"].append(ta)
        stages["camera+meshing"].append(res.timings["camera"])
        stages["render"].append(res.timings["render"])
        stages["compose+png"].append(res.timings["compose"])
        stages["sheet"].append(tsheet)
    n_tiles = len(first[2].tiles)

    # Stock OffscreenRenderer for reference (one pass).
    stock = pr.OffscreenRenderer(tiles[0][1].width, tiles[0][1].height)
    stock_scenes = bare_scenes(bare, tiles, scene)
    t = time.perf_counter()
    for sc, _ in stock_scenes:
        stock.render(sc)
    t_stock = time.perf_counter() - t
    stock.delete()
    bare.close()

    walls, starts = time_thumbnail(args.repeat)

    med = {k: _median(v) for k, v in stages.items()}
    b = _median(bare_times)
    print(f"kaihara_kf render benchmark: 02_01 default sheet, {n_tiles} tiles of "
          f"{scene.tile.width}x{scene.tile.height}, median of {args.repeat} warm runs, {os.cpu_count()} CPUs")
    print(f"  import kaihara_kf + pipeline          {t_import * 1000:8.1f} ms")
    print(f"  OpenGL context (get_renderer)         {t_context * 1000:8.1f} ms   (once per process)")
    print(f"  first sheet (shader compile)          {first[1] * 1000:8.1f} ms   (once per process)")
    for k in ("analysis", "camera+meshing", "render", "compose+png"):
        print(f"  stage {k:<32}{med[k] * 1000:8.1f} ms")
    whole = med["analysis"] + med["sheet"]
    print(f"  sheet from analysis                   {med['sheet'] * 1000:8.1f} ms")
    print(f"  whole sheet (file -> PNG bytes)       {whole * 1000:8.1f} ms")
    print(f"  bare pyrender, same tiles             {b * 1000:8.1f} ms   (same scenes prebuilt, render() only)")
    print(f"  stock OffscreenRenderer, same tiles   {t_stock * 1000:8.1f} ms   (no antialiasing, no alpha: reference only)")
    print(f"  ratio whole sheet / bare              {whole / b:8.2f} x   (target <= 1.5)")
    print(f"  ratio sheet from analysis / bare      {med['sheet'] / b:8.2f} x")
    print(f"  thumbnail CLI wall (incl. start-up)   {_median(walls):8.2f} s    min {min(walls):.2f} s"
          f"   (target < 2 s; python -c pass: {_median(starts):.2f} s)")

    if args.images:
        out = Path(args.images)
        out.mkdir(parents=True, exist_ok=True)
        from kaihara_kf.fsutil import atomic_write_bytes

        jobs = [("02_01", "default", None), ("13_39", "default", None), ("05_06", "default", None),
                ("02_01", "default", "overlay"), ("13_39", "default", "overlay"), ("02_01", "thumbnail", "strip"),
                ("02_01", "paper", None)]
        for clip, sc, layout in jobs:
            a = analyse_file(CMU / f"{clip}.amc")
            s = render_analysis(a, scene=sc, layout=layout, renderer=renderer)
            suffix = "" if (sc, layout) == ("default", None) else f"_{layout or sc}" if sc == "default" else f"_{sc}"
            path = out / f"{clip}{suffix}.png"
            atomic_write_bytes(path, s.png)
            os.chmod(path, 0o644)
            print(f"  wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
