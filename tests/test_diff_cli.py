"""``kaihara-kf diff`` as a user runs it: exit statuses like diff, the files it writes, errors in one line."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from _motion_edits import add_to_channel, copy_clip, edit_amc
from conftest import run_cli


@pytest.fixture(scope="module")
def walk(cmu_dir) -> Path:
    return cmu_dir / "02_01.amc"


@pytest.fixture(scope="module")
def edited(walk, tmp_path_factory) -> Path:
    edit = add_to_channel("lfemur", 0, 20.0, range(100, 150))
    return copy_clip(walk, tmp_path_factory.mktemp("edited"), amc_text=edit_amc(walk.read_text(), edit))


def test_the_same_file_exits_0_with_one_line(walk):
    r = run_cli("diff", walk, walk)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "02_01.amc: same motion within 1.0 cm\n" and r.stderr == ""


def test_a_changed_clip_exits_1_and_writes_picture_report_and_markdown(walk, edited, tmp_path):
    out, md = tmp_path / "out", tmp_path / "comment.md"
    r = run_cli("diff", walk, edited, "-o", out, "--markdown", md, "--tolerance", "0.02")
    assert r.returncode == 1, r.stderr
    assert r.stdout.startswith("02_01.amc: changed — pose: frames ")
    assert sorted(p.name for p in out.iterdir()) == ["02_01.json", "02_01.png"]
    img = Image.open(io.BytesIO((out / "02_01.png").read_bytes()))
    assert img.format == "PNG" and img.size[0] >= 560
    report = json.loads((out / "02_01.json").read_text())
    assert report["verdict"] == "different" and report["tolerance_m"] == 0.02 and report["picture"] == "02_01.png"
    (rng,) = report["ranges"]
    assert abs(rng["start"] - 100) <= 5 and abs(rng["end"] - 149) <= 5 and rng["parts"][0]["part"] == "left leg"
    text = md.read_text()
    assert text.startswith("#### `02_01.amc`: changed") and "![what changed in 02\\_01.amc](out/02_01.png)" in text


def test_json_on_stdout(walk, edited):
    r = run_cli("diff", walk, edited, "--json")
    assert r.returncode == 1, r.stderr
    report = json.loads(r.stdout)
    assert report["exit_status"] == 1 and report["skeleton"]["matched_by"] == "names"
    assert len(report["per_frame"]["pose_m"]) == 343


def test_an_amc_against_a_bvh_of_it(cmu_dir, cmu_bvh_dir):
    r = run_cli("diff", cmu_dir / "16_15.amc", cmu_bvh_dir / "16_15.bvh", "--json")
    assert r.returncode == 1, r.stderr  # the BVH interpolates between every 4th frame (see test_diff.py)
    report = json.loads(r.stdout)
    assert report["skeleton"]["matched_by"] == "geometry" and report["skeleton"]["removed"] == []
    assert max(report["per_frame"]["pose_m"][::4]) < 1e-4


@pytest.mark.parametrize("args, words", [
    (["nope.amc", "nope.bvh"], "nope.amc: no such file"),
    (["one.amc"], "give OLD and NEW (two motion files), or a base to compare with; got 1 path(s) (--base)"),
    (["--tolerance", "0", "A", "B"], "--tolerance: must be from 1e-06 to 100, got 0"),
    (["--base", "nowhere"], "--base 'nowhere': not a folder"),
])
def test_bad_input_is_one_line_exit_2(args, words, tmp_path):
    r = run_cli("diff", *args, cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.startswith("kaihara-kf: error: ") and words in r.stderr and r.stderr.count("\n") == 1
    assert "Traceback" not in r.stderr


def test_a_malformed_version_is_exit_2_naming_file_and_line(walk, tmp_path):
    bad = copy_clip(walk, tmp_path, amc_text=walk.read_text().replace("lfemur", "lfemur x", 1))
    r = run_cli("diff", walk, bad)
    assert r.returncode == 2 and r.stderr.startswith("kaihara-kf: error: 02_01.amc:") and "Traceback" not in r.stderr


def _git(cwd: Path, *args: str, input: str | None = None) -> str:
    cfg = ["-c", "user.name=kaihara tests", "-c", "user.email=tests@example.invalid", "-c", "commit.gpgsign=false"]
    return subprocess.run(["git", *cfg, *args], cwd=cwd, capture_output=True, text=True, check=True, input=input).stdout


def test_base_revision_in_a_checkout(cmu_dir, tmp_path):
    repo = tmp_path / "repo"
    (repo / "clips").mkdir(parents=True)
    for name in ("02.asf", "02_01.amc", "02_03.amc"):
        shutil.copyfile(cmu_dir / name, repo / "clips" / name)
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "base")
    walk = repo / "clips" / "02_01.amc"
    walk.write_text(edit_amc(walk.read_text(), add_to_channel("rtibia", 0, 30.0, range(200, 260))))
    out, md = repo / "diff-out", repo / "diff-out" / "summary.md"
    r = run_cli("diff", "--base", "HEAD", "-o", out, "--markdown", md, cwd=repo)
    assert r.returncode == 1, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("clips/02_01.amc: changed — pose: frames 2") and "(right leg)" in lines[0]
    assert lines[-1].startswith("1 changed, 0 new, 0 removed, 0 unchanged, 0 failed (against HEAD (")
    picture = out / "clips" / "02_01.png"
    assert Image.open(picture).format == "PNG"
    summary = md.read_text()
    assert "![what changed in clips/02\\_01.amc](clips/02_01.png)" in summary
    # Paths on standard input, one of them unreadable now: reported, the rest go on, exit 3.
    (repo / "clips" / "02_03.amc").write_text("not a motion\n")
    r = run_cli("diff", "--base", "HEAD", "-", "--json", cwd=repo, input="clips/02_01.amc\nclips/02_03.amc\nREADME\n")
    assert r.returncode == 3, r.stderr
    assert r.stderr.startswith("kaihara-kf: failed: 02_03.amc:1:") and r.stderr.count("\n") == 1
    report = json.loads(r.stdout)
    assert report["counts"] == {"changed": 1, "new": 0, "removed": 0, "same": 0, "failed": 1}
    assert report["exit_status"] == 3


def test_help_lists_the_diff_flags():
    r = run_cli("diff", "--help")
    assert r.returncode == 0
    for flag in ("--base", "--tolerance", "--markdown", "--json", "--image-url", "--output", "--fps"):
        assert flag in r.stdout
    assert "--skeleton" not in r.stdout  # each version's skeleton is found beside it


def test_pictures_are_the_same_bytes_across_processes(walk, edited, tmp_path):
    outs = []
    for i in range(2):
        out = tmp_path / f"o{i}"
        assert run_cli("diff", walk, edited, "-o", out).returncode == 1
        outs.append((out / "02_01.png").read_bytes())
    assert outs[0] == outs[1]
    img = np.asarray(Image.open(io.BytesIO(outs[0])).convert("RGB"))
    assert img.std() > 10  # a picture, not a blank page


def test_the_github_job_script_writes_the_comment(cmu_dir, tmp_path):
    """The diff step of examples/ci/github-diff.yml, run as the runner would on a checkout."""
    import os
    import sys

    import yaml

    from conftest import REPO, cli_env

    job = yaml.safe_load((REPO / "examples" / "ci" / "github-diff.yml").read_text())
    steps = job["jobs"]["diff"]["steps"]
    script = next(s for s in steps if s.get("id") == "diff")["run"]
    repo = tmp_path / "repo"
    (repo / "clips").mkdir(parents=True)
    for name in ("02.asf", "02_01.amc"):
        shutil.copyfile(cmu_dir / name, repo / "clips" / name)
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "base")
    base = _git(repo, "rev-parse", "HEAD").strip()
    walk = repo / "clips" / "02_01.amc"
    walk.write_text(edit_amc(walk.read_text(), add_to_channel("ltibia", 0, 25.0, range(150, 200))))
    shim = tmp_path / "bin" / "kaihara-kf"  # the installed command, as pip would make it
    shim.parent.mkdir()
    shim.write_text(f"#!/bin/sh\nexec {sys.executable} -m kaihara_kf \"$@\"\n")
    shim.chmod(0o755)
    env = cli_env({"BASE": base, "PR": "7", "HEAD_SHA": "f" * 40, "REPO": "owner/repo",
                   "IMAGES_BRANCH": "motion-diff-images", "MARKER": job["env"]["MARKER"],
                   "GITHUB_OUTPUT": tmp_path / "github_output",
                   "PATH": f"{shim.parent}{os.pathsep}{os.environ['PATH']}"})
    r = subprocess.run(["bash", "-e", "-c", script], cwd=repo, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "github_output").read_text() == "status=1\n"
    comment = (repo / "comment.md").read_text()
    assert comment.startswith(job["env"]["MARKER"] + "\n### What changed: 1 of 1 clip against ")
    url = "https://github.com/owner/repo/raw/motion-diff-images/pr-7/" + "f" * 40 + "/clips/02_01.png"
    assert f"![what changed in clips/02\\_01.amc]({url})" in comment
    assert (repo / "motion-diff" / "clips" / "02_01.png").is_file()


def test_a_bug_in_diff_exits_70_not_1(walk, monkeypatch, capsys):
    """1 means "different" for diff, so an internal error must not look like it."""
    from kaihara_kf import cli
    from kaihara_kf.diff import command

    def broken(args):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(command, "run_diff", broken)
    assert cli.main(["diff", str(walk), str(walk)]) == 70
    err = capsys.readouterr().err
    assert err.startswith("kaihara-kf: internal error: RuntimeError: simulated bug") and "Traceback" not in err
    monkeypatch.setattr(cli, "_cmd_select", broken)
    assert cli.main(["select", str(walk)]) == 1  # the other commands keep 1
