"""Archive runner throughput: a clip's outputs against its sheet, 1 worker vs 2, local vs external workers.

    python benchmarks/bench_archive.py [--src ../shared/data/cmu] [--scene default]
                                       [--backend osmesa] [--repeat 1] [--no-external]

Measured in one run, on the same clips and machine:

* serial: every clip through :func:`kaihara_kf.summarize` (the sheet alone) and through
  :func:`kaihara_kf.archive.render_task` (sheet, card, preview, thumbnail: what an
  archive clip costs) in one warm process (no Dask), interleaved clip by clip, wall and
  CPU seconds; their ratio is the whole clip's cost in sheets (target <= 1.4), with
  llvmpipe on 1 thread and on all cores;
* ``archive --workers 1`` with ``LP_NUM_THREADS=1`` (a single-threaded worker, as
  each of the 2 workers is), ``--workers 1`` as shipped (llvmpipe gets every
  core), and ``--workers 2``, each on a fresh OUT: clips per second;
* the speed-up of 2 workers over 1 single-threaded worker (the engine's scaling,
  target >= 1.7 on a 2-core machine) and over the shipped 1-worker run;
* engine overhead per clip, two ways: worker time outside the task, and
  (1-worker wall - serial) / clips with the same llvmpipe threads;
* ``archive --scheduler`` on an external cluster: a ``dask scheduler`` and two ``dask
  worker`` processes started here (one thread each, ``LP_NUM_THREADS=1``, Dask's profiler
  off), against the local ``--workers 2``; the round trip's cost per clip is the worker
  time outside the task (scheduling, transfer, idle tail);
* the second run over the unchanged archive (everything skipped), against the first.

Other load on the machine shows up in the figures; ``--repeat N`` keeps the best of
N. The tasks' own wall and CPU seconds are printed: where wall exceeds CPU, a
worker waited for a core another process had.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from kaihara_kf import archive  # noqa: E402
from kaihara_kf.archive import runner  # noqa: E402


def serial(src: Path, scene: str, backend: str | None) -> dict:
    """The work without any engine, in this process (warm renderer): the sheet alone, and a whole clip."""
    from kaihara_kf import __version__, summarize
    from kaihara_kf.render.backend import get_renderer

    clips = [c for c in archive.discover(src).clips if not c.skeleton_error]
    sc = runner._resolve_scene(scene)
    opts = archive.options_key(sc, backend)
    renderer = get_renderer(backend)

    def whole(c):
        motion, skel = runner._read_inputs(c, src, archive.MAX_FILE_BYTES)
        job = archive.ClipJob(source=c.source, motion_name=c.motion_name, skeleton_name=c.skeleton_name,
                              hash=archive.clip_hash(motion, skel, opts), backend=backend, version=__version__)
        return archive.render_task(job, motion, skel, sc)

    def sheet(c):
        return summarize(c.motion, c.skeleton, scene=sc, renderer=renderer)

    whole(clips[-1]), sheet(clips[-1])  # warm: imports, GL context, fonts
    out = {"clips": len(clips)}
    for name in ("sheet", "whole"):
        out[name], out[name + "_cpu"] = 0.0, 0.0
    for c in clips:  # interleaved, so a slow spell hits both alike
        for name, f in (("sheet", sheet), ("whole", whole)):
            t0, c0 = time.perf_counter(), time.process_time()
            f(c)
            out[name] += time.perf_counter() - t0
            out[name + "_cpu"] += time.process_time() - c0
    return out


def serial_in_child(args, lp_threads: int) -> dict:
    """``serial`` in a fresh process: llvmpipe reads LP_NUM_THREADS once per process."""
    env = dict(os.environ, LP_NUM_THREADS=str(lp_threads))
    cmd = [sys.executable, __file__, "--serial-only", "--src", str(args.src), "--scene", args.scene]
    if args.backend:
        cmd += ["--backend", args.backend]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


class ExternalCluster:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, each in a folder of its own."""

    def __init__(self, tmp: Path, workers: int = 2):
        self.tmp, self.n, self.procs = tmp, workers, []

    def __enter__(self) -> str:
        dask = Path(sys.executable).with_name("dask")
        sched = self.tmp / "scheduler.json"
        env = dict(os.environ, LP_NUM_THREADS="1", DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED="False")
        self._start(dask, ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                           "--scheduler-file", str(sched)], "scheduler", env)
        deadline = time.monotonic() + 60
        while not sched.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        for i in range(self.n):
            self._start(dask, ["worker", "--scheduler-file", str(sched), "--nthreads", "1", "--nworkers", "1",
                               "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", "0"], f"worker{i}", env)
        address = json.loads(sched.read_text())["address"]
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(self.n, timeout=120)
        return address

    def _start(self, dask: Path, argv: list, name: str, env: dict) -> None:
        here = self.tmp / name
        here.mkdir(parents=True, exist_ok=True)
        self.procs.append(subprocess.Popen([str(dask), *argv], cwd=here, env=env, stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL, start_new_session=True))

    def __exit__(self, *exc) -> None:
        import signal

        for p in reversed(self.procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)


