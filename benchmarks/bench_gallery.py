"""The gallery's own figures: how fast the index opens, and what a rerun costs.

    python benchmarks/bench_gallery.py [--clips 2000] [--repeat 3] [--loads 9] [--against REV]

Measured in one run, on synthetic manifest records (1 clip in 50 failed):

* the index for 50 and for 5,000 clips, opened from disk in headless Chromium: time
  to ready (``DOMContentLoaded``: the page is parsed and its inline script has built
  the first page of cards) and a re-sort (a click on "frames": the script's own time,
  layout included, best of 5 clicks); best of ``--loads`` after one load of each not counted;
* ``write_gallery`` over a fresh archive of ``--clips`` clips (sidecar, sheet and card
  on disk: every page built and written with its fsync), then again over the same,
  unchanged archive (each page's key is read, nothing is rewritten); wall and CPU
  seconds, each the best of ``--repeat`` fresh processes.

``--against REV`` measures the package as it was at git revision REV in the same run
(its ``kaihara_kf/`` taken with ``git archive`` into a temp folder), the two
interleaved so that other load on the machine falls on both, and prints the ratios.
Each tree builds its pages in its own process.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _content(i: int) -> dict:
    """Synthetic content tags, measures and descriptor for clip ``i`` (deterministic); none for a tree
    from before content tags (its gallery would ignore them)."""
    import random

    try:
        from kaihara_kf.content import CONTENT_FORMAT, DIMENSIONS, MEASURES, TAG_NAMES
    except ImportError:
        return {}

    rng = random.Random(i)
    out = {"tags": [t for t in TAG_NAMES if rng.random() < 0.25]}
    out.update({m: (rng.randrange(20) if m in ("steps", "flights") else round(rng.random() * 10, 3)) for m in MEASURES})
    out.update(descriptor=[round(rng.random() * 0.45, 5) for _ in range(DIMENSIONS)], format=CONTENT_FORMAT)
    return out


def synthetic(n: int) -> list[dict]:
    """``n`` manifest records as the archive writes them, content tags included; every 50th clip failed."""
    recs = []
    for i in range(n):
        stem = f"subject{i % 7:02d}/clip-{i:05d}"
        if i % 50 == 49:
            recs.append({"source": f"{stem}.amc", "status": "failed", "error": f"clip-{i:05d}.amc:3: bad value <x>",
                         "outputs": {}, "keyframes": [], "warnings": []})
            continue
        frames = 100 + (i * 37) % 900
        recs.append({"source": f"{stem}.amc", "status": "ok", "clip": f"clip-{i:05d}", "frames": frames,
                     "fps": 120.0, "duration_s": frames / 120.0, "keyframes": list(range(0, frames, 40)),
                     "hash": f"{i:064x}", "warnings": [],
                     "outputs": {"sheet": f"{stem}.png", "json": f"{stem}.json", "card": f"{stem}.card.png",
                                 "preview": f"{stem}.preview.webp"}, "content": _content(i)})
    return recs


def _lay_out(out: Path, recs: list[dict]) -> None:
    """The files write_gallery reads: sidecars (with the card's frames), sheets and cards."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (972, 177), "white").save(buf, format="PNG")
    png = buf.getvalue()
    for rec in recs:
        if rec["status"] != "ok":
            continue
        o = rec["outputs"]
        (out / o["sheet"]).parent.mkdir(parents=True, exist_ok=True)
        (out / o["sheet"]).write_bytes(png)
        (out / o["card"]).write_bytes(png)
        keys = rec["keyframes"]
        side = {"clip": rec["clip"], "frames": rec["frames"], "fps": rec["fps"], "keyframes": keys,
                "times_s": [k / rec["fps"] for k in keys], "card": {"frames": keys[:6]}}
        (out / o["json"]).write_text(json.dumps(side, indent=2) + "\n")


def build(tree: Path, work: Path, clips: int, what: str) -> dict:
    """In a child process whose ``kaihara_kf`` is the one under ``tree``.

    ``what="index"``: the index pages for 50 and 5,000 clips; ``what="write"``: one fresh
    write_gallery over ``clips`` clips and one over the unchanged result (wall and CPU seconds).
    """
    sys.path.insert(0, str(tree))
    from kaihara_kf.archive import gallery

    assert Path(gallery.__file__).resolve().is_relative_to(tree.resolve()), gallery.__file__
    result = {}
    if what == "index":
        for n in (50, 5000):
            path = work / f"index-{n}.html"
            path.write_text(gallery.render_index(synthetic(n), title="bench"), encoding="utf-8")
            result[f"index_{n}"], result[f"index_{n}_bytes"] = str(path), path.stat().st_size
        return result
    recs = synthetic(clips)
    out = work / "archive"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    _lay_out(out, recs)
    for run in ("first", "rerun"):
        t0, c0 = time.perf_counter(), time.process_time()
        gallery.write_gallery(out, recs, title="bench")
        result[run], result[f"{run}_cpu"] = time.perf_counter() - t0, time.process_time() - c0
    shutil.rmtree(out)
    return result


def build_in_child(tree: Path, work: Path, clips: int, what: str) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, __file__, "--build-only", str(tree), "--work", str(work), "--clips", str(clips),
           "--what", what]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=work).stdout
    return json.loads(out.strip().splitlines()[-1])


