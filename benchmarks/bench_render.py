"""Rendering benchmark: whole warm sheets against a fixed per-tile pyrender reference.

    python benchmarks/bench_render.py [--repeat 5] [--clips 02_01 135_06] [--images docs/images [--only NAME ...]]

For each clip (default CMU 02_01, a walk, and 135_06, 48 tiles), in one process:

- **reference** (fixed on purpose, independent of the product's geometry): pyrender
  drawing the same tiles one by one, as the product did before issue #13 — today's
  tessellation (10-sided limb cylinders, 8 × 12 UV spheres for joints and head, copied
  here so later changes to :mod:`kaihara_kf.render.figures` cannot move it), one scene per tile
  with one instanced primitive per colour and mesh, the same materials, lights, camera
  and 4× multisampled framebuffer, pyrender's own colour *and depth* read-back. Its
  figures' poses come from the product's plan (poses, not geometry). Scene building
  and drawing are timed.
- **product**: the whole sheet from the motion file (read + analysis + plan + render +
  compose + lay out + draw + PNG), and the same from an analysis, with the product's
  per-stage figures.

Runs alternate reference and product in the same process so that load from other
work hits both; medians and the ratio product / reference are printed (targets, not
tests: whole sheet <= 0.8x the reference, goal 0.5x). The first sheet of a process
(shader compile) is reported apart. ``--png`` prints the PNG encoder table (size
against time for zlib levels and filters) for the last clip's sheet.

**Motion cues** (issue #26): per clip, the grid and the overlay sheet from the analysis
plain, with trails (and the root path), with 3 ghosts, and with both, alternating in
one process; medians, the ratio to the plain sheet (target: trails <= 1.15) and the
cue stages (``cues``: geometry, ``ghosts``: their render pass, ``strokes``: the lines,
``compose``).

``--images DIR`` also writes the example sheets there (``--only NAME ...``: just those,
by file name without ``.png``, e.g. ``--only 05_06_trails 131_04_overlay`` for the two
motion-cue pictures). Figures vary with machine load: compare ratios measured in the
same run, not seconds across machines.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))
CMU = SHARED / "data" / "cmu"


def _median(xs):
    return statistics.median(xs) if xs else float("nan")


# --- the fixed reference -------------------------------------------------------------

def _reference_meshes():
    """Today's (pre-#13) unit meshes, copied: 10-sided open cylinder, 8 x 12 UV sphere."""
    n = 10
    ang = np.arange(n) * (2 * np.pi / n)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)
    cv = np.concatenate([ring, ring + [0, 0, 1]], axis=0)
    i = np.arange(n)
    j = (i + 1) % n
    cf = np.concatenate([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)], axis=0)
    cyl = (cv.astype(np.float32), np.concatenate([ring, ring]).astype(np.float32), cf.astype(np.uint32))
    rows, cols = 8, 12
    th = np.linspace(0, np.pi, rows + 1)[1:-1]
    ph = np.arange(cols) * (2 * np.pi / cols)
    t, p = np.meshgrid(th, ph, indexing="ij")
    body = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    sv = np.concatenate([[[0, 0, 1.0]], body, [[0, 0, -1.0]]], axis=0)
    c = np.arange(cols)
    c1 = (c + 1) % cols
    faces = [np.stack([np.zeros(cols, int), 1 + c, 1 + c1], 1)]
    for r in range(rows - 2):
        a, b = 1 + r * cols, 1 + (r + 1) * cols
        faces += [np.stack([a + c, b + c, b + c1], 1), np.stack([a + c, b + c1, a + c1], 1)]
    last = 1 + (rows - 2) * cols
    faces.append(np.stack([last + c, np.full(cols, len(sv) - 1), last + c1], 1))
    sph = (sv.astype(np.float32), sv.astype(np.float32), np.concatenate(faces).astype(np.uint32))
    return {"cylinder": cyl, "sphere": sph}


