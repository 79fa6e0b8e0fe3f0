"""Query by example at archive scale: ``search --like`` over a synthetic 100,000-clip manifest.

    python benchmarks/bench_search.py [--clips 100000] [--repeat 20] [--gallery 20000]

Descriptors are synthetic but shaped like real ones (per pair of logical states a
Dirichlet histogram, square-rooted; change rates and motion statistics in [0, 1);
around 400 "kinds of motion" with per-clip scatter), tags drawn at random. The
figures, each against a baseline measured in the same run:

* rank — one ``--like`` query against the index in memory (median of ``--repeat``
  queries), with and without a two-tag filter; baselines: a plain Python loop over the
  records (what a first implementation does) and numpy without the precomputed norms
  and the partial sort (``norm(X - q)`` then a full ``argsort``);
* open — loading the saved index (``search-index.npz``) against building it by
  parsing ``manifest.jsonl`` (what happens once after each archive run);
* command — ``kaihara-kf search OUT --like CLIP --json`` end to end in a fresh
  process, against ``python -c "import kaihara_kf"`` (the interpreter and package start);
* gallery — every clip's five nearest (the clip pages), for ``--gallery`` clips, against one
  ``rank()`` per clip; and a rerun updated from the last answer (one clip changed, none)
  against all pairs again.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from kaihara_kf.content import CONTENT_FORMAT, DIMENSIONS, MEASURES, TAG_NAMES  # noqa: E402
from kaihara_kf.content.descriptor import BLOCK_WEIGHTS, PAIRS  # noqa: E402
from kaihara_kf.content.search import (  # noqa: E402
    INDEX_FILE,
    build_index,
    load_index,
    manifest_stamp,
    nearest_all,
    rank,
    save_index,
)


def synthetic_descriptors(n: int, rng: np.random.Generator, kinds: int = 400) -> np.ndarray:
    """``(n, DIMENSIONS)`` float32 laid out like :func:`compute_descriptor`'s output."""
    pairs = len(PAIRS)
    centres_states = rng.dirichlet(np.full(3, 0.5), size=(kinds, pairs))
    centres_rates = rng.beta(0.7, 2.0, size=(kinds, pairs * 3))
    centres_motion = rng.beta(2.0, 5.0, size=(kinds, DIMENSIONS - pairs * 6))
    kind = rng.integers(0, kinds, size=n)
    states = centres_states[kind] + rng.normal(0, 0.05, size=(n, pairs, 3))
    states = np.clip(states, 0, None)
    states /= np.maximum(states.sum(axis=2, keepdims=True), 1e-9)
    rates = np.clip(centres_rates[kind] + rng.normal(0, 0.05, size=(n, pairs * 3)), 0, 0.999)
    motion = np.clip(centres_motion[kind] + rng.normal(0, 0.03, size=(n, DIMENSIONS - pairs * 6)), 0, 0.999)
    w = BLOCK_WEIGHTS
    out = np.concatenate([np.sqrt(states).reshape(n, -1) * w["state"], rates * w["change"], motion * w["motion"]],
                         axis=1)
    return out.astype(np.float32)


def write_manifest(path: Path, vectors: np.ndarray, rng: np.random.Generator) -> list[str]:
    """A manifest.jsonl of ``len(vectors)`` ok records with content; returns their sources."""
    n = len(vectors)
    tag_bits = rng.random((n, len(TAG_NAMES))) < 0.25
    sources = [f"subjects/{i // 100:04d}/{i:06d}.amc" for i in range(n)]
    with open(path, "w", encoding="utf-8") as fh:
        for i in range(n):
            content = {"tags": [t for t, on in zip(TAG_NAMES, tag_bits[i]) if on],
                       **{m: round(float(rng.random() * 10), 3) for m in MEASURES},
                       "descriptor": [round(float(v), 5) for v in vectors[i]], "format": CONTENT_FORMAT}
            record = {"source": sources[i], "skeleton": None, "hash": f"{i:064x}", "status": "ok", "error": None,
                      "clip": f"{i:06d}", "frames": 480, "fps": 120.0, "duration_s": 4.0,
                      "keyframes": list(range(0, 480, 40)), "outputs": {"sheet": f"{sources[i]}.png"},
                      "warnings": [], "content": content}
            fh.write(json.dumps(record) + "\n")
    return sources


def naive_python(entries: list[dict], like: int, limit: int) -> list[int]:
    q = entries[like]["content"]["descriptor"]
    scored = []
    for i, e in enumerate(entries):
        if i == like:
            continue
        v = e["content"]["descriptor"]
        scored.append((sum((a - b) ** 2 for a, b in zip(v, q)), i))
    scored.sort()
    return [i for _, i in scored[:limit]]


