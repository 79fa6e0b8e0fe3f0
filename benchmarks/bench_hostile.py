"""Hostile-input figures for the README: inputs tried, handled cleanly, and a 1M-frame AMC file.

    PYTHONPATH=. python benchmarks/bench_hostile.py [--seeds 20] [--frames 1000000] [--show 10]
                                                    [--method kaihara] [--hostile 0] [--paths 0]

1. Every mutation kind of ``tests/_hostile.py`` (truncation, byte flips, line
   duplication/deletion, extreme numbers, line endings/BOM/NUL, huge counts) with
   seeds 0..N-1 on every source clip (the bundled sample; two CMU trials and a CMU BVH
   when ../shared is present), each run as ``kaihara-kf select --json``: in this
   process, except the huge counts, which run in a child limited to 2 GB of address
   space. Prints inputs tried, handled cleanly (exit 2 with one line, or exit 0 with a
   correct-looking result) and the first few that were not.
2. A ``--frames``-frame AMC file (the sample walk's frames repeated) written to a
   temporary folder: wall time and peak RSS of ``kaihara-kf select`` on it in a child
   process, beside the same for the sample itself (360 frames) measured in the same run
   (``--method`` picks the selection method for these two runs).
3. Hostile paths (``tests/_hostile.py``: /dev/zero, a FIFO, a folder, an oversized sparse
   file) for every path option of ``options.OPTIONS``, each a ``kaihara-kf`` child with
   1 GiB of address space: exit status, wall time and peak RSS, beside ``select`` on the
   sample measured in the same run.

Times are wall-clock on whatever machine runs this; compare the two rows, not across machines.
"""

from __future__ import annotations

import argparse
import collections
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO))

import _hostile as H  # noqa: E402

SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))

_MEASURE = """
import resource, sys, time
limit = int(sys.argv.pop(1))  # keep a runaway reader from taking the machine down
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
t = time.perf_counter()
from kaihara_kf.cli import main
code = main(sys.argv[1:])
wall = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(f"{code} {wall:.3f} {peak:.1f}", file=sys.stderr)
"""


def long_amc(frames: int, folder: Path) -> Path:
    """``sample_99.amc``: the sample walk's frames repeated to ``frames`` frames (and sample.asf beside it)."""
    assets = REPO / "assets"
    (folder / "sample.asf").write_bytes((assets / "sample.asf").read_bytes())
    text = (assets / "sample_01.amc").read_text().splitlines()
    first = next(i for i, line in enumerate(text) if line.strip().isdigit())
    header, body = text[:first], text[first:]
    blocks, block = [], []
    for line in body:
        if line.strip().isdigit():
            if block:
                blocks.append(block)
            block = []
        else:
            block.append(line)
    blocks.append(block)
    out = folder / "sample_99.amc"
    with open(out, "w") as fh:
        fh.write("\n".join(header) + "\n")
        for f in range(frames):
            fh.write(f"{f + 1}\n" + "\n".join(blocks[f % len(blocks)]) + "\n")
    return out


def measure(path: Path, limit_gb: float, method: str | None = None) -> tuple[int, float, float]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    extra = ["--method", method] if method else []
    proc = subprocess.run([sys.executable, "-c", _MEASURE, str(int(limit_gb * 2**30)), "select", str(path), "--json",
                           *extra], capture_output=True, text=True, env=env, timeout=3600)
    try:
        code, wall, peak = proc.stderr.strip().splitlines()[-1].split()
        return int(code), float(wall), float(peak)
    except (IndexError, ValueError):  # killed before it could report
        return proc.returncode, float("nan"), float("nan")


