"""Rendering benchmark: whole warm sheets and CLI thumbnails against bare pyrender.

    python benchmarks/bench_render.py [--repeat 5] [--clips 02_01 135_06] [--images docs/images [--only NAME ...]]
                                      [--no-thumbnail] [--no-cues] [--png]

**Sheets** (in one process, for each clip; default CMU 02_01, a walk, and 135_06, 48 tiles):

- **baseline** (issue #23): the same number of tiles at the sheet's tile size, drawn by
  pyrender's own ``Renderer`` (its stock shaders, its 4x multisampled framebuffer) on an
  OSMesa context of its own, with RGBA read-back (the colour resolved and read, no depth:
  pyrender's own read-back also fetches and converts depth, ~60 % of its time). Each tile is a scene built beforehand
  (not timed): 31 cylinders (10 sections) and 31 icospheres (subdivision 2) from
  ``trimesh.creation`` as two instanced primitives placed on that tile's planned pose
  (bones and joints, repeated or cut to 31), the product's materials, camera and two
  directional lights plus ambient. Only ``render()`` is timed.
- **product**: the whole warm ``summarize`` of the clip (read + analysis + plan + render +
  compose + lay out + draw + PNG), with the per-stage figures.

Baseline and product runs alternate in the same process (so that load from other work
hits both); medians of ``--repeat`` runs and the ratio product / baseline are printed
(targets, not tests: <= 0.8x, goal 0.5x). The first sheet of a process (shader compile)
is reported apart.

**Motion cues** (issue #26): per clip, the grid and the overlay sheet from the analysis
plain, with trails (and the root path), with 3 ghosts, and with both, alternating in
one process; medians, the ratio to the plain sheet (target: trails <= 1.15) and the
cue stages (``cues``: geometry, ``ghosts``: their render pass, ``strokes``: the lines,
``compose``).

``--images DIR`` also writes the example sheets there (``--only NAME ...``: just those,
by file name without ``.png``, e.g. ``--only 05_06_trails 131_04_overlay`` for the two
motion-cue pictures). Figures vary with machine load: compare ratios measured in the
same run, not seconds across machines.

**Thumbnails** (one process each, alternating, median of ``--repeat``): ``python -m
kaihara_kf thumbnail CLIP -o T.png`` against a bare pyrender process that draws the same
tiles: ``import pyrender`` (and so trimesh), an OSMesa context, pyrender's ``Renderer``,
the tiles' scenes as above at the thumbnail's tile size (poses handed over in a ``.npz``),
read back and written as one PNG strip with Pillow. Target <= 1.2x.

``--png`` prints the PNG encoder table (size against time for zlib levels and filters)
for the last clip's sheet.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))
CMU = SHARED / "data" / "cmu"
BASELINE_PARTS = 31  # cylinders and icospheres per tile (a CMU skeleton has 31 bones)


def _median(xs):
    return statistics.median(xs) if xs else float("nan")


# --- the baseline: bare pyrender ---------------------------------------------------------

def tile_poses(plan) -> np.ndarray:
    """``(T, 2, 31, 4, 4)``: per tile, the unit cylinder's and the unit sphere's placements.

    Bones and drawn joints (and the head) of the planned figure, each list repeated or
    cut to :data:`BASELINE_PARTS`; the cylinder is z 0..1, radius 1, the sphere radius 1.
    """
    out = []
    for fig in plan.figures:
        joints = fig.joint_transforms[fig.body.drawn]
        if fig.head_transform is not None:
            joints = np.concatenate([joints, fig.head_transform[None]], axis=0)
        out.append([np.resize(fig.limb_transforms, (BASELINE_PARTS, 4, 4)),
                    np.resize(joints, (BASELINE_PARTS, 4, 4))])
    return np.asarray(out, dtype=np.float64)


def camera_setup(plan, lights) -> dict:
    """What a baseline scene needs of the product's camera and lights, as plain numbers."""
    from kaihara_kf.render.backend.pyrender_backend import _look_pose

    cam = plan.camera
    view = cam.view
    return {"xmag": cam.half_width, "ymag": cam.half_height, "zfar": cam.distance * 2.0 + 1.0,
            "poses": np.asarray([cam.pose(t) for t in range(len(plan.figures))]),
            "key": _look_pose(view.back + 0.9 * view.up - 0.6 * view.right),
            "fill": _look_pose(view.back + 0.8 * view.right + 0.1 * view.up),
            "intensity": np.array([lights.ambient, lights.key, lights.fill]),
            "size": np.array([cam.width, cam.height])}


