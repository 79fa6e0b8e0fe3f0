"""kaihara_kf.diff reports (Markdown, JSON) and the batch against a base folder or a git revision."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from _motion_edits import add_to_channel, copy_clip, edit_amc, scale_asf_length
from kaihara_kf.diff import compare, diff_files, read_version
from kaihara_kf.diff.batch import run_batch
from kaihara_kf.diff.report import FORMAT, batch_markdown, batch_report, diff_report, markdown_block, md_text
from kaihara_kf.errors import UsageError


@pytest.fixture(scope="module")
def walk(cmu_dir) -> Path:
    return cmu_dir / "02_01.amc"


@pytest.fixture(scope="module")
def thigh_diff(walk, tmp_path_factory):
    new = copy_clip(walk, tmp_path_factory.mktemp("thigh"),
                    amc_text=edit_amc(walk.read_text(), add_to_channel("lfemur", 0, 20.0, range(100, 150))))
    return diff_files(walk, new)


def test_markdown_of_a_change_has_verdict_table_and_picture(thigh_diff):
    md = markdown_block(thigh_diff, name="motions/walk|1.amc", picture="diff/motions/walk 1.png")
    lines = md.splitlines()
    assert lines[0] == "#### `motions/walk\\|1.amc`: changed"
    verdict = lines[2]
    assert verdict.startswith("changed — pose: frames 100–149, up to 30.7 cm (left leg)")
    assert "placement: unchanged" in verdict and "skeleton: unchanged" in verdict and "timing: unchanged" in verdict
    header = lines.index("| frames | time | largest change | body parts | joints | bones turned |")
    row = lines[header + 2]
    assert row.startswith("| 100–149 | 0.83–1.24 s | 30.7 cm at ")
    assert "| left leg |" in row and "ltoes 30.7 cm" in row and "lfemur 20°" in row
    assert "![what changed in motions/walk\\|1.amc](diff/motions/walk%201.png)" in lines
    assert "<details><summary>details</summary>" in lines and lines[-1] == "</details>"


def test_markdown_of_the_same_motion_is_one_line_and_no_table(walk):
    same = diff_files(walk, walk)
    md = markdown_block(same, name="walk.amc")
    assert md.splitlines()[2] == "same motion within 1.0 cm"
    assert "| frames |" not in md and "![" not in md


def test_markdown_names_a_turned_capture_and_a_rate_change(walk, cmu_bvh_dir, tmp_path):
    from _motion_edits import bvh_every_other_frame, turn_and_move_root

    edit = turn_and_move_root(read_version(walk).clip.skeleton, -45.0, (0.0, 0.0, 2.0))
    turned = diff_files(walk, copy_clip(walk, tmp_path / "t", amc_text=edit_amc(walk.read_text(), edit)))
    assert "placement: turned -45.0° and moved 2.00 m as a whole" in markdown_block(turned)
    half = tmp_path / "half.bvh"
    half.write_text(bvh_every_other_frame((cmu_bvh_dir / "16_15.bvh").read_text()))
    rate = diff_files(cmu_bvh_dir / "16_15.bvh", half)
    assert markdown_block(rate).splitlines()[2] == "same motion within 1.0 cm (rate 120 → 60 fps)"


def test_json_report_is_the_same_as_data(thigh_diff):
    report = json.loads(json.dumps(diff_report(thigh_diff, picture="x.png")))
    assert report["format"] == FORMAT and report["verdict"] == "different" and report["exit_status"] == 1
    assert report["picture"] == "x.png"
    assert report["summary"].startswith("changed — pose: frames 100–149")
    (rng,) = report["ranges"]
    assert (rng["start"], rng["end"], rng["frames"]) == (thigh_diff.ranges[0].start, thigh_diff.ranges[0].end,
                                                        thigh_diff.ranges[0].n_frames)
    assert rng["parts"][0]["part"] == "left leg" and rng["bones"][0]["bone"] == "lfemur"
    assert report["pose"]["max_m"] == pytest.approx(thigh_diff.pose_per_frame.max(), abs=1e-5)
    per = report["per_frame"]
    assert len(per["frames"]) == len(per["pose_m"]) == len(per["placement_m"]) == 343
    assert max(per["pose_m"]) == report["pose"]["max_m"]
    assert report["skeleton"]["matched_by"] == "names" and report["skeleton"]["lengths"] == []


def test_md_text_escapes_what_markdown_would_read():
    assert md_text("a|b *c* `d` <e>\nf") == "a\\|b \\*c\\* \\`d\\` &lt;e&gt; f"


# --- the batch ---------------------------------------------------------------------------------


def _git(cwd: Path, *args: str) -> str:
    env_args = ["-c", "user.name=kaihara tests", "-c", "user.email=tests@example.invalid", "-c", "commit.gpgsign=false"]
    out = subprocess.run(["git", *env_args, *args], cwd=cwd, capture_output=True, text=True, check=True)
    return out.stdout


@pytest.fixture
def repo(cmu_dir, tmp_path) -> Path:
    """A git checkout with two CMU walks and their skeleton committed at ``base``."""
    root = tmp_path / "repo"
    (root / "motions").mkdir(parents=True)
    for name in ("02.asf", "02_01.amc", "02_03.amc"):
        shutil.copyfile(cmu_dir / name, root / "motions" / name)
    _git(root, "init", "-q")
    _git(root, "add", ".")
    _git(root, "commit", "-q", "-m", "base")
    _git(root, "tag", "base")
    return root


def test_batch_against_a_git_revision(repo):
    motions = repo / "motions"
    walk = motions / "02_01.amc"
    walk.write_text(edit_amc(walk.read_text(), add_to_channel("lfemur", 0, 20.0, range(100, 150))))
    # Same motion, other bytes: every number rewritten (%.9g) and CRLF line endings.
    run = motions / "02_03.amc"
    run.write_bytes(edit_amc(run.read_text(), lambda frame, bone, values: list(values)).replace("\n", "\r\n").encode())
    assert _git(repo, "status", "--porcelain", "motions/02_03.amc").strip()
    shutil.copyfile(walk, motions / "02_09.amc")  # a new clip
    result = run_batch("base", cwd=repo)
    status = {i.path: i.status for i in result.items}
    assert status == {"motions/02_01.amc": "changed", "motions/02_03.amc": "same", "motions/02_09.amc": "new"}
    assert result.exit_code == 1 and result.base.kind == "git"
    changed = next(i for i in result.items if i.status == "changed")
    assert changed.result.old.label == "base:motions/02_01.amc"
    assert (changed.result.ranges[0].start, changed.result.ranges[0].end) == (100, 149)
    md = batch_markdown(result, repo)
    assert md.startswith("### What changed: 2 of 3 clips against `base (")
    assert "1 changed, 1 new, 0 removed, 1 unchanged (within 1.0 cm)." in md
    assert "#### `motions/02_01.amc`: changed" in md and "`motions/02_09.amc` (343 frames at 120 fps" in md
    assert "02_03" not in md  # unchanged clips are counted, not listed
    data = json.loads(json.dumps(batch_report(result)))
    assert data["counts"] == {"changed": 1, "new": 1, "removed": 0, "same": 1, "failed": 0}
    assert data["base"]["commit"] == _git(repo, "rev-parse", "base").strip()


def test_batch_reports_a_bad_clip_and_goes_on(repo):
    motions = repo / "motions"
    (motions / "02_03.amc").write_text((motions / "02_03.amc").read_text().replace("lfemur", "lfemur 1 2 3 4 5", 1))
    result = run_batch("base", ["motions"], cwd=repo)
    status = {i.path: i.status for i in result.items}
    assert status == {"motions/02_01.amc": "same", "motions/02_03.amc": "failed"}
    bad = next(i for i in result.items if i.status == "failed")
    assert bad.error.startswith("02_03.amc:") and "lfemur" in bad.error
    assert result.exit_code == 3
    assert "**Failed (1)**" in batch_markdown(result, repo)


def test_batch_follows_a_changed_skeleton_to_its_clips(repo):
    motions = repo / "motions"
    asf = motions / "02.asf"
    asf.write_text(scale_asf_length(asf.read_text(), "rtibia", 1.0))
    result = run_batch("base", ["motions/02.asf"], cwd=repo)
    assert sorted(i.path for i in result.items) == ["motions/02_01.amc", "motions/02_03.amc"]
    assert all(i.status == "changed" for i in result.items)
    assert all(i.result.skeleton.lengths[0].bone == "rtibia" for i in result.items)


def test_batch_with_nothing_changed_exits_0_and_a_removed_clip_exits_1(repo):
    assert run_batch("base", cwd=repo).exit_code == 0
    (repo / "motions" / "02_03.amc").unlink()
    result = run_batch("base", cwd=repo)
    assert [(i.path, i.status) for i in result.items] == [("motions/02_03.amc", "removed")]
    assert result.exit_code == 1


def test_batch_against_a_folder(walk, tmp_path):
    base = tmp_path / "base"
    here = tmp_path / "work"
    copy_clip(walk, base)
    copy_clip(walk, here, amc_text=edit_amc(walk.read_text(), add_to_channel("rtibia", 0, -15.0, range(10, 40))))
    result = run_batch(str(base), cwd=here)
    (item,) = result.items
    assert item.status == "changed" and item.result.parts[0].part == "right leg"
    assert item.result.old.label == str(base / "02_01.amc")


def test_a_base_that_is_neither_folder_nor_revision_is_a_usage_error(repo, tmp_path):
    with pytest.raises(UsageError) as err:
        run_batch("no-such-branch", cwd=repo)
    assert err.value.option == "base" and "neither a folder nor a git revision" in str(err.value)
    outside = tmp_path / "plain"
    outside.mkdir()
    with pytest.raises(UsageError, match="not inside a git checkout"):
        run_batch("main", cwd=outside)


def test_compare_accepts_versions_read_from_bytes(walk):
    from kaihara_kf.diff import read_version_bytes

    old = read_version(walk)
    new = read_version_bytes(walk.read_bytes(), "02_01.amc", skeleton=walk.with_name("02.asf").read_bytes(),
                             skeleton_name="02.asf", label="bytes")
    assert compare(old, new).same
