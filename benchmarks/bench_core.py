"""Parse + forward kinematics throughput, against a per-frame Python baseline.

    python benchmarks/bench_core.py [--data ../shared/data/cmu] [--repeat 3]

The baseline is what a straightforward implementation does: read the AMC line
by line with ``float()`` per value, then for each frame walk the bones and
multiply 3×3 matrices. Both are measured here, in the same run, on the longest
clips; the baseline's positions are checked against ours. Memory: peak traced
allocation of our path per frame, for clips of different lengths (it should
stay flat: memory grows linearly with frames).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from kaihara_kf.io.asfamc import read_amc, read_asf  # noqa: E402
from kaihara_kf.kinematics import forward_kinematics  # noqa: E402


def _rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def baseline(asf: Path, amc: Path) -> np.ndarray:
    """Per-frame, per-value Python: the thing the vectorised path must beat."""
    sk = read_asf(asf)  # the skeleton is tiny; the work is in the motion
    index = {n: i for i, n in enumerate(sk.names)}
    frames, current = [], None
    for line in amc.read_text().splitlines():
        tok = line.split()
        if not tok or tok[0].startswith(("#", ":")):
            continue
        if len(tok) == 1 and tok[0].isdigit():
            current = {}
            frames.append(current)
        else:
            current[tok[0]] = [float(t) for t in tok[1:]]
    out = np.zeros((len(frames), sk.n_points, 3))
    scale = sk.angle_to_radians
    for f, frame in enumerate(frames):
        R = [None] * sk.n_points
        P = [None] * sk.n_points
        for p, name in enumerate(sk.names):
            vals = frame.get(name, [0.0] * len(sk.channels[p]))
            M = np.eye(3)
            t = np.zeros(3)
            for chan, v in zip(sk.channels[p], vals):
                if chan[0] == "r":
                    M = _rot(chan[1], v * scale) @ M
                elif chan[0] == "t":
                    t["xyz".index(chan[1])] = v
            C = sk.axes[p]
            L = C @ M @ C.T
            parent = sk.parents[p]
            if parent < 0:
                R[p], P[p] = L, sk.root_offset + t
            else:
                R[p] = R[parent] @ L
                P[p] = P[parent] + R[p] @ sk.offsets[p]
            out[f, p] = P[p]
    return out * sk.length_to_metres


def ours(asf: Path, amc: Path) -> np.ndarray:
    return forward_kinematics(read_amc(amc, read_asf(asf))).positions


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return min(times), result


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "cmu"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--clips", type=int, default=3, help="how many of the longest clips")
    args = ap.parse_args()
    data = Path(args.data)
    amcs = sorted(data.glob("*.amc"), key=lambda p: p.stat().st_size, reverse=True)[: args.clips]
    print("| clip | frames | per-frame Python (frames/s) | kaihara_kf (frames/s) | speed-up | max diff (mm) |")
    print("|---|---:|---:|---:|---:|---:|")
    for amc in amcs:
        asf = data / (amc.stem.split("_")[0] + ".asf")
        t_base, p_base = best_of(lambda: baseline(asf, amc), 1)
        t_ours, p_ours = best_of(lambda: ours(asf, amc), args.repeat)
        n = p_ours.shape[0]
        diff = np.abs(p_base - p_ours).max() * 1000
        print(f"| {amc.stem} | {n} | {n / t_base:,.0f} | {n / t_ours:,.0f} | {t_base / t_ours:.0f}× | {diff:.2e} |")

    print()
    print("| clip | frames | peak traced memory (MiB) | bytes per frame |")
    print("|---|---:|---:|---:|")
    for amc in sorted(data.glob("*.amc"), key=lambda p: p.stat().st_size)[::4]:
        asf = data / (amc.stem.split("_")[0] + ".asf")
        tracemalloc.start()
        pos = ours(asf, amc)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"| {amc.stem} | {pos.shape[0]} | {peak / 2**20:.1f} | {peak / pos.shape[0]:,.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
