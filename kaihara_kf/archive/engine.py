"""Running clip jobs on Dask: a local cluster or an existing scheduler.

How one bad clip stays alone:

* **One clip per worker thread, placed by us.** Each job is pinned to a worker
  with a free thread (``workers=[addr]``, no stealing), so a single-threaded
  worker never holds a second clip that could die with it. Only the in-flight
  clips' bytes are in memory at once.
* **A killed clip is retried alone.** Dask's ``allowed-failures`` is 0, so every
  clip on a worker that dies errs at once (``KilledWorker``); each is tried again
  on a worker with nothing else running. One that dies alone too is ``crash``.
  (With Dask's own retries and two clips queued per worker, a bystander got the
  culprit's strike: ``test_worker_death_fails_that_clip_only`` failed 1 run in 12.)
* **A per-clip time limit.** A clip running longer than ``timeout_s`` is
  ``timeout``; its worker process is ended (its nanny starts a fresh one), since a
  thread cannot be stopped, and the run goes on.
* **Ctrl-C and SIGTERM.** Local workers start with SIGINT ignored, so the
  terminal's interrupt reaches this process only (no tracebacks from the workers);
  the cluster is closed with its loggers quiet. (The CLI turns SIGTERM into the same
  interrupt.)

The scheduling loop is :class:`_Schedule`: its state (what waits, what runs where,
which workers we ended) and one method per transition. Dask is imported inside
:func:`run_jobs` only: it is an optional extra (without it, clips run in this
process).
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import STOP_REQUESTED, UsageError
from ..options import ARCHIVE_TIMEOUT_S, spelling
from .discover import Unreadable
from .task import ClipResult, failed, render_task

if TYPE_CHECKING:
    from distributed import Future

    from .discover import ClipSource
    from .task import ClipJob

__all__ = ["EngineInfo", "run_jobs", "default_workers", "DEFAULT_TIMEOUT_S"]

#: Per-clip time limit by default (:data:`kaihara_kf.options.ARCHIVE_TIMEOUT_S`).
DEFAULT_TIMEOUT_S = ARCHIVE_TIMEOUT_S
#: How long to wait for a worker to appear before failing what is left.
NO_WORKER_GRACE_S = 120.0


@dataclass(frozen=True)
class EngineInfo:
    """The cluster a run used: workers and thread slots, start-up time, address, workers ended."""

    workers: int = 0
    slots: int = 0
    startup_s: float = 0.0
    address: str | None = None
    workers_ended: int = 0

    def to_dict(self) -> dict:
        return {"workers": self.workers, "slots": self.slots, "startup_s": self.startup_s,
                "address": self.address, "workers_ended": self.workers_ended}


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


@dataclass
class _Running:
    job: ClipJob
    clip: ClipSource
    worker: str
    started: float
    future: Future
    alone: bool


def run_jobs(items, finished, *, load, workers=None, scheduler=None, scene=None, work=None,
             timeout_s: float = DEFAULT_TIMEOUT_S) -> EngineInfo:
    """Run ``items`` — ``(ClipJob, clip)`` pairs, longest first — calling ``finished(clip, ClipResult)``.

    ``load(clip) -> (motion bytes, skeleton bytes or None)`` runs here just before a
    clip is sent; it raises :class:`kaihara_kf.archive.discover.Unreadable` for a
    file that cannot be read, which becomes that clip's failure.
    """
    try:
        import dask  # optional: without it, clips run in this process
        from distributed import Client
    except ImportError:
        if scheduler:
            raise UsageError("a Dask scheduler was given, but Dask is not installed: "
                             "pip install 'kaihara_kf[archive]', or leave the scheduler out",
                             option="scheduler") from None
        # A plain `pip install kaihara_kf[render]` still runs `demo` and small archives:
        # one clip at a time in this process (no crash isolation or timeout without workers).
        return _run_in_process(items, finished, load=load, scene=scene, work=work)

    t0 = time.perf_counter()
    cluster = client = None
    interrupted = False
    # Dask's statistical profiler samples every worker thread's stack 100 times a second:
    # about a fifth of a rendering worker's CPU (measured with bench_archive.py), for a
    # dashboard nobody opens here. Local workers inherit this config from their nannies;
    # external workers are told in the README (DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED).
    with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                          "distributed.worker.profile.enabled": False,
                          "distributed.nanny.pre-spawn-environ": _worker_environ(dask)}):
        try:
            with _HeldStop():  # a stop during the start is delivered once the cluster is whole
                if scheduler:
                    client = _connect(scheduler)
                else:
                    cluster = _local_cluster(min(workers or default_workers(), len(items)))
                    client = Client(cluster, set_as_default=False)
            info = client.scheduler_info()
            startup = round(time.perf_counter() - t0, 3)
            with client.as_current():  # distributed.wait finds it
                ended = _Schedule(client, items, finished, load=load, scene=scene, work=work,
                                  timeout_s=timeout_s).run()
            return EngineInfo(workers=len(info["workers"]),
                              slots=sum(w.get("nthreads", 1) for w in info["workers"].values()),
                              startup_s=startup, address=info.get("address"), workers_ended=ended)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            if interrupted:
                _quiet_dask_logs()
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()


#: glibc's largest dynamic mmap threshold (32 MiB), fixed for worker processes; see _worker_environ.
WORKER_MMAP_THRESHOLD = 32 * 1024 * 1024


def _worker_environ(dask) -> dict:
    """Dask's environment for new worker processes, plus ``MALLOC_MMAP_THRESHOLD_``.

    Dask spawns workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also stops glibc
    from raising its mmap threshold: every array over 128 KiB (atlases, composites,
    PNG rows) is then a fresh mmap, page-faulted and zeroed again, and a worker spent
    30-60 % more CPU per clip than the same loop in a plain process (measured in-worker,
    README "On a cluster"). A fixed 32 MiB threshold keeps those arrays in the heap.
    """
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}) or {})
    environ.setdefault("MALLOC_MMAP_THRESHOLD_", WORKER_MMAP_THRESHOLD)
    return environ


class _HeldStop:
    """Holds a SIGTERM that arrives while the cluster starts, and delivers it after.

    An interrupt inside Dask's start leaves a half-made cluster, which Dask's own exit
    hook then fails to close, with a traceback. SIGTERM is held only where a handler
    of this program's stands (the CLI turns it into the interrupt Ctrl-C raises); Ctrl-C
    itself is ignored while the workers start (see :func:`_local_cluster`).
    """

    def __enter__(self) -> "_HeldStop":
        self.held, self.previous = None, None
        try:
            current = signal.getsignal(signal.SIGTERM)
            if callable(current):
                self.previous = signal.signal(signal.SIGTERM, self._hold)
        except ValueError:  # not the main thread: signals are not ours to handle
            pass
        return self

    def _hold(self, signum, frame) -> None:
        self.held = signum

    def __exit__(self, *exc) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)
            if self.held is not None and exc[0] is None:
                signal.raise_signal(self.held)  # the program's handler runs now


def _run_in_process(items, finished, *, load, scene, work) -> EngineInfo:
    for job, clip in items:
        try:
            motion, skeleton = load(clip)
        except Unreadable as exc:
            finished(clip, failed(job.hash, str(exc), "unreadable", retry=True))
            continue
        finished(clip, render_task(job, motion, skeleton, scene, work))
    return EngineInfo(workers=0, slots=1, address="in-process (Dask not installed)")


@dataclass
class _Waiting:
    job: ClipJob
    clip: ClipSource
    alone: bool = False  # a retry after a worker died: runs only on an otherwise idle worker


class _Schedule:
    """The scheduling loop's state and its transitions (one clip per worker thread, placed by us).

    State: ``pending`` clips (longest first), ``running`` futures by key (and the keys
    per worker), the workers' thread counts as last seen, the workers we ended and
    that may linger (``doomed``), and since when no usable worker was seen.
    """

    #: Seconds between looks at the scheduler's worker list while nothing changes.
    REFRESH_S = 1.0

    def __init__(self, client, items, finished, *, load, scene, work, timeout_s: float):
        from distributed import KilledWorker, wait  # Dask: optional (see the module docstring)
        from distributed.client import FutureCancelledError

        self._wait, self._killed, self._cancelled = wait, KilledWorker, FutureCancelledError
        self.client, self.finished, self.load = client, finished, load
        self.scene, self.work, self.timeout_s = scene, work, timeout_s
        self.pending: deque[_Waiting] = deque(_Waiting(job, clip) for job, clip in items)
        self.running: dict[str, _Running] = {}
        self.per_worker: dict[str, set[str]] = {}
        self.threads: dict[str, int] = {}
        self.doomed: set[str] = set()
        self.ended = 0
        self.submitted = 0
        self.stale = True  # look at the worker list on the next turn
        self.last_refresh = -1e9
        self.no_worker_since: float | None = None

    def run(self) -> int:
        """Run every clip to a result; returns how many worker processes were ended."""
        while self.pending or self.running:
            if STOP_REQUESTED.is_set():  # a stop whose interrupt a library swallowed (errors.py)
                raise KeyboardInterrupt
            now = time.monotonic()
            if self.stale or now - self.last_refresh > self.REFRESH_S:
                self.refresh_workers(now)
                if self.no_worker_since is not None and now - self.no_worker_since > NO_WORKER_GRACE_S:
                    self.give_up()
                    break
            self.fill()
            if not self.running:
                time.sleep(0.2)  # waiting for workers to (re)appear
                self.stale = True
                continue
            for fut in self.wait_done():
                self.collect(fut)
            self.expire(time.monotonic())
        return self.ended

    # --- transitions ----------------------------------------------------------------------

    def refresh_workers(self, now: float) -> None:
        """Read the worker list; requeue clips pinned to workers that left before starting them."""
        self.threads = {a: w.get("nthreads", 1) for a, w in self.client.scheduler_info()["workers"].items()}
        self.last_refresh, self.stale = now, False
        self.doomed &= set(self.threads)
        for key, r in list(self.running.items()):
            if r.worker not in self.threads and not r.future.done():  # it would wait forever
                r.future.cancel()
                self.forget(key)
                self.pending.appendleft(_Waiting(r.job, r.clip, r.alone))
        if set(self.threads) - self.doomed:  # a worker we ended and that lingers does not count
            self.no_worker_since = None
        elif self.no_worker_since is None:
            self.no_worker_since = now

    def give_up(self) -> None:
        """No worker for too long: every clip left fails (retried next run)."""
        left = [(w.job, w.clip) for w in self.pending] + [(r.job, r.clip) for r in self.running.values()]
        self.pending.clear()
        self.running.clear()
        for job, clip in left:
            self.finished(clip, failed(job.hash, f"{job.motion_name}: no Dask worker left to run it",
                                       "no_workers", retry=True))

    def fill(self) -> None:
        """Give free threads work: a retried clip only to an empty worker, and alone there."""
        for addr in sorted(self.threads):
            while self.pending and addr not in self.doomed:
                busy = self.per_worker.get(addr, set())
                if any(self.running[k].alone for k in busy) or len(busy) >= self.threads[addr]:
                    break
                if self.pending[0].alone and busy:
                    break
                self.submit(addr, self.pending.popleft())

    def submit(self, addr: str, item: _Waiting) -> None:
        try:
            motion, skeleton = self.load(item.clip)
        except Unreadable as exc:
            self.finished(item.clip, failed(item.job.hash, str(exc), "unreadable", retry=True))
            return
        self.submitted += 1
        fut = self.client.submit(render_task, item.job, motion, skeleton, self.scene, self.work,
                                 key=f"clip-{item.job.hash[:16]}-{self.submitted}", pure=False,
                                 workers=[addr], allow_other_workers=False)
        self.running[fut.key] = _Running(item.job, item.clip, addr, time.monotonic(), fut, item.alone)
        self.per_worker.setdefault(addr, set()).add(fut.key)

    def wait_done(self):
        try:
            return self._wait([r.future for r in self.running.values()], timeout=0.5,
                              return_when="FIRST_COMPLETED").done
        except TimeoutError:
            return ()

    def collect(self, fut) -> None:
        """A finished future: its result, a retry alone (its worker died), or a crash."""
        if fut.key not in self.running:
            return
        r = self.running[fut.key]
        self.forget(fut.key)
        try:
            result = fut.result()
        except self._cancelled:
            self.pending.appendleft(_Waiting(r.job, r.clip, r.alone))
            return
        except self._killed:
            self.stale = True
            if not r.alone:
                self.pending.appendleft(_Waiting(r.job, r.clip, True))  # maybe a bystander: alone again
                fut.release()
                return
            result = failed(r.job.hash, f"{r.job.motion_name}: the worker process died while "
                                        f"rendering this clip, twice, the second time alone "
                                        f"on its worker (KilledWorker)", "crash", retry=True,
                            seconds=None, worker=None)
        except Exception as exc:  # the task itself could not run there (e.g. cannot unpickle): this clip fails
            result = failed(r.job.hash, f"{r.job.motion_name}: the worker failed: "
                                        f"{type(exc).__name__}: {exc}", "crash", retry=True, seconds=None)
        fut.release()
        self.finished(r.clip, result)

    def expire(self, now: float) -> None:
        """Clips past the time limit fail; their worker processes are ended (a thread cannot be stopped)."""
        for key, r in list(self.running.items()):
            if now - r.started <= self.timeout_s or r.future.done():
                continue
            self.forget(key)
            self.end_worker(r.worker)  # its other clips err with KilledWorker and are retried alone
            r.future.release()
            self.finished(r.clip, ClipResult(
                hash=r.job.hash, status="failed", error_kind="timeout", retry=False,
                error=f"{r.job.motion_name}: still running after {self.timeout_s:g} s, stopped; "
                      f"raise the limit ({spelling('timeout', 'archive')})",
                seconds=round(now - r.started, 3)))
            self.stale = True

    def end_worker(self, addr: str) -> None:
        """End a worker process; its nanny starts a fresh one."""
        if addr in self.doomed:
            return
        self.doomed.add(addr)
        self.ended += 1
        try:
            # The worker dies mid-answer: its own error is expected and ignored.
            self.client.run(_end_worker_process, workers=[addr], wait=False, on_error="ignore")
        except OSError as exc:  # the scheduler itself is unreachable: the run notices on its next look
            logging.getLogger(__name__).warning("could not end worker %s: %s", addr, exc)

    def forget(self, key: str) -> None:
        r = self.running.pop(key)
        self.per_worker.get(r.worker, set()).discard(key)


async def _end_worker_process() -> None:
    """Run on a worker's event loop (a coroutine, so ``client.run`` need not wait for an answer)."""
    os._exit(1)


