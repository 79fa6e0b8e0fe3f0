"""The archive under hostile trees and faults (issue 12): nothing read from outside SRC,
no hang, one bad clip fails alone, no user file deleted, no torn output pair, Ctrl-C quiet.

Real CMU clips, real Dask LocalCluster (one single-threaded worker unless a test
needs two), the ``fake`` renderer where the picture does not matter, the real
CLI in a subprocess where the terminal's view matters (stderr, exit status).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _stopping import SIGINT_STATE, journal_lines, stop_midway
from conftest import cli_env
from kaihara_kf import archive
from kaihara_kf.archive import outputs

REPO = Path(__file__).resolve().parent.parent
PY = sys.executable


def _env():
    return cli_env()


def _subject(root: Path, cmu: Path, subject="09", trials=("09_06",)) -> list[str]:
    d = root / subject
    d.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(cmu / f"{subject}.asf", d / f"{subject}.asf")
    for t in trials:
        shutil.copyfile(cmu / f"{t}.amc", d / f"{t}.amc")
    return [f"{subject}/{t}.amc" for t in trials]


def _manifest(out: Path) -> dict[str, dict]:
    return {r["source"]: r for r in map(json.loads, (out / "manifest.jsonl").read_text().splitlines())}


def _run(src, out, **kw):
    kw.setdefault("workers", 1)
    kw.setdefault("scene", "thumbnail")
    kw.setdefault("backend", "fake")
    kw.setdefault("progress", False)
    return archive.run_archive(src, out, **kw)


# --- 1, 2: only regular files inside SRC are read, and boundedly ----------------------

def test_links_out_of_src_fifos_and_devices_are_never_read(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    good = _subject(src, cmu_dir)
    x = src / "x"
    x.mkdir()
    os.mkfifo(x / "f.bvh")  # read first (sorted): a blocking open would hang the run
    (x / "p.bvh").symlink_to("/etc/passwd")
    (x / "z.bvh").symlink_to("/dev/zero")
    (src / "away").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "secret.bvh").write_text("HIERARCHY secret\n")
    # Links that stay inside SRC are followed: a folder link and a file link.
    (src / "again").symlink_to(src / "09", target_is_directory=True)
    proc = subprocess.run([PY, "-m", "kaihara_kf", "archive", str(src), str(out), "--workers", "1",
                           "--scene", "thumbnail"], env=_env(), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    man = _manifest(out)
    assert set(man) == set(good) | {"again/09_06.amc"}
    assert all(r["status"] == "ok" for r in man.values())
    first_line = Path("/etc/passwd").read_text().splitlines()[0]
    for text in (proc.stderr, (out / "manifest.jsonl").read_text(), (out / "index.html").read_text()):
        assert first_line not in text and "secret" not in text
    assert "x/p.bvh: a link to outside SRC: not read" in proc.stderr
    assert "x/z.bvh: a link to outside SRC: not read" in proc.stderr
    assert "away: a link to outside SRC: not read" in proc.stderr
    assert "x/f.bvh: a FIFO (named pipe), not a regular file: not read" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_reads_are_bounded_before_parsing(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    good = _subject(src, cmu_dir)  # 09_06.amc is about 0.2 MB
    (src / "big.bvh").write_bytes(b"HIERARCHY\n" + b"x" * 2_000_000)
    res = _run(src, out, max_bytes=1_000_000)
    man = _manifest(out)
    assert man[good[0]]["status"] == "ok"
    big = man["big.bvh"]
    assert big["status"] == "failed" and big["error_kind"] == "unreadable"
    assert big["error"] == "big.bvh: 1.9 MB, more than the 0.953674 MB read per file; raise the limit (--max-mb)"
    assert res.exit_code == 3


# --- 10, 11: a hanging or crashing clip fails alone ---------------------------------

def hanging_work(job, motion, skeleton, scene):
    """Never returns on clips named hang*; renders the rest (fake renderer)."""
    from kaihara_kf.archive.task import summarise_bytes

    if job.motion_name.startswith("hang"):
        while True:
            time.sleep(1)
    return summarise_bytes(job, motion, skeleton, scene)


def test_hanging_clip_times_out_alone_and_the_run_completes(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    good = _subject(src, cmu_dir, "02", ("02_03",)) + _subject(src, cmu_dir, "16", ("16_35",))
    # The largest file, so it goes first and the others need the worker that replaces it.
    shutil.copyfile(cmu_dir / "135_06.amc", src / "02" / "hang_02.amc")
    shutil.copyfile(cmu_dir / "02.asf", src / "02" / "hang.asf")
    # A limit well above what a good clip takes on a loaded machine (a fresh worker's imports included).
    res = _run(src, out, timeout_s=8, work=hanging_work)
    man = _manifest(out)
    hang = man["02/hang_02.amc"]
    assert hang["status"] == "failed" and hang["error_kind"] == "timeout" and hang["timeout_s"] == 8
    assert hang["error"] == "hang_02.amc: still running after 8 s, stopped; raise the limit (--timeout)"
    for s in good:  # the single worker was replaced and went on with the rest
        assert man[s]["status"] == "ok", man[s]
    assert (out / "index.html").is_file() and res.engine.workers_ended == 1
    # Same limit next time: it would hang again, so it is not retried.
    res = _run(src, out, timeout_s=8, work=hanging_work)
    assert res.rendered == 0 and _manifest(out)["02/hang_02.amc"]["error_kind"] == "timeout"


def crashing_work(job, motion, skeleton, scene):
    if job.motion_name.startswith("crash"):
        os._exit(1)
    from kaihara_kf.archive.task import summarise_bytes

    return summarise_bytes(job, motion, skeleton, scene)


def test_one_worker_crash_fails_only_the_culprit_every_time(tmp_path, cmu_dir):
    """One worker and the culprit sent first, so a bystander is queued behind it: Dask's own
    retries (a strike for every clip on a dying worker, two queued per worker) failed
    02_03 here on every run."""
    src, out = tmp_path / "src", tmp_path / "out"
    good = _subject(src, cmu_dir, "02", ("02_03",)) + _subject(src, cmu_dir, "16", ("16_35",))
    good += _subject(src, cmu_dir, "09", ("09_06",))
    # The largest file, so it is sent first and a bystander is queued behind it each time.
    shutil.copyfile(cmu_dir / "135_06.amc", src / "09" / "crash_09.amc")
    shutil.copyfile(cmu_dir / "09.asf", src / "09" / "crash.asf")
    res = _run(src, out, work=crashing_work)
    man = _manifest(out)
    crash = man["09/crash_09.amc"]
    assert crash["status"] == "failed" and crash["error_kind"] == "crash" and crash["retry"] is True
    assert "worker process died while rendering this clip, twice" in crash["error"]
    assert [man[s]["status"] for s in good] == ["ok"] * len(good)
    assert res.engine.workers == 1


# --- 5, 6, 13: outputs ---------------------------------------------------------------

def test_stale_part_sweep_keeps_user_files_when_src_lies_inside_out(tmp_path, cmu_dir):
    out = tmp_path / "out"
    src = out / "src"
    _subject(src, cmu_dir)
    mine = [src / "09" / ".notes.part", src / "09" / ".09_06.png.abcd1234.part", out / ".mine.part",
            out / "09" / ".other.png.abcd1234.part"]
    (out / "09").mkdir(parents=True)
    for p in mine:
        p.write_text("user data")
    leftovers = [out / "09" / ".09_06.png.k3j2h1_x.part", out / "09" / ".09_06.json.aaaaaaaa.part",
                 out / ".manifest.jsonl.zzzzzzzz.part"]
    for p in leftovers:
        p.write_text("torn")
    _run(src, out)
    assert all(p.read_text() == "user data" for p in mine)
    assert not any(p.exists() for p in leftovers)
    assert _manifest(out)["09/09_06.amc"]["status"] == "ok"


def test_sheet_and_sidecar_are_replaced_as_a_pair(tmp_path, monkeypatch):
    out = tmp_path
    outs = outputs.clip_outputs("a/b", has_thumb=True)
    old = {outs["thumb"]: b"old-thumb", outs["sheet"]: b"old-png", outs["json"]: b"old-json"}
    outputs.write_clip_files(out, old, sidecar=outs["json"])
    new = {outs["thumb"]: b"new-thumb", outs["sheet"]: b"new-png", outs["json"]: b"new-json"}
    real_replace = os.replace

    for dies_at in range(4):  # killed before the 1st, 2nd, 3rd rename, and not at all
        outputs.write_clip_files(out, old, sidecar=outs["json"])
        calls = []

        def replace(a, b):
            if len(calls) == dies_at:
                raise KeyboardInterrupt  # as a signal would, between two renames
            calls.append(b)
            real_replace(a, b)

        monkeypatch.setattr(outputs.os, "replace", replace)
        try:
            outputs.write_clip_files(out, new, sidecar=outs["json"])
        except KeyboardInterrupt:
            assert dies_at < 3
        monkeypatch.setattr(outputs.os, "replace", real_replace)
        sheet, side = out / outs["sheet"], out / outs["json"]
        # Never a new sheet beside an old sidecar: a sidecar present matches its sheet.
        if side.exists():
            assert (sheet.read_bytes(), side.read_bytes()) in ((b"old-png", b"old-json"), (b"new-png", b"new-json"))
        assert not side.exists() or dies_at == 3
        assert not list(out.rglob("*.part")), dies_at  # no temporary file left


def test_unwritable_output_fails_that_clip_and_names_the_path(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    good = _subject(src, cmu_dir, "02", ("02_03",))
    _subject(src, cmu_dir, "09", ("09_06",))
    out.mkdir()
    (out / "09").write_text("a file where the clip's folder goes")
    res = _run(src, out)
    man = _manifest(out)
    bad = man["09/09_06.amc"]
    assert bad["status"] == "failed" and bad["error_kind"] == "unwritable_output"
    assert bad["error"].startswith(f"09_06.amc: cannot write {out / '09' / '09_06.png'}: ")
    assert man[good[0]]["status"] == "ok" and res.exit_code == 3
    (out / "09").unlink()  # fixed: the next run does it
    res = _run(src, out)
    assert res.rendered == 1 and _manifest(out)["09/09_06.amc"]["status"] == "ok"


def slow_work(job, motion, skeleton, scene):
    """Renders every clip; all but the first subject's take 1.5 s more (a run to stop midway)."""
    from kaihara_kf.archive.task import summarise_bytes

    if not job.source.startswith("a/"):
        time.sleep(1.5)
    return summarise_bytes(job, motion, skeleton, scene)


