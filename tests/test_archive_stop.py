"""Stopping an archive run (issue 28): SIGTERM is Ctrl-C (one line, exit 143), no warning noise
after any stop — kill -9 of the runner included —, and OUT's own files that cannot be written
are output errors (exit 2 naming the path), never an internal error.

Real CMU clips, the real CLI in a subprocess (what a terminal, a batch scheduler or
``timeout`` sees), a real Dask LocalCluster.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from _stopping import stop_midway
from conftest import cli_env
from kaihara_kf import archive
from kaihara_kf.cli import main
from kaihara_kf.errors import OutputError

PY = sys.executable
NOISE = ("Traceback", "Error", "error", "Warning", "warning", "leaked", "Exception")


def _tree(src: Path, cmu: Path, copies: str = "abcd") -> int:
    for copy in copies:
        d = src / copy / "02"
        d.mkdir(parents=True)
        shutil.copyfile(cmu / "02.asf", d / "02.asf")
        shutil.copyfile(cmu / "02_03.amc", d / "02_03.amc")
    return len(copies)


def _start(src: Path, out: Path, **popen) -> subprocess.Popen:
    return subprocess.Popen([PY, "-m", "kaihara_kf", "archive", str(src), str(out), "--workers", "2",
                             "--scene", "thumbnail"], env=cli_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **popen)


def _stopped_line(err: str) -> str:
    assert not any(word in err for word in NOISE), err
    lines = [ln for ln in err.splitlines() if not ln.startswith("archive: ")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("to", ["runner", "group"])
def test_sigterm_stops_like_ctrl_c_with_exit_143(tmp_path, cmu_dir, to):
    """``timeout`` and a container stop signal the runner; systemd and a batch scheduler its group."""
    src, out = tmp_path / "src", tmp_path / "out"
    total = _tree(src, cmu_dir)
    proc = _start(src, out)
    stop_midway(proc, out, total, lambda: (os.kill if to == "runner" else os.killpg)(proc.pid, signal.SIGTERM))
    _, err = proc.communicate(timeout=120)  # returns at EOF: every worker has closed stderr too
    assert proc.returncode == 143, err
    line = _stopped_line(err)
    assert line.startswith("kaihara-kf: interrupted after ") and f" of {total} clips; " in line, line
    assert line.endswith("run the same command again to finish the rest")
    assert not (out / "manifest.jsonl").exists() and (out / archive.JOURNAL).exists()


def test_sigterm_while_the_workers_start_is_just_as_quiet(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    total = _tree(src, cmu_dir)
    proc = _start(src, out)
    first = proc.stderr.readline()  # "archive: 4 clips under SRC, 4 to render": the cluster starts now
    assert first.startswith("archive: ") and "to render" in first, first
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert _stopped_line(err) == (f"kaihara-kf: interrupted after 0 of {total} clips; "
                                  f"run the same command again to finish the rest")


def test_kill_9_of_the_runner_leaves_no_warning_noise(tmp_path, cmu_dir):
    """After kill -9, the workers and multiprocessing's resource tracker clean up silently."""
    src, out = tmp_path / "src", tmp_path / "out"
    total = _tree(src, cmu_dir)
    proc = _start(src, out)
    stop_midway(proc, out, total, lambda: os.kill(proc.pid, signal.SIGKILL))
    _, err = proc.communicate(timeout=60)  # EOF once the orphans are gone
    assert proc.returncode == -signal.SIGKILL
    assert all(ln.startswith("archive: ") for ln in err.splitlines()), err
    assert not any(word in err for word in NOISE), err


# --- OUT's own files ------------------------------------------------------------------

def _limit_file_size(limit: int):
    def preexec():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_a_journal_past_the_file_size_limit_is_a_warning_not_a_crash(tmp_path, cmu_dir):
    """Writing the journal fails (EFBIG, as on a full disk); the run finishes, the manifest holds every clip."""
    src, out = tmp_path / "src", tmp_path / "out"
    total = _tree(src, cmu_dir, "ab")
    limit = 4 << 20  # every sheet, thumbnail and page fits; the journal of a "killed run" already fills it
    out.mkdir()
    (out / archive.JOURNAL).write_bytes(b"x" * limit)
    proc = subprocess.run([PY, "-m", "kaihara_kf", "archive", str(src), str(out), "--workers", "1",
                           "--scene", "thumbnail"], env=cli_env(), capture_output=True, text=True,
                          timeout=300, preexec_fn=_limit_file_size(limit))
    assert proc.returncode == 0, proc.stderr  # was 1: an OSError when the journal was closed
    warnings = [ln for ln in proc.stderr.splitlines() if "warning" in ln]
    assert warnings == [f"archive: warning: cannot write {out / archive.JOURNAL}: File too large; "
                        f"a killed run would redo these clips"], proc.stderr
    records = [json.loads(ln) for ln in (out / "manifest.jsonl").read_text().splitlines()]
    assert len(records) == total and all(r["status"] == "ok" for r in records)
    assert not (out / archive.JOURNAL).exists()  # the manifest holds what it would have


def _run(src, out):
    return archive.run_archive(src, out, workers=1, scene="thumbnail", backend="fake", progress=False)


def test_a_journal_that_cannot_be_opened_stops_the_run_naming_it(tmp_path, cmu_dir, capsys):
    src, out = tmp_path / "src", tmp_path / "out"
    _tree(src, cmu_dir, "a")
    (out / archive.JOURNAL).mkdir(parents=True)
    with pytest.raises(OutputError) as info:
        _run(src, out)
    assert info.value.path == str(out / archive.JOURNAL) and info.value.exit_code == 2
    assert main(["archive", str(src), str(out), "--workers", "1", "--scene", "thumbnail"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1] == f"kaihara-kf: error: cannot write {out / archive.JOURNAL}: Is a directory", err
    assert not list(out.rglob("*.png"))  # stopped before any clip


def test_a_manifest_that_cannot_be_written_exits_2_and_the_journal_keeps_the_work(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    total = _tree(src, cmu_dir, "ab")
    (out / "manifest.jsonl").mkdir(parents=True)
    with pytest.raises(OutputError) as info:
        _run(src, out)
    assert info.value.path == str(out / "manifest.jsonl") and info.value.exit_code == 2
    journaled = [json.loads(ln) for ln in (out / archive.JOURNAL).read_text().splitlines()]
    assert len(journaled) == total and all(r["status"] == "ok" for r in journaled)
    (out / "manifest.jsonl").rmdir()  # fixed: the next run renders nothing again
    res = _run(src, out)
    assert res.exit_code == 0 and res.rendered == 0 and res.count("skipped") == total
