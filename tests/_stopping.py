"""Stopping an archive run midway, for certain.

A run of a few small clips takes seconds; a test process starved by a loaded machine
could see the journal's first line only after the run had done everything, then
"interrupt" a finished run (exit 0 instead of 130). Here the run's worker processes
are frozen (SIGSTOP) as soon as the journal shows a clip done and one to go, so the
run cannot finish before it is signalled; they are let go (SIGCONT) right after, to
see the stop and clean up as they would.
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import psutil

from kaihara_kf import archive


def journal_lines(out: Path) -> int:
    journal = out / archive.JOURNAL
    try:
        return journal.read_text().count("\n")
    except FileNotFoundError:
        return 0


def stop_midway(proc: subprocess.Popen, out: Path, total: int, send, *, lines: int = 1) -> int:
    """When ``lines`` clips (and not all ``total``) are journaled, ``send()`` the stop; returns how many were.

    ``send`` signals the runner or its group (SIGINT, SIGTERM, SIGKILL). The runner's SIGINT
    state just before (:data:`SIGINT_STATE`) goes into a failing test's message.
    """
    deadline = time.monotonic() + 240
    runner = psutil.Process(proc.pid)
    while time.monotonic() < deadline and proc.poll() is None:
        if journal_lines(out) >= lines:
            workers = runner.children(recursive=True)
            for w in workers:
                _signal(w, signal.SIGSTOP)
            time.sleep(0.5)  # a result already on its way is journaled: what is left cannot finish
            done = journal_lines(out)
            assert done < total, f"all {total} clips were done before the run could be stopped"
            assert proc.poll() is None, "the run ended before it could be stopped"
            SIGINT_STATE.clear()
            SIGINT_STATE.update(_sigint_state(proc.pid))
            try:
                send()
            finally:
                for w in workers:
                    _signal(w, signal.SIGCONT)
            return done
        time.sleep(0.02)
    raise AssertionError(f"the run ended (or hung) before it could be stopped: {proc.poll()}")


#: The runner's main thread as ``/proc`` showed it when the stop was sent: is SIGINT
#: blocked, ignored, caught.
SIGINT_STATE: dict = {}


def _sigint_state(pid: int) -> dict:
    bit = 1 << (signal.SIGINT - 1)
    try:
        with open(f"/proc/{pid}/status") as fh:
            return {k: bool(int(v, 16) & bit) for k, _, v in (line.partition(":") for line in fh)
                    if k in ("SigBlk", "SigIgn", "SigCgt")}
    except OSError:
        return {}


def _signal(p: psutil.Process, signum: int) -> None:
    try:
        p.send_signal(signum)
    except psutil.NoSuchProcess:  # it ended by itself meanwhile
        pass
