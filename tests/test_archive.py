"""The archive runner: discovery, hashing, resume, failures, index page, Dask engines.

Real data (a few short CMU clips, copied into a temporary tree with some broken
files), real OSMesa for the main end-to-end and the cluster test (``thumbnail``
scene to keep them short), real ``dask scheduler`` / ``dask worker`` processes,
real headless Chromium for the index page.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import pytest

from _stopping import stop_midway
from _dask_util import stop_process_groups, wait_for_scheduler_file
from conftest import cli_env, run_cli
from kaihara_kf import archive
from kaihara_kf.cli import main

REPO = Path(__file__).resolve().parent.parent
PY = sys.executable
# The three shortest CMU trials here (141-173 frames): enough to render, quick to do.
GOOD = {"09": ["09_06"], "16": ["16_35"], "02": ["02_03"]}


def _good_tree(root: Path, cmu: Path) -> list[str]:
    """CMU's own layout, subjects/SS/SS_TT.amc with SS.asf; returns the sources."""
    sources = []
    for subject, trials in GOOD.items():
        d = root / "subjects" / subject
        d.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(cmu / f"{subject}.asf", d / f"{subject}.asf")
        for t in trials:
            shutil.copyfile(cmu / f"{t}.amc", d / f"{t}.amc")
            sources.append(f"subjects/{subject}/{t}.amc")
    return sources


def _bad_tree(root: Path, cmu: Path) -> dict[str, str]:
    """Malformed clips and the message pattern each must fail with."""
    d = root / "broken"
    d.mkdir(parents=True)
    shutil.copyfile(cmu / "02.asf", d / "02.asf")
    lines = (cmu / "02_03.amc").read_bytes().split(b"\n")
    for i, line in enumerate(lines):  # drop one value of a mid-file lfemur line
        if line.startswith(b"lfemur ") and i > 200:
            eol = b"\r" if line.endswith(b"\r") else b""
            lines[i] = b" ".join(line.rstrip(b"\r").split(b" ")[:-1]) + eol
            break
    (d / "02_97.amc").write_bytes(b"\n".join(lines))
    (d / "02_98.amc").write_bytes((cmu / "02_03.amc").read_bytes()[:50000])  # cut mid-line
    (d / "noskel").mkdir()
    shutil.copyfile(cmu / "09_06.amc", d / "noskel" / "77_01.amc")  # no .asf in its folder
    (d / "junk.bvh").write_text("this is not a bvh\n")
    return {
        "broken/02_97.amc": r"^02_97\.amc:\d+: .*lfemur",
        "broken/02_98.amc": r"^02_98\.amc:\d+: ",
        "broken/noskel/77_01.amc": r"^77_01\.amc: no skeleton: tried 77_01\.asf, 77\.asf",
        "broken/junk.bvh": r"^junk\.bvh:1: ",
    }


def _manifest(out: Path) -> dict[str, dict]:
    recs = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    return {r["source"]: r for r in recs}


def _cli(*args, timeout=300):
    return run_cli("archive", *args, timeout=timeout)


def _check_image(path: Path):
    from PIL import Image

    with Image.open(path) as im:
        im.verify()  # raises on a truncated or corrupt file
    with Image.open(path) as im:
        im.load()
        return im.size


def _outputs_complete(out: Path, rec: dict) -> None:
    outs = rec["outputs"]
    assert set(outs) >= {"sheet", "json", "thumb"}
    w, h = _check_image(out / outs["sheet"])
    assert w > 0 and h > 0
    _check_image(out / outs["thumb"])
    side = json.loads((out / outs["json"]).read_text())
    assert side["keyframes"] == rec["keyframes"] and rec["keyframes"]
    assert side["source"] == rec["source"]
    assert side["frames"] == rec["frames"]


# --- fast: discovery, hashing, index, progress, arguments ----------------------