# Shared by the in-process baseline and the bare process (exec'd there): pyrender only.
BARE_SCENES = """
import numpy as np

def unit_meshes(pr):
    import trimesh
    cyl = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=10)
    cyl.apply_translation([0.0, 0.0, 0.5])  # z from 0 to 1, as the product's unit cylinder
    ico = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    out = []
    for m in (cyl, ico):  # smooth normals without trimesh's sparse path (no scipy here)
        v = np.asarray(m.vertices, np.float32)
        n = v.copy()
        if m is cyl:
            n[:, 2] = np.where(np.hypot(v[:, 0], v[:, 1]) < 1e-6, np.sign(v[:, 2] - 0.5), 0.0)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        out.append((v, n, np.asarray(m.faces, np.uint32)))
    return out

def colour_read(r, GL):
    # RGBA read-back: the multisampled colour resolved and read (no depth), bottom row first.
    def read(scene, flags):
        width, height = r._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, r._main_fb_ms)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, r._main_fb)
        GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, r._main_fb)
        buf = GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE)
        return np.frombuffer(buf, dtype=np.uint8).reshape(height, width, 4)[::-1], None
    r._read_main_framebuffer = read

def bare_scenes(pr, meshes, poses, setup):
    amb, key, fill = (float(x) for x in setup["intensity"])
    mats = [pr.MetallicRoughnessMaterial(baseColorFactor=[c, c * 0.7, c * 0.5, 1.0], metallicFactor=0.0,
                                         roughnessFactor=0.75) for c in (0.3, 0.6)]
    scenes = []
    for t, (limbs, joints) in enumerate(poses):
        sc = pr.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[amb] * 3)
        for (v, n, f), placed, mat in zip(meshes, (limbs, joints), mats):
            sc.add(pr.Mesh(primitives=[pr.Primitive(positions=v, normals=n, indices=f, material=mat,
                                                    poses=placed)]))
        sc.add(pr.OrthographicCamera(xmag=float(setup["xmag"]), ymag=float(setup["ymag"]), znear=0.5,
                                     zfar=float(setup["zfar"])), pose=setup["poses"][t])
        sc.add(pr.DirectionalLight(color=np.ones(3), intensity=key), pose=setup["key"])
        sc.add(pr.DirectionalLight(color=np.ones(3), intensity=fill), pose=setup["fill"])
        scenes.append(sc)
    return scenes
"""

BARE_PROCESS = """
import os, sys
os.environ["PYOPENGL_PLATFORM"] = "osmesa"
import numpy as np
import pyrender as pr
from pyrender.platforms.osmesa import OSMesaPlatform
from PIL import Image
exec(sys.argv[1])
data = dict(np.load(sys.argv[2]))
plat = OSMesaPlatform(64, 64)
plat.init_context()
plat.make_current()
w, h = (int(x) for x in data["size"])
r = pr.Renderer(w, h)
from OpenGL import GL
colour_read(r, GL)
scenes = bare_scenes(pr, unit_meshes(pr), data.pop("tiles"), data)
flags = pr.RenderFlags.OFFSCREEN | pr.RenderFlags.RGBA
tiles = [r.render(sc, flags)[0] for sc in scenes]
Image.fromarray(np.concatenate(tiles, axis=1)).save(sys.argv[3])
r.delete()
plat.delete_context()
"""


class Baseline:
    """pyrender's stock ``Renderer`` on its own OSMesa context; prebuilt scenes, only ``render()`` timed."""

    def __init__(self):
        from kaihara_kf.render.backend.pyrender_backend import _import_pyrender

        self.pr = pr = _import_pyrender("osmesa")
        from pyrender.platforms.osmesa import OSMesaPlatform

        ns: dict = {}
        exec(BARE_SCENES, ns)
        self._scenes = ns["bare_scenes"]
        self.meshes = ns["unit_meshes"](pr)
        self.platform = OSMesaPlatform(64, 64)
        self.platform.init_context()
        self.platform.make_current()
        self.renderer = pr.Renderer(64, 64)
        from OpenGL import GL

        ns["colour_read"](self.renderer, GL)
        from kaihara_kf.render.backend.pyrender_backend import _sheet_shaders

        self._caches = {"stock": self.renderer._program_cache, "sheet": _sheet_shaders()}

    def scenes(self, plan, lights):
        return self._scenes(self.pr, self.meshes, tile_poses(plan), camera_setup(plan, lights))

    def draw(self, scenes, width: int, height: int, shaders: str = "stock") -> float:
        """Seconds spent in ``render()`` for ``scenes`` (tile by tile).

        ``shaders="sheet"``: the product's specialised ``mesh.frag`` instead of pyrender's
        (the same lighting; a harder baseline, nearer the raster limit).
        """
        flags = self.pr.RenderFlags.OFFSCREEN | self.pr.RenderFlags.RGBA
        self.platform.make_current()
        r = self.renderer
        r._program_cache = self._caches[shaders]
        r.viewport_width, r.viewport_height = width, height
        spent = 0.0
        for sc in scenes:
            t = time.perf_counter()
            r.render(sc, flags)
            spent += time.perf_counter() - t
        return spent

    def close(self):
        self.platform.make_current()
        self.renderer.delete()
        self.platform.delete_context()