def test_a_stop_whose_interrupt_was_swallowed_still_stops_the_run(tmp_path, cmu_dir):
    """A signal's KeyboardInterrupt can land inside library code that swallows it; the stop
    request it set (errors.STOP_REQUESTED) is seen by the schedule's loop all the same."""
    import threading

    from kaihara_kf.errors import STOP_REQUESTED

    src, out = tmp_path / "src", tmp_path / "out"
    for copy in "abcd":
        _subject(src / copy, cmu_dir, "02", ("02_03",))

    def request_stop():  # as the CLI's handler does, minus the interrupt
        deadline = time.monotonic() + 240
        while journal_lines(out) < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        STOP_REQUESTED.set()

    stopper = threading.Thread(target=request_stop, daemon=True)
    stopper.start()
    try:
        with pytest.raises(archive.ArchiveInterrupted, match=r"after [1-3] of 4 clips"):
            _run(src, out, work=slow_work)
    finally:
        stopper.join(timeout=60)
        STOP_REQUESTED.clear()
    assert not (out / "manifest.jsonl").exists() and (out / archive.JOURNAL).exists()


# --- 16: Ctrl-C ------------------------------------------------------------------------

def test_ctrl_c_prints_one_line_and_exits_130(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    for copy in "abcd":
        _subject(src / copy, cmu_dir, "02", ("02_03",))
    # Its own session, so the interrupt goes to its whole process group as a terminal's would.
    proc = subprocess.Popen([PY, "-m", "kaihara_kf", "archive", str(src), str(out), "--workers", "2",
                             "--scene", "thumbnail"], env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    stop_midway(proc, out, 4, lambda: os.killpg(proc.pid, signal.SIGINT))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (err, f"the runner's SIGINT when it was sent: {SIGINT_STATE}")
    assert "Traceback" not in err and "Error" not in err, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("archive: ")]
    assert len(lines) == 1 and lines[0].startswith("kaihara-kf: interrupted after "), err
    assert lines[0].endswith("run the same command again to finish the rest")
