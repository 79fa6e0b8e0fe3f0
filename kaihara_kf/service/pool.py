"""A fixed pool of spawned render worker processes, one job at a time each.

Each worker keeps its own cached OSMesa renderer
(:func:`kaihara_kf.render.backend.get_renderer`). A job past its deadline, or a worker that
dies (segfault in GL, ``os._exit``), costs only that request: the worker is killed and
replaced, other requests carry on.
"""

from __future__ import annotations

import asyncio

from .worker import Job, Result, worker_main

__all__ = ["WorkerPool", "JobTimeout", "WorkerCrashed", "PoolBusy"]


class JobTimeout(Exception):
    """The job ran past its deadline; its worker was killed."""


class WorkerCrashed(Exception):
    """The worker process died during the job."""


class PoolBusy(Exception):
    """No worker free and the queue full, or none free before the deadline."""


class _Worker:
    def __init__(self, ctx, warm: bool):
        parent, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=worker_main, args=(child, warm), daemon=True,
                                name="kaihara-kf-render")
        self.proc.start()
        child.close()  # so a dead worker reads as EOF here
        self.conn = parent

    def kill(self) -> None:
        try:
            self.proc.kill()
        except Exception:
            pass
        self.proc.join(timeout=10)
        self.conn.close()


class WorkerPool:
    """Fixed number of worker processes; one job at a time each; dead ones replaced."""

    def __init__(self, size: int, *, max_queue: int, warm: bool = True):
        import multiprocessing

        # spawn, not fork: the server process has threads and an event loop, and GL
        # state must never be inherited.
        self._ctx = multiprocessing.get_context("spawn")
        self.size, self.max_queue, self._warm = size, max_queue, warm
        self._idle: asyncio.Queue[_Worker] = asyncio.Queue()  # made anew by start(), in the serving loop
        self._all: set[_Worker] = set()
        self.busy = self.waiting = self.restarts = self.done = 0
        self.last_error: str | None = None

    async def start(self) -> None:
        self._idle = asyncio.Queue()
        for _ in range(self.size):
            self._spawn()

    def _spawn(self) -> None:
        try:
            worker = _Worker(self._ctx, self._warm)
        except Exception as exc:  # fork/exec failure: report via /healthz, retry on next use
            self.last_error = f"cannot start a worker process: {type(exc).__name__}: {exc}"
            return
        self._all.add(worker)
        self._idle.put_nowait(worker)

    async def _retire(self, worker: _Worker) -> None:
        self._all.discard(worker)
        await asyncio.to_thread(worker.kill)
        self.restarts += 1
        self._spawn()

    def alive(self) -> int:
        return sum(1 for w in self._all if w.proc.is_alive())

    async def run(self, job: Job, deadline: float) -> Result:
        loop = asyncio.get_running_loop()
        if len(self._all) < self.size:
            self._spawn()  # an earlier spawn failed; try again
        # Waiters beyond the idle workers are the queue. (Not "no idle worker and
        # waiting >= max_queue": a burst arriving while workers are idle would all pass
        # that test before any of them has taken a worker.)
        if self.waiting - self._idle.qsize() >= self.max_queue:
            raise PoolBusy(f"{max(0, self.waiting - self._idle.qsize())} requests already wait for a worker")
        self.waiting += 1
        try:
            while True:
                if self.waiting == 1 and not self._idle.empty():
                    # Nobody ahead and a worker idle: take it now. Through wait_for (a task, two
                    # turns of the loop) this request would count as waiting *and* hold the
                    # worker for a moment, and a burst arriving then got 503 with a queue place free.
                    worker = self._idle.get_nowait()
                else:
                    worker = await asyncio.wait_for(self._idle.get(), max(0.0, deadline - loop.time()))
                if worker.proc.is_alive():
                    break
                await self._retire(worker)  # died while idle (killed from outside): replace it
        except (TimeoutError, asyncio.TimeoutError):
            raise PoolBusy("no worker became free within the time limit") from None
        finally:
            self.waiting -= 1
        self.busy += 1
        healthy = False
        try:
            readable = loop.create_future()
            fd = worker.conn.fileno()

            def _ready():
                if not readable.done():
                    readable.set_result(None)

            try:
                worker.conn.send(job)
            except OSError as exc:
                raise WorkerCrashed("the worker process had stopped") from exc
            loop.add_reader(fd, _ready)
            try:
                await asyncio.wait_for(readable, max(0.0, deadline - loop.time()))
            except (TimeoutError, asyncio.TimeoutError):
                raise JobTimeout() from None
            finally:
                loop.remove_reader(fd)
            try:
                result = worker.conn.recv()
            except (EOFError, OSError) as exc:
                await asyncio.to_thread(worker.proc.join, 5)
                code = worker.proc.exitcode
                how = f"signal {-code}" if code is not None and code < 0 else f"exit status {code}"
                raise WorkerCrashed(f"the worker process stopped ({how})") from exc
            healthy = True
            self.done += 1
            return result
        finally:
            self.busy -= 1
            if healthy:
                self._idle.put_nowait(worker)
            else:  # timed out, crashed, or the request was cancelled mid-job
                await self._retire(worker)

    async def close(self) -> None:
        workers, self._all = list(self._all), set()

        def _stop():
            for w in workers:
                try:
                    w.conn.send(None)
                except Exception:
                    pass
            for w in workers:
                w.proc.join(timeout=2)
                if w.proc.is_alive():
                    w.kill()
                else:
                    w.conn.close()

        await asyncio.to_thread(_stop)