def naive_numpy(vectors: np.ndarray, like: int, limit: int) -> list[int]:
    d = np.linalg.norm(vectors - vectors[like], axis=1)
    d[like] = np.inf
    return list(np.argsort(d, kind="stable")[:limit])


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _command(args: list[str]) -> float:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed: {proc.stderr.strip()}")
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clips", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--gallery", type=int, default=20_000, help="clips for the all-nearest figure")
    args = ap.parse_args()
    rng = np.random.default_rng(7)
    n = args.clips
    print(f"{n} clips, {DIMENSIONS} float32 per descriptor ({n * DIMENSIONS * 4 / 1e6:.1f} MB), "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    vectors = synthetic_descriptors(n, rng)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        manifest = out / "manifest.jsonl"
        write_manifest(manifest, vectors, rng)
        print(f"manifest.jsonl {manifest.stat().st_size / 1e6:.1f} MB")

        t0 = time.perf_counter()
        with open(manifest, encoding="utf-8") as fh:
            entries = [json.loads(line) for line in fh]
        index = build_index(entries)
        build_s = time.perf_counter() - t0
        save_index(out / INDEX_FILE, index, manifest_stamp(manifest))
        load_s = _median_time(lambda: load_index(out / INDEX_FILE, manifest_stamp(manifest)), 5)
        print(f"open : load {INDEX_FILE} {load_s * 1e3:7.1f} ms ({(out / INDEX_FILE).stat().st_size / 1e6:.1f} MB)"
              f"   vs parse manifest + build {build_s * 1e3:7.0f} ms  -> {build_s / load_s:.0f}x")

        queries = rng.integers(0, n, size=args.repeat)
        it = iter(np.tile(queries, 100))
        rank_s = _median_time(lambda: rank(index, int(next(it)), limit=10), args.repeat)
        tagged_s = _median_time(lambda: rank(index, int(next(it)), tags=["steps", "travels"], limit=10), args.repeat)
        numpy_s = _median_time(lambda: naive_numpy(index.vectors, int(next(it)), 10), args.repeat)
        python_s = _median_time(lambda: naive_python(entries, int(next(it)), 10), max(1, args.repeat // 10))
        same = [h.index for h in rank(index, int(queries[0]), limit=10)] == naive_numpy(index.vectors,
                                                                                        int(queries[0]), 10)
        print(f"rank : {rank_s * 1e3:7.2f} ms per query ({tagged_s * 1e3:.2f} ms with 2 tags)"
              f"   vs numpy norm+argsort {numpy_s * 1e3:7.2f} ms ({numpy_s / rank_s:.1f}x)"
              f"   vs Python loop {python_s * 1e3:7.0f} ms ({python_s / rank_s:.0f}x); same top 10: {same}")

        like = entries[int(queries[0])]["source"]
        startup_s = min(_command(["-c", "import kaihara_kf"]) for _ in range(3))
        command_s = min(_command(["-m", "kaihara_kf", "search", str(out), "--like", like, "--json"])
                        for _ in range(3))
        print(f"command: search --like --json {command_s * 1e3:6.0f} ms end to end"
              f"   vs python -c 'import kaihara_kf' {startup_s * 1e3:6.0f} ms"
              f"  -> search itself {max(command_s - startup_s, 0) * 1e3:.0f} ms; target < 1000 ms: "
              f"{'OK' if command_s < 1.0 else 'MISSED'}")
        (out / INDEX_FILE).unlink()
        cold_s = _command(["-m", "kaihara_kf", "search", str(out), "--like", like, "--json"])
        print(f"command, first search after an archive run (no saved index): {cold_s * 1e3:6.0f} ms")

    m = min(args.gallery, n)
    small = build_index({"source": f"c{i}", "content": {"descriptor": vectors[i].tolist(), "tags": [],
                                                         "format": CONTENT_FORMAT}} for i in range(m))
    t0 = time.perf_counter()
    ids, dists = nearest_all(small, k=5)
    all_s = time.perf_counter() - t0
    previous = (small.keys, small.vectors, ids, dists)
    changed = small.vectors.copy()
    changed[m // 2] = synthetic_descriptors(1, rng)[0]  # one clip re-rendered with other content
    later = type(small)(keys=small.keys, names=small.names, vectors=changed, tags=small.tags,
                        measures=small.measures)
    t0 = time.perf_counter()
    nearest_all(later, k=5, previous=previous)
    update_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    nearest_all(small, k=5, previous=previous)
    same_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i in range(min(200, m)):
        rank(small, i, limit=5)
    per_query = (time.perf_counter() - t0) / min(200, m)
    print(f"gallery: five nearest of each of {m} clips {all_s:6.2f} s ({all_s / m * 1e6:.0f} us per clip)"
          f"   vs one rank() per clip {per_query * m:6.2f} s ({per_query * m / all_s:.1f}x)")
    print(f"gallery rerun: one clip changed {update_s:6.2f} s, none {same_s:6.2f} s (updated from the last "
          f"answer)   vs all pairs again {all_s:6.2f} s ({all_s / update_s:.0f}x, {all_s / same_s:.0f}x)")


if __name__ == "__main__":
    main()