def open_index(browser, path: str) -> tuple[float, float]:
    """(seconds to DOMContentLoaded, seconds of one re-sort) for the index at ``path``."""
    browser.navigate("about:blank")
    browser.wait_for("location.href === 'about:blank'")
    url = Path(path).as_uri()
    browser.navigate(url)
    browser.wait_for(f"location.href === {json.dumps(url)} && document.body && document.body.dataset.ready === '1'")
    ready = browser.evaluate("performance.getEntriesByType('navigation')[0].domContentLoadedEventEnd") / 1000
    resort = browser.evaluate("""(() => { const b = document.querySelector('.sort button[data-sort=frames]');
        let best = Infinity;
        for (let i = 0; i < 5; i++) {  // ascending, descending, ...
          const t0 = performance.now(); b.click(); document.body.offsetHeight;
          best = Math.min(best, performance.now() - t0);
        }
        return best; })()""") / 1000
    return ready, resort


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=int, default=2000, help="clips in the write_gallery archive")
    ap.add_argument("--repeat", type=int, default=3, help="write_gallery: keep the best of N")
    ap.add_argument("--loads", type=int, default=9, help="Chromium: keep the best of N page loads")
    ap.add_argument("--against", metavar="REV", help="also measure the package at this git revision")
    ap.add_argument("--build-only", metavar="TREE", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    ap.add_argument("--what", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.build_only:
        print(json.dumps(build(Path(args.build_only), Path(args.work), args.clips, args.what)))
        return 0

    sys.path.insert(0, str(REPO / "tests"))
    from _chromium import Chromium  # the tests' DevTools client (websocket-client, from the test extra)

    tmp = Path(tempfile.mkdtemp(prefix="kaihara-bench-gallery-"))
    try:
        trees = {"this tree": REPO}
        if args.against:
            rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", args.against], check=True,
                                 capture_output=True, text=True).stdout.strip()
            old = tmp / f"tree-{rev}"
            old.mkdir()
            archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "kaihara_kf"], check=True,
                                     capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
            trees[f"at {rev}"] = old
        print(f"gallery benchmark: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} "
              f"(other work on the machine included); best of {args.loads} page loads, "
              f"of {args.repeat} write_gallery runs", flush=True)
        work = {name: tmp / f"work-{i}" for i, name in enumerate(trees)}
        built = {name: build_in_child(tree, work[name], args.clips, "index") for name, tree in trees.items()}
        for i in range(args.repeat):  # interleaved, alternating which goes first: the same load on both
            for name in list(trees) if i % 2 == 0 else list(reversed(trees)):
                res = build_in_child(trees[name], work[name], args.clips, "write")
                for key, value in res.items():
                    built[name][key] = min(value, built[name].get(key, value))
        timings: dict[str, dict[str, list[float]]] = {name: {} for name in trees}
        with Chromium(offline=True) as browser:
            for name in trees:  # warm: the browser's caches and its compiled script
                for n in (50, 5000):
                    open_index(browser, built[name][f"index_{n}"])
            for i in range(args.loads):
                for name in list(trees) if i % 2 == 0 else list(reversed(trees)):
                    for n in (50, 5000):
                        ready, resort = open_index(browser, built[name][f"index_{n}"])
                        timings[name].setdefault(f"ready_{n}", []).append(ready)
                        timings[name].setdefault(f"resort_{n}", []).append(resort)
        rows = [("index of 50 clips, size", lambda b, t: b["index_50_bytes"] / 1e6, "MB"),
                ("index of 5,000 clips, size", lambda b, t: b["index_5000_bytes"] / 1e6, "MB"),
                ("index ready, 50 clips", lambda b, t: min(t["ready_50"]), "s"),
                ("index ready, 5,000 clips", lambda b, t: min(t["ready_5000"]), "s"),
                ("re-sort, 5,000 clips", lambda b, t: min(t["resort_5000"]) * 1000, "ms"),
                (f"write_gallery, {args.clips} clips, first", lambda b, t: b["first"], "s"),
                ("  CPU", lambda b, t: b["first_cpu"], "s"),
                (f"write_gallery, {args.clips} clips, unchanged", lambda b, t: b["rerun"], "s"),
                ("  CPU", lambda b, t: b["rerun_cpu"], "s")]
        names = list(trees)
        print(f"{'':38}" + "".join(f"{n:>16}" for n in names) + ("   ratio" if len(names) > 1 else ""))
        for label, get, unit in rows:
            vals = [get(built[n], timings[n]) for n in names]
            line = f"{label:38}" + "".join(f"{v:>13.3f} {unit:<2}" for v in vals)
            if len(vals) > 1:
                line += f"   {vals[0] / vals[1]:.2f}x" if vals[1] else ""
            print(line)
        for n in names:
            b, t = built[n], timings[n]
            print(f"{n}: 5,000 vs 50 clips ready {min(t['ready_5000']) / min(t['ready_50']):.2f}x; "
                  f"unchanged rerun {b['rerun'] / b['first'] * 100:.1f}% of the first write")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