def baseline_plan(analysis, scene, layout="grid"):
    """The tiles of the sheet (keyframes + evenly spaced on the grid), planned by the product."""
    from kaihara_kf.pipeline import sheet_input
    from kaihara_kf.render.plan import plan_sheet

    return plan_sheet(sheet_input(analysis), scene, layout)


# --- thumbnails: whole processes --------------------------------------------------------

def thumbnail_table(clips, repeat: int) -> list[tuple[str, int, float, float, list]]:
    """``[(clip, tiles, thumbnail s, bare s, per-run ratios)]``: whole processes, alternating."""
    from kaihara_kf.pipeline import analyze_file
    from kaihara_kf.render.scenes import load_scene

    scene = load_scene("thumbnail")
    rows = []
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    with tempfile.TemporaryDirectory() as tmp:
        for clip in clips:
            path = CMU / f"{clip}.amc"
            plan = baseline_plan(analyze_file(path), scene, "strip")
            npz = Path(tmp) / f"{clip}.npz"
            np.savez(npz, tiles=tile_poses(plan), **camera_setup(plan, scene.lights))
            cmds = {"thumbnail": [sys.executable, "-m", "kaihara_kf", "thumbnail", str(path), "-o",
                                  str(Path(tmp) / "t.png")],
                    "bare": [sys.executable, "-c", BARE_PROCESS, BARE_SCENES, str(npz), str(Path(tmp) / "b.png")]}
            runs = {k: [] for k in cmds}
            cpu = {k: [] for k in cmds}
            for i in range(repeat + 1):  # the first pair warms the disk cache
                for k, cmd in cmds.items():
                    c0 = _children_cpu()
                    t = time.perf_counter()
                    subprocess.run(cmd, check=True, env=env, cwd=tmp, stdout=subprocess.DEVNULL)
                    if i:
                        runs[k].append(time.perf_counter() - t)
                        cpu[k].append(_children_cpu() - c0)
            ratios = [a / b for a, b in zip(runs["thumbnail"], runs["bare"])]
            rows.append((clip, len(plan.figures), _median(runs["thumbnail"]), _median(runs["bare"]), ratios,
                         _median(cpu["thumbnail"]), _median(cpu["bare"])))
    return rows


