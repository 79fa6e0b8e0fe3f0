"""Byte identity of rendered sheets across a refactor: sha256 of every sheet and preview.

    python benchmarks/sheet_hashes.py -o before.json [--images DIR] [--backends osmesa fake]
    python benchmarks/sheet_hashes.py -o after.json --images DIR2 --compare before.json --before-images DIR

For the 19 CMU clips (``../shared/data/cmu``) and the bundled sample clips, every
layout (grid, strip, overlay, card) in every bundled scene (default, thumbnail,
paper, card) on each backend, plus the gallery extras
(:func:`kaihara_kf.render.preview.clip_extras`: card PNG and animated WebP
preview). Each clip is analysed once; only public entry points are used, so the
script runs unchanged before and after a restructuring. ``--compare`` lists every
entry whose bytes differ and, with both image folders, the mean absolute
difference of the decoded pixels (or the two sizes when they differ).
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))
LAYOUTS = ("grid", "strip", "overlay", "card")
SCENES = ("default", "thumbnail", "paper", "card")


def clips():
    """``[(name, motion, skeleton)]``: the CMU clips, then the sample."""
    cmu = SHARED / "data" / "cmu"
    out = [(p.stem, p, cmu / f"{p.stem.split('_')[0]}.asf") for p in sorted(cmu.glob("*.amc"))]
    from kaihara_kf.resources import assets_dir

    assets = assets_dir()
    out += [(p.stem, p, assets / "sample.asf") for p in sorted(assets.glob("sample_*.amc"))]
    return out


def _extras(analysis, renderer, scene):
    from kaihara_kf.render import preview

    got = preview.clip_extras(analysis, renderer=renderer, scene=scene)
    return getattr(got, "files", got)  # {name: bytes}


def record(backends, images: Path | None) -> dict:
    from kaihara_kf.pipeline import analyze_file, render_analysis
    from kaihara_kf.render.backend import get_renderer

    hashes = {}
    for name, motion, skeleton in clips():
        t0 = time.perf_counter()
        analysis = analyze_file(motion, skeleton)
        for backend in backends:
            renderer = get_renderer(backend)
            outputs = {}
            for scene in SCENES:
                for layout in LAYOUTS:
                    summary = render_analysis(analysis, scene=scene, layout=layout, renderer=renderer)
                    outputs[f"{scene}.{layout}.png"] = summary.png
            for fname, data in _extras(analysis, renderer, "default").items():
                outputs[f"extras.{fname}"] = data
            for key, data in outputs.items():
                hashes[f"{name}/{backend}/{key}"] = hashlib.sha256(data).hexdigest()
                if images is not None:
                    path = images / name / backend / key
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_bytes(data)
        print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return hashes


def _pixels(path: Path):
    """All frames of an image as one float array (an animated WebP: stacked)."""
    import numpy as np
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return np.stack([np.asarray(f.convert("RGB"), dtype=np.float64) for f in ImageSequence.Iterator(im)])


def compare(before: dict, after: dict, before_images: Path | None, after_images: Path | None) -> int:
    changed = sorted(k for k in before.keys() & after.keys() if before[k] != after[k])
    missing = sorted(before.keys() ^ after.keys())
    same = len(before.keys() & after.keys()) - len(changed)
    print(f"{same} identical, {len(changed)} changed, {len(missing)} only in one run")
    for key in missing:
        print(f"  only in {'before' if key in before else 'after'}: {key}")
    for key in changed:
        note = ""
        if before_images and after_images:
            a, b = _pixels(before_images / key), _pixels(after_images / key)
            if a.shape == b.shape:
                note = f"mean abs diff {abs(a - b).mean():.3f}/255, max {abs(a - b).max():.0f}"
            else:
                note = f"size {a.shape[2]}x{a.shape[1]} ({a.shape[0]} fr) -> {b.shape[2]}x{b.shape[1]} ({b.shape[0]} fr)"
        print(f"  changed: {key}  {note}")
    return 1 if changed or missing else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, required=True, help="JSON file of {entry: sha256}")
    ap.add_argument("--backends", nargs="+", default=["osmesa", "fake"])
    ap.add_argument("--images", type=Path, help="also write every image under this folder")
    ap.add_argument("--compare", type=Path, help="an earlier run's JSON")
    ap.add_argument("--before-images", type=Path, help="the earlier run's --images folder")
    args = ap.parse_args(argv)
    hashes = record(args.backends, args.images)
    args.output.write_text(json.dumps(hashes, indent=1, sort_keys=True) + "\n")
    print(f"{len(hashes)} entries -> {args.output}")
    if args.compare:
        return compare(json.loads(args.compare.read_text()), hashes, args.before_images, args.images)
    return 0


if __name__ == "__main__":
    sys.exit(main())