def test_discover_mirrors_tree_and_resolves_skeletons(tmp_path, cmu_dir):
    src = tmp_path / "src"
    good = _good_tree(src, cmu_dir)
    bad = _bad_tree(src, cmu_dir)
    (src / "subjects" / "09" / ".hidden.amc").write_text("x")
    out = src / "out"  # OUT inside SRC must not be walked
    out.mkdir()
    shutil.copyfile(cmu_dir / "09_06.amc", out / "09_06.amc")
    disc = archive.discover(src, exclude=out)
    found = {c.source: c for c in disc.clips}
    assert set(found) == set(good) | set(bad)
    # What was left out is said, not dropped silently.
    assert any("OUT lies inside SRC" in n and n.startswith("out/") for n in disc.notes), disc.notes
    assert any("starting with '.'" in n and "subjects/09/.hidden.amc" in n for n in disc.notes), disc.notes
    c = found["subjects/09/09_06.amc"]
    assert c.skeleton == (src / "subjects/09/09.asf").resolve() and c.skeleton_error is None
    assert c.stem == "subjects/09/09_06"
    assert found["broken/junk.bvh"].skeleton is None and found["broken/junk.bvh"].skeleton_error is None
    assert found["broken/noskel/77_01.amc"].skeleton is None
    assert "77.asf" in found["broken/noskel/77_01.amc"].skeleton_error


def test_same_stem_in_one_folder_keeps_suffix(tmp_path, cmu_dir):
    shutil.copyfile(cmu_dir / "09_06.amc", tmp_path / "09_06.amc")
    shutil.copyfile(cmu_dir / "09.asf", tmp_path / "09.asf")
    (tmp_path / "09_06.bvh").write_text("x")
    stems = {c.source: c.stem for c in archive.discover(tmp_path).clips}
    assert stems == {"09_06.amc": "09_06.amc", "09_06.bvh": "09_06.bvh"}


def test_hash_covers_motion_skeleton_options_and_version(monkeypatch):
    from kaihara_kf.render.scenes import load_scene

    opts = archive.options_key(load_scene("thumbnail"), None)
    h = archive.clip_hash(b"motion", b"skel", opts)
    assert h == archive.clip_hash(b"motion", b"skel", archive.options_key(load_scene("thumbnail"), None))
    assert h != archive.clip_hash(b"motion2", b"skel", opts)
    assert h != archive.clip_hash(b"motion", b"skel2", opts)
    assert h != archive.clip_hash(b"motio", b"nskel", opts)  # parts do not run together
    assert h != archive.clip_hash(b"motion", b"skel", archive.options_key(load_scene("default"), None))
    assert h != archive.clip_hash(b"motion", b"skel", archive.options_key(load_scene("thumbnail"), "egl"))
    import kaihara_kf

    monkeypatch.setattr(kaihara_kf, "__version__", "99.0")
    monkeypatch.setattr(archive.runner, "__version__", "99.0")  # as another release would have it
    assert h != archive.clip_hash(b"motion", b"skel", archive.options_key(load_scene("thumbnail"), None))


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("href", "src") and v and not v.startswith("#"):
                self.refs.append(v)


# Escaping and relative links of the gallery: tests/test_gallery.py
# (test_index_escapes_everything_and_links_are_relative, test_clip_page_escapes_and_every_link_resolves).


def test_progress_plain_lines_and_bar(tmp_path):
    import io

    s = io.StringIO()
    p = archive.Progress(3, s, interval=0.0, tty=False)
    for failed in (False, True, False):
        p.update(failed)
    lines = s.getvalue().splitlines()
    assert lines[-1].startswith("archive: 3/3 clips, 1 failed, ") and "clips/s, ETA 0s" in lines[-1]
    s = io.StringIO()
    p = archive.Progress(3, s, interval=0.0, tty=True)
    for failed in (False, True, False):
        p.update(failed)
    p.close()
    assert "3/3" in s.getvalue() and "1 failed" in s.getvalue() and "clip/s" in s.getvalue()


