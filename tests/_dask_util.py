"""Real Dask scheduler and worker processes for the cluster tests: waiting for them, stopping them."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def wait_for_scheduler_file(path: Path, timeout_s: float = 60) -> None:
    """Wait until ``dask scheduler --scheduler-file PATH`` has written its address."""
    deadline = time.monotonic() + timeout_s
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert path.exists(), "dask scheduler did not start"


def stop_process_groups(procs: list[subprocess.Popen], logs: list) -> None:
    """SIGTERM each process group (workers first), SIGKILL what is still there after 20 s, close the logs."""
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
    for log in logs:
        log.close()