#: The -W option that silences the resource tracker's at-exit "leaked ..." warnings.
_TRACKER_QUIET = "ignore:resource_tracker:UserWarning"


def _local_cluster(n: int):
    from distributed import LocalCluster  # Dask: optional (see the module docstring)

    env = {}
    # llvmpipe (OSMesa) starts one render thread per core in every worker: share
    # the cores out instead (one each by default; all of them for --workers 1).
    if "LP_NUM_THREADS" not in os.environ:
        env["LP_NUM_THREADS"] = str(max(1, default_workers() // n))
    # Worker processes inherit an ignored SIGINT (Python then installs no handler),
    # so Ctrl-C in a terminal interrupts this process only.
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    # multiprocessing's resource tracker (a child process the cluster's start makes) takes
    # this interpreter's -W options. After a kill -9 of this process it cleans up the
    # cluster's semaphores and would warn that it did ("leaked semaphore objects"): noise
    # about nothing wrong, on the user's terminal, after the run. Only while it starts.
    quiet = _TRACKER_QUIET not in sys.warnoptions
    if quiet:
        sys.warnoptions.append(_TRACKER_QUIET)
    try:
        # ":0", not None: None still binds 8787 and warns when another cluster holds it
        # (a second stderr line, and a flaky Ctrl-C test). Dask's logs stay quiet: what
        # goes wrong with a clip is its record; a stop must not end in workers' errors
        # about a scheduler that has gone.
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                            memory_limit=0, silence_logs=logging.CRITICAL, env=env)
    finally:
        signal.signal(signal.SIGINT, old)
        if quiet:
            sys.warnoptions.remove(_TRACKER_QUIET)


def _connect(scheduler: str):
    from distributed import Client  # Dask: optional (see the module docstring)

    _probe(scheduler)
    try:
        client = Client(scheduler, timeout=10, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {scheduler} ({' '.join(str(exc).split())}); "
                         f"start one with `dask scheduler`, or leave the scheduler out", option="scheduler") from None
    try:
        client.wait_for_workers(1, timeout=60)
    except (OSError, TimeoutError):
        client.close()
        raise UsageError(f"the Dask scheduler at {scheduler} has no workers; "
                         f"start some with `dask worker {scheduler}`") from None
    return client


def _probe(address: str) -> None:
    """Refused connections fail now, not after Dask's 10 s of retries."""
    scheme, _, rest = address.rpartition("://")
    if scheme not in ("", "tcp"):
        return  # tls://, ucx://, ...: let Dask handle them
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"scheduler {address}: expected tcp://HOST:PORT", option="scheduler")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
    except OSError as exc:
        raise UsageError(f"cannot reach the Dask scheduler at {address} ({exc.strerror or exc}); "
                         f"start one with `dask scheduler`, or leave the scheduler out", option="scheduler") from None


def _quiet_dask_logs() -> None:
    """After Ctrl-C, closing a busy cluster makes Dask log errors nobody needs."""
    for name in ("distributed", "distributed.nanny", "distributed.worker", "distributed.scheduler",
                 "distributed.core", "distributed.client", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