def _children_cpu() -> float:
    """CPU seconds (user + system) of the finished child processes so far: less load-bound than wall time."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


# --- motion cues ---------------------------------------------------------------------

CUE_VARIANTS = (("plain", {"trails": False, "ghosts": 0}), ("trails", {"trails": True, "ghosts": 0}),
                ("ghosts 3", {"trails": False, "ghosts": 3}), ("trails + ghosts 3", {"trails": True, "ghosts": 3}))
CUE_STAGES = ("cues", "render", "ghosts", "strokes", "compose")


def cue_costs(analysis, scene, renderer, repeat: int, layouts=("grid", "overlay")) -> None:
    """Print the cost of trails and ghosts against the plain sheet, variants alternating in one process."""
    from kaihara_kf.pipeline import sheet_input
    from kaihara_kf.render.sheet import render_sheet

    inp = sheet_input(analysis)
    for layout in layouts:
        runs = {name: {"sheet": [], **{k: [] for k in CUE_STAGES}} for name, _ in CUE_VARIANTS}
        for name, kw in CUE_VARIANTS:  # warm: shaders, materials of the ghost colours
            render_sheet(inp, scene, layout=layout, renderer=renderer, **kw)
        for _ in range(repeat):
            for name, kw in CUE_VARIANTS:
                t = time.perf_counter()
                res = render_sheet(inp, scene, layout=layout, renderer=renderer, **kw)
                runs[name]["sheet"].append(time.perf_counter() - t)
                for k in CUE_STAGES:
                    runs[name][k].append(res.timings[k])
        plain = _median(runs["plain"]["sheet"])
        print(f"  {layout}: sheet from analysis, median of {repeat}; stages in ms ({', '.join(CUE_STAGES)})")
        for name, _ in CUE_VARIANTS:
            med = _median(runs[name]["sheet"])
            ratios = [v / p for v, p in zip(runs[name]["sheet"], runs["plain"]["sheet"])]
            note = "   (target <= 1.15)" if name == "trails" else ""
            stages = " ".join(f"{_median(runs[name][k]) * 1000:6.1f}" for k in CUE_STAGES)
            print(f"    {name:<20}{med * 1000:8.1f} ms  {med / plain:5.2f} x plain (per-run median "
                  f"{_median(ratios):.2f}){note}   [{stages}]")


# --- PNG table -----------------------------------------------------------------------

def png_table(rgb):
    """``[(label, seconds, bytes)]``: Pillow's encoder against ``png.encode_png`` by zlib level."""
    from PIL import Image

    from kaihara_kf.render.png import encode_png

    img = Image.fromarray(rgb)
    rows = []
    for label, fn in [(f"pillow level {lv}", lambda lv=lv: _pil(img, lv)) for lv in (1, 3, 4, 6)] + \
                     [(f"up filter level {lv}", lambda lv=lv: encode_png(rgb, lv)) for lv in (1, 2, 3, 4, 6)]:
        ts = []
        for _ in range(3):
            t = time.perf_counter()
            b = fn()
            ts.append(time.perf_counter() - t)
        rows.append((label, min(ts), len(b)))
    return rows


def _pil(img, level):
    import io

    buf = io.BytesIO()
    img.save(buf, format="PNG", compress_level=level)
    return buf.getvalue()