def measure_argv(argv: list[str], limit_gb: float) -> tuple[int, str, list[str], float, float]:
    """``kaihara-kf ARGV`` in a bounded child: (exit, stdout, stderr lines, wall s, peak RSS MB)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    try:
        proc = subprocess.run([sys.executable, "-c", _MEASURE, str(int(limit_gb * 2**30)), *argv],
                              capture_output=True, text=True, env=env, timeout=60)
    except subprocess.TimeoutExpired:
        return -1, "", ["hung: no answer in 60 s"], float("nan"), float("nan")
    err = proc.stderr.strip().splitlines()
    try:
        code, wall, peak = err[-1].split()
        return int(code), proc.stdout, err[:-1], float(wall), float(peak)
    except (IndexError, ValueError):  # killed before it could report
        return proc.returncode, proc.stdout, err, float("nan"), float("nan")


def hostile_paths() -> None:
    """Section 3: every path option against every hostile path, timed against a plain run."""
    with tempfile.TemporaryDirectory(prefix="kaihara-paths-") as tmp:
        folder = Path(tmp)
        code, _, _, wall, peak = measure_argv(["select", str(REPO / "assets" / "sample_01.amc"), "--json"], 1.0)
        print(f"hostile paths (child, 1 GiB address space); baseline select on sample_01: exit {code}, "
              f"{wall:.2f} s, peak RSS {peak:.0f} MB")
        for option in H.path_options():
            for how, expected in H.HOSTILE_PATHS.items():
                case = folder / f"{option.name}-{how}"
                case.mkdir()
                value = H.hostile_path(how, case, H.file_kind_of(option.name))
                code, out, err, wall, peak = measure_argv(H.option_argv(option, value, case), 1.0)
                why = H.path_verdict(code, out, err, expected)
                print(f"  --{option.name:9s} {how:10s} exit {code}  {wall:6.2f} s  peak RSS {peak:5.0f} MB  "
                      f"{'clean' if why is None else 'NOT CLEAN: ' + why}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per source and mutation kind")
    ap.add_argument("--frames", type=int, default=1_000_000, help="frames in the long AMC file (0: skip)")
    ap.add_argument("--show", type=int, default=10, help="unclean cases to print")
    ap.add_argument("--method", help="selection method for the long-file runs (default: the CLI's)")
    ap.add_argument("--hostile", type=int, default=1, help="0: skip the hostile inputs, only the long file")
    ap.add_argument("--paths", type=int, default=1, help="0: skip the hostile paths")
    ap.add_argument("--memory-limit-gb", type=float, default=12.0,
                    help="address-space limit of the long-file child (exit 1 with MemoryError past it)")
    args = ap.parse_args()

    srcs = H.sources(SHARED / "data" / "cmu", SHARED / "data" / "cmu-bvh")
    tried, clean, bad = 0, 0, []
    by_kind = collections.Counter()
    t0 = time.perf_counter()
    for src in srcs if args.hostile else ():
        for kind in H.MUTATIONS:
            for seed in range(args.seeds):
                why = H.try_variant(src, kind, seed, child=kind not in H.IN_PROCESS)
                tried += 1
                if why is None:
                    clean += 1
                else:
                    by_kind[kind] += 1
                    bad.append(f"{src.label} {kind} seed={seed}: {why}")
    elapsed = time.perf_counter() - t0
    print(f"sources: {', '.join(s.label for s in srcs)}")
    print(f"hostile inputs tried: {tried}, handled cleanly: {clean} ({100.0 * clean / max(tried, 1):.1f} %) "
          f"in {elapsed:.1f} s")
    if bad:
        print("not clean, by kind: " + ", ".join(f"{k} {n}" for k, n in sorted(by_kind.items())))
        for line in bad[:args.show]:
            print("  " + line)

    if args.frames:
        with tempfile.TemporaryDirectory(prefix="kaihara-long-") as tmp:
            t = time.perf_counter()
            path = long_amc(args.frames, Path(tmp))
            size = path.stat().st_size / 1e6
            print(f"long AMC: {args.frames} frames, {size:.0f} MB, written in {time.perf_counter() - t:.1f} s")
            for label, p in (("sample_01 (360 frames)", REPO / "assets" / "sample_01.amc"),
                             (f"{args.frames} frames", path)):
                code, wall, peak = measure(p, args.memory_limit_gb, args.method)
                method = args.method or "default method"
                print(f"  select --json ({method}) on {label:24s} exit {code}  {wall:8.2f} s  peak RSS {peak:8.0f} MB")
    if args.paths:
        hostile_paths()


if __name__ == "__main__":
    main()