def run(src: Path, out: Path, workers: int | None, scene: str, backend: str | None, force: bool = True,
        lp_threads: int | None = None, scheduler: str | None = None):
    saved = os.environ.get("LP_NUM_THREADS")
    if lp_threads is not None:
        os.environ["LP_NUM_THREADS"] = str(lp_threads)  # the local workers inherit it
    try:
        res = archive.run_archive(src, out, workers=workers, scheduler=scheduler, scene=scene, backend=backend,
                                  force=force, progress=True, progress_stream=io.StringIO())
    finally:
        if lp_threads is not None:
            if saved is None:
                os.environ.pop("LP_NUM_THREADS", None)
            else:
                os.environ["LP_NUM_THREADS"] = saved
    inside = sum(r.seconds or 0.0 for r in res.records if r.status != "skipped")
    cpu = sum(r.cpu_seconds or 0.0 for r in res.records if r.status == "ok")
    return res, inside, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", type=Path, default=REPO.parent / "shared" / "data" / "cmu")
    ap.add_argument("--scene", default="default")
    ap.add_argument("--backend", default=None, help="osmesa (default), egl or fake")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-external", action="store_true", help="skip the external-cluster run")
    ap.add_argument("--serial-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not args.src.is_dir():
        print(f"bench_archive: {args.src} not found", file=sys.stderr)
        return 2
    if args.serial_only:
        print(json.dumps(serial(args.src, args.scene, args.backend)))
        return 0
    cores = archive.default_workers()
    print(f"clips under {args.src}, scene {args.scene}, backend {args.backend or 'osmesa'}, "
          f"{cores} cores, load average {os.getloadavg()[0]:.2f}")

    serials = {}
    for lp in sorted({1, cores}):
        serials[lp] = min((serial_in_child(args, lp) for _ in range(args.repeat)), key=lambda r: r["whole"])
        r = serials[lp]
        n = r["clips"]
        print(f"serial, llvmpipe {lp} thread(s), sheet alone (summarize): {n} clips in {r['sheet']:6.2f} s = "
              f"{n / r['sheet']:5.2f} clips/s ({r['sheet_cpu']:.1f} s CPU)")
        print(f"serial, llvmpipe {lp} thread(s), whole clip (render_task) : {n} clips in {r['whole']:6.2f} s = "
              f"{n / r['whole']:5.2f} clips/s ({r['whole_cpu']:.1f} s CPU)")
        ratio, cpu_ratio = r["whole"] / r["sheet"], r["whole_cpu"] / r["sheet_cpu"]
        print(f"  a whole clip costs {ratio:.2f} sheets ({cpu_ratio:.2f} in CPU seconds; target <= 1.40) "
              f"{'OK' if ratio <= 1.4 else 'ABOVE TARGET'}")

    configs = [("--workers 1, LP_NUM_THREADS=1", 1, 1), ("--workers 1 (as shipped)", 1, None),
               ("--workers 2 (as shipped)", 2, None)]
    tmp = Path(tempfile.mkdtemp(prefix="bench-archive-"))
    try:
        best = {}
        for _ in range(args.repeat):
            for label, w, lp in configs:  # interleaved, so slow spells hit all alike
                res, inside, cpu = run(args.src, tmp / "out", w, args.scene, args.backend, lp_threads=lp)
                if label not in best or res.seconds < best[label][0].seconds:
                    best[label] = (res, inside, cpu, w)
            if not args.no_external:
                with ExternalCluster(tmp / "cluster") as address:
                    res, inside, cpu = run(args.src, tmp / "out-ext", None, args.scene, args.backend,
                                           scheduler=address)
                label = "--scheduler, 2 external workers"
                if label not in best or res.seconds < best[label][0].seconds:
                    best[label] = (res, inside, cpu, 2)
        rate = {}
        for label in best:
            res, inside, cpu, w = best[label]
            ok = res.count("ok")
            rate[label] = ok / res.seconds
            start = res.engine.startup_s if res.engine else 0.0
            # worker-slot time not spent inside a task (scheduling, transfer, idle tail), per clip
            over = (w * (res.seconds - start) - inside) / max(ok, 1)
            print(f"archive {label:<31}: {ok} clips in {res.seconds:6.2f} s = {rate[label]:5.2f} clips/s "
                  f"(cluster start {start:.2f} s, {over * 1000:.0f} ms/clip of worker time outside the "
                  f"task; tasks {inside:.1f} s wall, {cpu:.1f} s CPU)")
        two = rate[configs[2][0]]
        print(f"2 local workers: {two:.2f} clips/s (target >= 2.50) {'OK' if two >= 2.5 else 'BELOW TARGET'}")
        scale = two / rate[configs[0][0]]
        print(f"speed-up, 2 workers vs 1 single-threaded worker: {scale:.2f}x (target >= 1.70) "
              f"{'OK' if scale >= 1.7 else 'BELOW TARGET'}")
        print(f"speed-up, 2 workers vs 1 worker as shipped       : "
              f"{two / rate[configs[1][0]]:.2f}x")
        ext = "--scheduler, 2 external workers"
        if ext in rate:
            print(f"2 external workers vs 2 local workers            : {rate[ext] / two:.2f}x")
        r1, n = serials[1], serials[1]["clips"]
        one = best[configs[0][0]][0]
        print(f"engine cost vs serial (both llvmpipe 1 thread)   : {(one.seconds - r1['whole']) / n * 1000:.0f} "
              f"ms/clip ((1-worker wall - serial whole clips) / clips, cluster start-up included)")

        first = best[configs[2][0]][0]
        t0 = time.perf_counter()  # OUT holds the last (2-worker) run: nothing has changed
        res, _, _ = run(args.src, tmp / "out", 2, args.scene, args.backend, force=False)
        t_skip = time.perf_counter() - t0
        print(f"second run, unchanged archive: {t_skip:6.3f} s, {res.count('skipped')} skipped, "
              f"{res.rendered} rendered = {t_skip / first.seconds * 100:.1f}% of a first 2-worker run")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