class Reference:
    """pyrender on its own OSMesa context, drawing tiles one by one the pre-#13 way."""

    def __init__(self):
        from kaihara_kf.render.backend.pyrender_backend import PyrenderRenderer

        self.ctx = PyrenderRenderer("osmesa")
        self.pr = self.ctx._pr
        from pyrender.shader_program import ShaderProgramCache

        r = self.ctx._renderer
        del r._read_main_framebuffer  # pyrender's own read-back (colour and depth), as before
        r._program_cache = ShaderProgramCache()  # pyrender's own shaders
        self.meshes = _reference_meshes()
        self.materials = {}

    def _material(self, rgb):
        mat = self.materials.get(rgb)
        if mat is None:
            mat = self.pr.MetallicRoughnessMaterial(baseColorFactor=[c ** 2.2 for c in rgb] + [1.0],
                                                    metallicFactor=0.0, roughnessFactor=0.75)
            self.materials[rgb] = mat
        return mat

    def scene(self, fig, cam, tile, lights):
        from kaihara_kf.render.figures import CENTRE, LEFT, RIGHT
        from kaihara_kf.render.backend.pyrender_backend import _look_pose

        pr = self.pr
        sc = pr.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[lights.ambient] * 3)
        body = fig.body
        seg_side = body.sides[body.segments[:, 1]]
        prims = []
        for side in (CENTRE, LEFT, RIGHT):
            rgb = tuple(round(float(c), 6) for c in fig.colours[side])
            limbs = fig.limb_transforms[seg_side == side]
            joints = fig.joint_transforms[(body.sides == side) & body.drawn]
            if side == CENTRE and fig.head_transform is not None:
                joints = np.concatenate([joints, fig.head_transform[None]], axis=0)
            for kind, poses in (("cylinder", limbs), ("sphere", joints)):
                if len(poses):
                    v, n, f = self.meshes[kind]
                    prims.append(pr.Primitive(positions=v, normals=n, indices=f, material=self._material(rgb),
                                              poses=np.asarray(poses, np.float64)))
        sc.add(pr.Mesh(primitives=prims))
        view = cam.view
        sc.add(pr.OrthographicCamera(xmag=cam.half_width, ymag=cam.half_height, znear=0.5,
                                     zfar=cam.distance * 2.0 + 1.0), pose=cam.pose(tile))
        key_dir = view.back + 0.9 * view.up - 0.6 * view.right
        fill_dir = view.back + 0.8 * view.right + 0.1 * view.up
        sc.add(pr.DirectionalLight(color=np.ones(3), intensity=float(lights.key)), pose=_look_pose(key_dir))
        sc.add(pr.DirectionalLight(color=np.ones(3), intensity=float(lights.fill)), pose=_look_pose(fill_dir))
        return sc

    def draw(self, plan, lights):
        """Build and draw every tile of ``plan`` one by one; returns the tile images."""
        flags = self.pr.RenderFlags.OFFSCREEN | self.pr.RenderFlags.RGBA
        r = self.ctx._renderer
        out = []
        for t, fig in enumerate(plan.figures):  # one tile at a time, as before #13
            sc = self.scene(fig, plan.camera, t, lights)
            self.ctx._platform.make_current()
            r.viewport_width, r.viewport_height = plan.camera.width, plan.camera.height
            out.append(r.render(sc, flags)[0])
        return out


def reference_plan(analysis, scene):
    """The tiles of the default sheet (keyframes + evenly spaced), planned by the product."""
    from kaihara_kf.pipeline import sheet_input
    from kaihara_kf.render.plan import plan_sheet

    return plan_sheet(sheet_input(analysis), scene, "grid")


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
    ref = Reference()
    scene = load_scene("default")
    print(f"kaihara_kf render benchmark: default sheet, median of {args.repeat} warm runs, "
          f"{os.cpu_count()} CPUs (reference and product alternate in one process)")
    print(f"  import kaihara_kf + pipeline            {t_import * 1000:8.1f} ms")
    print(f"  OpenGL context (get_renderer)           {t_context * 1000:8.1f} ms   (once per process)")
    last_rgb = None
    for clip in args.clips:
        path = CMU / f"{clip}.amc"
        a = analyze_file(path)
        plan = reference_plan(a, scene)
        t = time.perf_counter()
        render_sheet(sheet_input(a), scene, renderer=renderer)
        first = time.perf_counter() - t
        ref.draw(plan, scene.lights)
        runs = {k: [] for k in ("reference", "whole", "sheet", "read+analysis", "plan", "render", "compose",
                                "layout", "draw", "png")}
        for _ in range(args.repeat):
            t = time.perf_counter()
            ref.draw(reference_plan(a, scene), scene.lights)
            runs["reference"].append(time.perf_counter() - t)
            t = time.perf_counter()
            a2 = analyze_file(path)
            ta = time.perf_counter() - t
            res = render_sheet(sheet_input(a2), scene, renderer=renderer)
            runs["whole"].append(time.perf_counter() - t)
            runs["read+analysis"].append(ta)
            runs["sheet"].append(runs["whole"][-1] - ta)
            for k in ("plan", "render", "compose", "layout", "draw", "png"):
                runs[k].append(res.timings[k])
        med = {k: _median(v) for k, v in runs.items()}
        rref = med["reference"]
        n_tiles = len(res.tiles)
        tess = res.camera["tessellation"]
        print(f"{clip}: {n_tiles} tiles of {scene.tile.width}x{scene.tile.height}, "
              f"{res.timings['passes']} render pass(es), tessellation {tess}")
        print(f"  first sheet in process (shaders)        {first * 1000:8.1f} ms")
        print(f"  reference: pyrender tile by tile        {rref * 1000:8.1f} ms   (pre-#13 tessellation, fixed)")
        for k in ("read+analysis", "plan", "render", "compose", "layout", "draw", "png"):
            print(f"  stage {k:<34}{med[k] * 1000:8.1f} ms   {med[k] / rref:5.2f} x ref")
        print(f"  sheet from analysis                     {med['sheet'] * 1000:8.1f} ms   {med['sheet'] / rref:5.2f} x ref")
        print(f"  whole sheet (file -> PNG bytes)         {med['whole'] * 1000:8.1f} ms   {med['whole'] / rref:5.2f} x ref"
              f"   (target <= 0.8, goal 0.5)")
        ratios = [w / r for w, r in zip(runs["whole"], runs["reference"])]
        print(f"  per-run ratio whole / reference         median {_median(ratios):.2f}  "
              f"min {min(ratios):.2f}  max {max(ratios):.2f}")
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
    ref.ctx.close()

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