def test_bad_arguments_exit_2(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    src = tmp_path / "src"
    src.mkdir()
    (src / "x.bvh").write_text("x")
    cases = [
        ([str(tmp_path / "nope"), str(tmp_path / "o")], "not a folder"),
        ([str(empty), str(tmp_path / "o")], "no motion files"),
        ([str(src), str(tmp_path / "o"), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not both"),
        ([str(src), str(tmp_path / "o"), "--scene", "nosuchscene"], "no scene named"),
        ([str(src), str(tmp_path / "o"), "--workers", "0"], "at least 1"),
        ([str(src), str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:1"], "cannot reach the Dask scheduler"),
    ]
    for argv, needle in cases:
        try:
            code = main(["archive", *argv])
        except SystemExit as exc:  # argparse's own checks
            code = exc.code
        assert code == 2, argv
        err = capsys.readouterr().err
        assert needle in err, (argv, err)
        assert "Traceback" not in err


def test_worker_of_another_version_refuses_and_busy_out_is_locked(tmp_path, cmu_dir):
    task = archive.ClipJob(source="a.amc", motion_name="a.amc", skeleton_name=None, hash="h",
                           backend="fake", version="0.0.0-other")
    res = archive.render_task(task, b"", None)
    assert res.status == "failed" and res.error_kind == "version_mismatch" and res.retry
    assert "install the same version on every worker" in res.error

    src, out = tmp_path / "src", tmp_path / "out"
    _good_tree(src, cmu_dir)
    out.mkdir()
    from kaihara_kf.archive.places import LocalOut

    with LocalOut(out).lock():
        with pytest.raises(archive.UsageError, match="another archive run is writing"):
            archive.run_archive(src, out, workers=1, backend="fake", progress=False)


# --- end to end with the real renderer -------------------------------------------

@pytest.fixture(scope="module")
def e2e(tmp_path_factory, cmu_dir):
    """One real archive run (OSMesa, 2 local workers) over good and broken clips."""
    root = tmp_path_factory.mktemp("archive")
    src, out = root / "src", root / "out"
    good = _good_tree(src, cmu_dir)
    bad = _bad_tree(src, cmu_dir)
    run = _cli(src, out, "--workers", "2", "--scene", "thumbnail")
    return {"src": src, "out": out, "good": good, "bad": bad, "run": run}


def test_archive_renders_good_lists_bad_exit_3(e2e):
    run, out = e2e["run"], e2e["out"]
    assert run.returncode == 3, run.stderr
    assert run.stdout.strip().splitlines()[-1] == str(out / "index.html")
    assert "Traceback" not in run.stderr
    man = _manifest(out)
    assert set(man) == set(e2e["good"]) | set(e2e["bad"])
    for source in e2e["good"]:
        rec = man[source]
        assert rec["status"] == "ok", rec
        assert rec["error"] is None and len(rec["hash"]) == 64 and rec["seconds"] > 0
        _outputs_complete(out, rec)
    for source, pattern in e2e["bad"].items():
        rec = man[source]
        assert rec["status"] == "failed" and re.search(pattern, rec["error"]), rec
        assert "\n" not in rec["error"]
        assert f"kaihara-kf: failed: {rec['error']}" in run.stderr
    # Mirrors SRC's tree; no temporary files left.
    assert (out / "subjects/09/09_06.png").is_file()
    assert not list(out.rglob("*.part")) and not (out / archive.JOURNAL).exists()


def test_second_run_skips_everything_then_redoes_what_changed(e2e):
    src, out = e2e["src"], e2e["out"]
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.png")}
    run = _cli(src, out, "--workers", "2", "--scene", "thumbnail")
    assert run.returncode == 3, run.stderr
    assert ", 0 to render" in run.stderr
    man = _manifest(out)
    assert {man[s]["status"] for s in e2e["good"]} == {"skipped"}
    assert {man[s]["status"] for s in e2e["bad"]} == {"failed"}
    assert all(re.search(p, man[s]["error"]) for s, p in e2e["bad"].items())
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*.png")} == before

    # A changed skeleton redoes its clip only; a deleted output redoes its clip.
    asf = src / "subjects/09/09.asf"
    asf.write_bytes(asf.read_bytes() + b"\n# edited\n")
    (out / "subjects/16/16_35.json").unlink()
    run = _cli(src, out, "--workers", "1", "--scene", "thumbnail")
    assert run.returncode == 3, run.stderr
    man = _manifest(out)
    assert man["subjects/09/09_06.amc"]["status"] == "ok"
    assert man["subjects/16/16_35.amc"]["status"] == "ok"
    assert man["subjects/02/02_03.amc"]["status"] == "skipped"
    _outputs_complete(out, man["subjects/16/16_35.amc"])

    # --force redoes everything (default worker count: one per core).
    run = _cli(src, out, "--scene", "thumbnail", "--force")
    assert run.returncode == 3
    man = _manifest(out)
    assert {man[s]["status"] for s in e2e["good"]} == {"ok"}


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    if os.environ.get("CI") == "true":
        pytest.fail("headless Chromium is required in CI (apt-get install chromium)")
    pytest.skip("chromium not installed (Debian: apt-get install chromium)")


def _chromium_run(exe, tmp, *args):
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--no-first-run", "--disable-component-update", "--disable-sync", "--hide-scrollbars",
           f"--user-data-dir={tmp}", "--virtual-time-budget=5000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def test_index_page_in_headless_chromium(e2e, tmp_path):
    exe = _chromium()
    out = e2e["out"]
    index = out / "index.html"
    dom = _chromium_run(exe, tmp_path / "profile", "--dump-dom", index.as_uri())
    assert dom.returncode == 0, dom.stderr[-2000:]
    page = dom.stdout
    # The gallery builds its cards with script: the dumped DOM is what a person sees.
    assert page.count('<article class="card"') == len(e2e["good"])
    assert page.count('<article class="card failed"') == len(e2e["bad"])
    assert 'class="broken"' not in page  # set by an <img> that failed to load
    assert re.search(rf'id="n-failed"[^>]*>{len(e2e["bad"])}<', page)
    for source in e2e["good"]:
        assert Path(source).stem in page
    man = _manifest(out)
    for source in e2e["bad"]:
        from html import escape

        assert escape(man[source]["error"], quote=False) in page
    # Every link works from the file system.
    parser = _Links()
    parser.feed(index.read_text())
    assert parser.refs
    for ref in parser.refs:
        assert (out / unquote(ref)).is_file(), ref

    shot = tmp_path / "index.png"
    res = _chromium_run(exe, tmp_path / "profile2", "--window-size=1100,900",
                        f"--screenshot={shot}", index.as_uri())
    assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
    from PIL import Image

    with Image.open(shot) as im:
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
    assert colours is not None and len(colours) > 50  # thumbnails and text, not a blank page


def test_kill_9_midway_then_resume(tmp_path, cmu_dir):
    """kill -9 during a run: no corrupt file at a final name; the rerun does the rest."""
    src, out = tmp_path / "src", tmp_path / "out"
    sources = _good_tree(src, cmu_dir)
    for copy in ("a", "b"):  # more clips, so there is a middle to kill in
        shutil.copytree(src / "subjects", src / copy)
    total = 3 * len(sources)
    journal = out / archive.JOURNAL
    proc = subprocess.Popen([PY, "-m", "kaihara_kf", "archive", str(src), str(out), "--workers", "1",
                             "--scene", "thumbnail"], env=cli_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    stop_midway(proc, out, total, lambda: os.kill(proc.pid, signal.SIGKILL), lines=2)
    proc.wait(timeout=30)
    proc.stdout.close()
    proc.stderr.close()
    journaled = [json.loads(x) for x in journal.read_text().splitlines() if x.strip()]
    assert 2 <= len(journaled) < total
    assert not (out / "manifest.jsonl").exists()
    # Whatever exists under a final name is complete.
    for image in [*out.rglob("*.png"), *out.rglob("*.jpg")]:
        _check_image(image)
    for js in out.rglob("*.json"):
        json.loads(js.read_text())
    # The killed run's worker processes go away by themselves.
    pids = {int(r["worker"].rsplit(":", 1)[1]) for r in journaled}
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.2)
    assert not any(_alive(p) for p in pids)

    run = _cli(src, out, "--workers", "2", "--scene", "thumbnail")
    assert run.returncode == 0, run.stderr
    man = _manifest(out)
    assert len(man) == total
    done_before = {r["source"] for r in journaled}
    for source, rec in man.items():
        assert rec["status"] == ("skipped" if source in done_before else "ok"), rec
        _outputs_complete(out, rec)
    assert not list(out.rglob("*.part")) and not journal.exists()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


# --- a worker dying on one clip ---------------------------------------------------

def crashing_work(job, motion, skeleton, scene):
    """Kills its worker process on clips named crash*; renders the rest (fake renderer)."""
    if job.motion_name.startswith("crash"):
        os._exit(1)
    from kaihara_kf.archive.task import summarise_bytes

    return summarise_bytes(job, motion, skeleton, scene)


def test_worker_death_fails_that_clip_only(tmp_path, cmu_dir):
    src, out = tmp_path / "src", tmp_path / "out"
    sources = _good_tree(src, cmu_dir)
    d = src / "subjects" / "09"
    shutil.copyfile(cmu_dir / "135_06.amc", d / "crash_09.amc")  # the largest: sent first
    shutil.copyfile(d / "09.asf", d / "crash.asf")
    res = archive.run_archive(src, out, workers=2, scene="thumbnail", backend="fake",
                              work=crashing_work, progress=False)
    assert res.exit_code == 3
    man = _manifest(out)
    crash = man["subjects/09/crash_09.amc"]
    assert crash["status"] == "failed" and crash["error_kind"] == "crash"
    assert "worker process died" in crash["error"]
    for s in sources:
        assert man[s]["status"] == "ok", man[s]
        _outputs_complete(out, man[s])
    # A crash is not a verdict on the file: the next run tries it again.
    res = archive.run_archive(src, out, workers=1, scene="thumbnail", backend="fake",
                              work=crashing_work, progress=False)
    assert res.rendered == 1 and res.exit_code == 3


# --- an existing Dask cluster: real scheduler and worker processes ---------------

@pytest.fixture
def dask_cluster(tmp_path):
    dask = Path(PY).with_name("dask")
    if not dask.exists():
        pytest.skip("the dask command is not installed (pip install 'kaihara_kf[archive]')")
    sched_file = tmp_path / "scheduler.json"
    procs = []
    logs = []

    def start(*args):
        log = open(tmp_path / f"dask-{len(procs)}.log", "w")
        logs.append(log)
        procs.append(subprocess.Popen([str(dask), *args], cwd=tmp_path, env=cli_env(),
                                      stdout=log, stderr=subprocess.STDOUT, start_new_session=True))

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(sched_file))
        wait_for_scheduler_file(sched_file)
        for _ in range(2):
            start("worker", "--scheduler-file", str(sched_file), "--nthreads", "1", "--nworkers", "1",
                  "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", "0")
        address = json.loads(sched_file.read_text())["address"]
        from distributed import Client

        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=90)
            worker_pids = set(c.run(os.getpid).values())
        yield address, worker_pids
    finally:
        stop_process_groups(procs, logs)


def test_archive_on_existing_dask_cluster(tmp_path, cmu_dir, dask_cluster):
    address, worker_pids = dask_cluster
    src, out = tmp_path / "src", tmp_path / "out"
    good = _good_tree(src, cmu_dir)
    d = src / "broken"
    d.mkdir()
    (d / "junk.bvh").write_text("this is not a bvh\n")
    run = _cli(src, out, "--scheduler", address, "--scene", "thumbnail")
    assert run.returncode == 3, run.stderr
    man = _manifest(out)
    for s in good:
        assert man[s]["status"] == "ok", man[s]
        _outputs_complete(out, man[s])
    assert man["broken/junk.bvh"]["status"] == "failed"
    assert man["broken/junk.bvh"]["error"].startswith("junk.bvh:1: ")
    used = {int(r["worker"].rsplit(":", 1)[1]) for r in man.values() if r["worker"]}
    assert used <= worker_pids and len(used) == 2  # both external workers did work
    # Same cluster again: nothing to do, the cluster is not even asked.
    run = _cli(src, out, "--scheduler", address, "--scene", "thumbnail")
    assert run.returncode == 3 and ", 0 to render" in run.stderr


@pytest.mark.wheel
def test_importing_the_archive_package_loads_no_heavy_module():
    code = ("import sys, json, kaihara_kf.archive, kaihara_kf.archive.engine, kaihara_kf.archive.task; "
            "print(json.dumps([m for m in ('dask', 'distributed', 'PIL', 'OpenGL', 'pyrender', 'tomllib') "
            "if m in sys.modules]))")
    out = subprocess.run([PY, "-c", code], env=cli_env(), capture_output=True, text=True, check=True).stdout
    assert json.loads(out) == []


@pytest.mark.wheel
def test_archive_of_the_bundled_sample_needs_no_shared_data(tmp_path, assets_dir):
    """Runs without ../shared: the sample in assets/, a real local cluster, the fake renderer."""
    out = tmp_path / "out"
    res = archive.run_archive(assets_dir, out, workers=1, scene="thumbnail", backend="fake", progress=False)
    assert res.exit_code == 0 and res.count("ok") == 3
    man = _manifest(out)
    assert sorted(man) == ["sample_01.amc", "sample_02.amc", "sample_03.amc"]
    assert {r["skeleton"] for r in man.values()} == {"sample.asf"}  # the folder's only .asf
    for rec in man.values():
        assert rec["keyframes"] and (out / rec["outputs"]["json"]).is_file()
    assert res.index == out / "index.html" and res.index.is_file()


def test_gallery_extras_are_written_with_the_clip(tmp_path, cmu_dir, monkeypatch):
    """kaihara_kf.render.preview's per-clip extras join the clip's file group."""
    import types

    from kaihara_kf.archive import runner
    from kaihara_kf.render.scenes import load_scene

    from kaihara_kf.render.preview import ClipExtras

    fake = types.ModuleType("kaihara_kf.render.preview")
    fake.EXTRA_OUTPUTS = {"card.png": "card", "preview.webp": "preview"}
    fake.clip_extras = lambda analysis, *, renderer, scene: ClipExtras(
        files={"card.png": b"card %d" % analysis.clip.n_frames, "preview.webp": b"webp"}, card_frames=(3, 1, 2))
    monkeypatch.setitem(sys.modules, "kaihara_kf.render.preview", fake)
    import kaihara_kf
    import kaihara_kf.render

    # "from ..render import preview" reads the package attribute once the module was imported.
    monkeypatch.setattr(kaihara_kf.render, "preview", fake, raising=False)

    src, out = tmp_path / "src", tmp_path / "out"
    _good_tree(src, cmu_dir)
    clip = next(c for c in archive.discover(src).clips if c.source == "subjects/09/09_06.amc")
    motion, skel = clip.motion.read_bytes(), clip.skeleton.read_bytes()
    job = archive.ClipJob(source=clip.source, motion_name=clip.motion_name, skeleton_name=clip.skeleton.name,
                          hash="h", backend="fake", version=kaihara_kf.__version__)
    res = archive.render_task(job, motion, skel, load_scene("thumbnail"))
    assert res.status == "ok", res.error
    assert [(s, k) for s, k, _ in res.extras] == [("card.png", "card"), ("preview.webp", "preview")]
    run = runner._Run.checked(src, out, workers=None, scheduler=None, backend="fake", timeout_s=600.0,
                              max_bytes=None, max_frames=None, work=None)
    rec = runner._store(clip, res, run)
    assert rec.outputs["card"] == "subjects/09/09_06.card.png" and rec.outputs["preview"].endswith(".preview.webp")
    assert (out / rec.outputs["card"]).read_bytes() == b"card %d" % rec.frames
    assert json.loads((out / rec.outputs["json"]).read_text())["card"] == {"frames": [3, 1, 2]}  # as given
    assert (out / rec.outputs["json"]).is_file() and not list(out.rglob("*.part"))


def kaihara_kf_assets():
    from kaihara_kf.resources import assets_dir

    return assets_dir()


def test_demo_runs_in_process_without_dask(tmp_path):
    """`pip install kaihara_kf[render]` has no Dask: demo (the archive over the sample) still works."""
    code = (
        "import builtins, sys\n"
        "real = builtins.__import__\n"
        "def no_dask(name, *a, **k):\n"
        "    if name.split('.')[0] in ('dask', 'distributed'):\n"
        "        raise ImportError('no module named ' + name)\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = no_dask\n"
        "from kaihara_kf.cli import main\n"
        f"sys.exit(main(['demo', '-o', {str(tmp_path / 'demo')!r}]))\n"
    )
    proc = subprocess.run([PY, "-c", code], env=cli_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    man = _manifest(tmp_path / "demo")
    assert len(man) == 3 and all(r["status"] == "ok" for r in man.values())
    assert all((tmp_path / "demo" / r["outputs"]["card"]).is_file() for r in man.values())
    src = tmp_path / "src"
    shutil.copytree(Path(kaihara_kf_assets()), src)
    remote = code.replace(f"['demo', '-o', {str(tmp_path / 'demo')!r}]",
                          f"['archive', {str(src)!r}, {str(tmp_path / 'out')!r}, '--scheduler', 'tcp://127.0.0.1:9']")
    blocked = subprocess.run([PY, "-c", remote], env=cli_env(), capture_output=True, text=True, timeout=60)
    assert blocked.returncode == 2 and "Dask is not installed" in blocked.stderr, blocked.stderr
    assert blocked.stderr.rstrip().endswith("leave the scheduler out (--scheduler)"), blocked.stderr


def test_content_tags_in_sidecar_manifest_and_search(tmp_path, cmu_dir):
    """Every clip's tags and descriptor reach its sidecar, its manifest record and the search index;
    an archive made before tags existed gets them on the next run without re-rendering."""
    from kaihara_kf.content import describe, is_current
    from kaihara_kf.content.search import INDEX_FILE
    from kaihara_kf.pipeline import analyze_file

    src, out = tmp_path / "src", tmp_path / "out"
    sources = _good_tree(src, cmu_dir)  # the runs 09_06, 16_35 and 02_03
    run = _cli(src, out, "--workers", "1", "--scene", "thumbnail")
    assert run.returncode == 0, run.stderr
    man = _manifest(out)
    for source in sources:
        rec = man[source]
        side = json.loads((out / rec["outputs"]["json"]).read_text())
        assert side["content"] == rec["content"] and is_current(rec["content"])
        local = describe(analyze_file(src / source))
        assert rec["content"]["tags"] == list(local.tags.names) and "flight" in local.tags.names
    assert (out / INDEX_FILE).is_file()
    found = run_cli("search", out, "--like", "09_06", "--tag", "flight", "--json")
    assert found.returncode == 0, found.stderr
    hits = json.loads(found.stdout)["results"]
    assert {h["source"] for h in hits} == set(sources) - {"subjects/09/09_06.amc"}

    # What an archive of the previous version holds: no content anywhere, no search index.
    for rec in man.values():
        rec.pop("content")
        side_path = out / rec["outputs"]["json"]
        side = json.loads(side_path.read_text())
        del side["content"]
        side_path.write_text(json.dumps(side, indent=2) + "\n")
    (out / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in man.values()))
    (out / INDEX_FILE).unlink()
    images = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.suffix in (".png", ".jpg", ".webp")}
    assert images
    run = _cli(src, out, "--workers", "1", "--scene", "thumbnail")
    assert run.returncode == 0, run.stderr
    assert ", 0 to render, 3 up to date but for their content tags" in run.stderr
    assert {p: p.stat().st_mtime_ns for p in images} == images  # not one image re-rendered
    again = _manifest(out)
    for source in sources:
        rec = again[source]
        assert rec["status"] == "skipped" and rec["hash"] == man[source]["hash"]
        side = json.loads((out / rec["outputs"]["json"]).read_text())
        assert side["content"] == rec["content"] and "flight" in rec["content"]["tags"]
        assert side["keyframes"] == man[source]["keyframes"]  # the rest of the sidecar as it was
    assert (out / INDEX_FILE).is_file() and '"t":' in (out / "index.html").read_text()
    # and a third run has nothing left to do
    run = _cli(src, out, "--workers", "1", "--scene", "thumbnail")
    assert run.returncode == 0 and ", 0 to render" in run.stderr and "content tags" not in run.stderr