# --- main ------------------------------------------------------------------------------

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--clips", nargs="+", default=["02_01", "135_06"])
    ap.add_argument("--png", action="store_true", help="also print the PNG encoder table")
    ap.add_argument("--no-thumbnail", action="store_true", help="leave out the thumbnail processes")
    ap.add_argument("--images", metavar="DIR", help="also write the example sheets here")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="with --images: only these pictures (file names "
                                                              "without .png)")
    ap.add_argument("--no-cues", action="store_true", help="skip the motion-cue (trails, ghosts) costs")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    from kaihara_kf.pipeline import analyze_file, render_analysis, sheet_input
    from kaihara_kf.render.backend import get_renderer
    from kaihara_kf.render.scenes import load_scene
    from kaihara_kf.render.sheet import render_sheet

    t_import = time.perf_counter() - t0
    t = time.perf_counter()
    renderer = get_renderer("osmesa")
    t_context = time.perf_counter() - t
    base = Baseline()
    scene = load_scene("default")
    load = os.getloadavg()[0]
    print(f"kaihara_kf render benchmark: default sheet, median of {args.repeat} warm runs, "
          f"{os.cpu_count()} CPUs, load {load:.1f} (baseline and product alternate in one process)")
    print(f"  import kaihara_kf + pipeline            {t_import * 1000:8.1f} ms")
    print(f"  OpenGL context (get_renderer)           {t_context * 1000:8.1f} ms   (once per process)")
    last_rgb = None
    stages = ("read+analysis", "plan", "render", "compose", "layout", "draw", "png")
    for clip in args.clips:
        path = CMU / f"{clip}.amc"
        a = analyze_file(path)
        plan = baseline_plan(a, scene)
        scenes = base.scenes(plan, scene.lights)
        t = time.perf_counter()
        render_sheet(sheet_input(a), scene, renderer=renderer)
        first = time.perf_counter() - t
        base.draw(scenes, plan.camera.width, plan.camera.height)
        base.draw(scenes, plan.camera.width, plan.camera.height, "sheet")
        runs = {k: [] for k in ("baseline", "baseline_sheet", "whole", "sheet", *stages)}
        for _ in range(args.repeat):
            runs["baseline"].append(base.draw(scenes, plan.camera.width, plan.camera.height))
            runs["baseline_sheet"].append(base.draw(scenes, plan.camera.width, plan.camera.height, "sheet"))
            t = time.perf_counter()
            a2 = analyze_file(path)
            ta = time.perf_counter() - t
            res = render_sheet(sheet_input(a2), scene, renderer=renderer)
            runs["whole"].append(time.perf_counter() - t)
            runs["read+analysis"].append(ta)
            runs["sheet"].append(runs["whole"][-1] - ta)
            for k in stages[1:]:
                runs[k].append(res.timings[k])
        med = {k: _median(v) for k, v in runs.items()}
        rb = med["baseline"]
        print(f"{clip}: {len(res.tiles)} tiles of {scene.tile.width}x{scene.tile.height}, "
              f"{res.timings['passes']} render pass(es), tessellation {res.camera['tessellation']}")
        print(f"  first sheet in process (shaders)        {first * 1000:8.1f} ms")
        print(f"  baseline: bare pyrender render()        {rb * 1000:8.1f} ms   ({len(scenes)} prebuilt scenes)")
        for k in stages:
            print(f"  stage {k:<34}{med[k] * 1000:8.1f} ms   {med[k] / rb:5.2f} x base")
        print(f"  sheet from analysis                     {med['sheet'] * 1000:8.1f} ms   {med['sheet'] / rb:5.2f} x base")
        print(f"  whole sheet (file -> PNG bytes)         {med['whole'] * 1000:8.1f} ms   {med['whole'] / rb:5.2f} x base"
              f"   (target <= 0.8, goal 0.5)")
        ratios = [w / r for w, r in zip(runs["whole"], runs["baseline"])]
        print(f"  per-run ratio whole / baseline          median {_median(ratios):.2f}  "
              f"min {min(ratios):.2f}  max {max(ratios):.2f}")
        rs = med["baseline_sheet"]
        print(f"  harder baseline: same, product's shader {rs * 1000:8.1f} ms   whole / it {med['whole'] / rs:5.2f} x, "
              f"render stage / it {med['render'] / rs:5.2f} x")
        if not args.no_cues:
            print(f"{clip}: motion cues against the plain sheet (trails with the root path where it is drawn)")
            cue_costs(a, scene, renderer, args.repeat)
        if args.png:
            import io

            from PIL import Image

            last_rgb = np.asarray(Image.open(io.BytesIO(res.png)).convert("RGB"))
    if args.png and last_rgb is not None:
        print(f"PNG encoders on the {args.clips[-1]} sheet ({last_rgb.shape[1]}x{last_rgb.shape[0]}), best of 3:")
        for label, dt, size in png_table(last_rgb):
            print(f"  {label:<24}{dt * 1000:8.1f} ms  {size / 1024:8.0f} KiB")
    base.close()

    if not args.no_thumbnail:
        print(f"thumbnail command against a bare pyrender process drawing the same tiles "
              f"(whole processes, median of {args.repeat}, load {os.getloadavg()[0]:.1f}):")
        for clip, tiles, thumb, bare, ratios, cpu_t, cpu_b in thumbnail_table(args.clips, args.repeat):
            print(f"  {clip}: {tiles} tiles   thumbnail {thumb * 1000:7.1f} ms   bare {bare * 1000:7.1f} ms   "
                  f"{thumb / bare:5.2f} x   (per run {min(ratios):.2f}-{max(ratios):.2f}; target <= 1.2)")
            print(f"  {'':{len(clip) + 1}} CPU  thumbnail {cpu_t * 1000:7.1f} ms   bare {cpu_b * 1000:7.1f} ms   "
                  f"{cpu_t / cpu_b:5.2f} x")

    if args.images:
        out = Path(args.images)
        out.mkdir(parents=True, exist_ok=True)
        from kaihara_kf.io.fsutil import atomic_write_bytes

        jobs = [("02_01", "default", None), ("13_39", "default", None), ("05_06", "default", None),
                ("02_01", "default", "overlay"), ("13_39", "default", "overlay"), ("02_01", "thumbnail", None),
                ("135_06", "thumbnail", None), ("02_01", "paper", None), ("135_06", "card", "card"),
                ("13_39", "card", "card")]
        jobs = [(c, sc, lay, {}, None) for c, sc, lay in jobs]
        # Motion cues (#26): a grid with trails, an overlay with its trails and root path.
        jobs += [("05_06", "default", None, {"trails": True}, "05_06_trails"),
                 ("131_04", "default", "overlay", {}, "131_04_overlay")]
        for clip, sc, layout, kw, name in jobs:
            suffix = "" if (sc, layout) == ("default", None) else f"_{layout}" if sc == "default" else f"_{sc}"
            name = name or f"{clip}{suffix}"
            if args.only and name not in args.only:
                continue
            a = analyze_file(CMU / f"{clip}.amc")
            s = render_analysis(a, scene=sc, layout=layout, renderer=renderer, **kw)
            path = out / f"{name}.png"
            atomic_write_bytes(path, s.png)
            os.chmod(path, 0o644)
            print(f"  wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
