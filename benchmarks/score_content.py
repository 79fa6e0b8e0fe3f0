"""Content tags and query by example on every CMU clip: the tags, the nearest clips, a confusion table.

    python benchmarks/score_content.py [--cmu DIR] [--bvh DIR]

Each clip of ``../shared/data/cmu/`` (and the BVH conversions in ``cmu-bvh/``) gets a
kind from CMU's own index (``SOURCES.md``): walk, run, jump, or other (dance, boxing,
martial arts). For each clip the script prints its tags and measures, then its three
nearest clips; the confusion table counts, per kind, the kind of the nearest other
clip — a clip's own conversion to another format (02_01.amc and 02_01.bvh) is left
out of its candidates, or the table would measure the reader, not the descriptor.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from kaihara_kf.content import describe  # noqa: E402
from kaihara_kf.content.search import build_index, rank  # noqa: E402
from kaihara_kf.pipeline import analyze_file  # noqa: E402

#: CMU index descriptions (SOURCES.md) of the trials that are not "other".
KINDS = {"02_01": "walk", "07_05": "walk", "16_15": "walk",
         "02_03": "run", "09_06": "run", "16_35": "run",
         "13_39": "jump", "01_01": "jump"}
ORDER = ("walk", "run", "jump", "other")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cmu", type=Path, default=REPO.parent / "shared" / "data" / "cmu")
    ap.add_argument("--bvh", type=Path, default=REPO.parent / "shared" / "data" / "cmu-bvh")
    args = ap.parse_args()
    files = sorted(args.cmu.glob("*.amc")) + sorted(args.bvh.glob("*.bvh"))
    entries, seconds = [], []
    print(f"{'clip':12s} {'kind':6s} {'tags':52s} steps flights  dist_m turn_deg")
    for path in files:
        analysis = analyze_file(path, method="uniform")
        t0 = time.perf_counter()
        content = describe(analysis)
        seconds.append((time.perf_counter() - t0) / max(analysis.clip.n_frames, 1))
        key = f"{path.stem}{path.suffix}"
        entries.append({"source": key, "clip": path.stem, "content": content.to_dict()})
        m = content.tags.measures
        print(f"{key:12s} {KINDS.get(path.stem, 'other'):6s} {' '.join(content.tags.names):52s} {m['steps']:5d} "
              f"{m['flights']:7d} {m['distance_m']:7.1f} {m['turn_deg']:8.0f}")
    index = build_index(entries)
    print(f"\ndescribe(): {np.mean(seconds) * 1e6:.1f} us per frame (mean over clips)\n")
    confusion = {k: dict.fromkeys(ORDER, 0) for k in ORDER}
    for i, key in enumerate(index.keys):
        stem = index.names[i]
        hits = [h for h in rank(index, i, limit=None) if h.name != stem]  # not its own conversion
        kind = KINDS.get(stem, "other")
        confusion[kind][KINDS.get(hits[0].name, "other")] += 1
        print(f"{key:12s} {kind:6s} -> " + ", ".join(f"{h.key} ({KINDS.get(h.name, 'other')}, {h.distance:.2f})"
                                                    for h in hits[:3]))
    print("\nnearest other clip (rows: the clip's kind, columns: its nearest clip's kind)")
    print(f"{'':8s}" + "".join(f"{k:>7s}" for k in ORDER))
    for k in ORDER:
        print(f"{k:8s}" + "".join(f"{confusion[k][c]:7d}" for c in ORDER))


if __name__ == "__main__":
    main()
