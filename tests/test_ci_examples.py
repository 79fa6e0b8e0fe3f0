"""The CI examples in examples/ci/: valid for their platforms, pinned, least privilege, merge-base diffs.

The schemas are check-jsonschema's bundled copies (``--builtin-schema``: no network).
The diff line of each example runs in a real git repository where the base branch
moved on after the branch point: only the branch's own files may come out.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys

import pytest

from conftest import REPO

yaml = pytest.importorskip("yaml")
CI = REPO / "examples" / "ci"
GITHUB, GITLAB = CI / "github-thumbnails.yml", CI / "gitlab-ci.yml"

pytestmark = pytest.mark.skipif(not CI.is_dir(), reason="examples/ is not part of this tree")


@pytest.mark.parametrize("path, schema", [(GITHUB, "vendor.github-workflows"), (GITLAB, "vendor.gitlab-ci")])
def test_examples_are_valid_for_their_platform(path, schema):
    r = subprocess.run([sys.executable, "-m", "check_jsonschema", "--builtin-schema", schema, str(path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_github_actions_are_pinned_to_commits_with_their_version():
    uses = re.findall(r"uses:\s*(\S+)(.*)", GITHUB.read_text())
    assert len(uses) >= 4
    for ref, rest in uses:
        assert re.fullmatch(r"[\w.-]+/[\w.-]+@[0-9a-f]{40}", ref), ref
        assert re.fullmatch(r"\s*# v\d+\.\d+\.\d+", rest), (ref, rest)


def test_github_permissions_are_per_job_and_least():
    wf = yaml.safe_load(GITHUB.read_text())
    assert wf["permissions"] == {}
    jobs = wf["jobs"]
    assert jobs["thumbnails"]["permissions"] == {"contents": "read"}
    assert jobs["comment"]["permissions"] == {"pull-requests": "write"}
    assert all("permissions" in job for job in jobs.values())


def _diff_line(text: str) -> str:
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("git diff"))
    return line.strip().removesuffix("\\").strip()


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
@pytest.mark.parametrize("path, base_var, head_var", [(GITHUB, "BASE", "HEAD"),
                                                      (GITLAB, "CI_MERGE_REQUEST_DIFF_BASE_SHA", "CI_COMMIT_SHA")])
def test_the_diff_lists_only_what_the_branch_changed(path, base_var, head_var, tmp_path):
    def git(*args):
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@example.com", *args], cwd=tmp_path,
                              check=True, capture_output=True, text=True).stdout.strip()

    git("init", "-q", "-b", "main")
    (tmp_path / "old.bvh").write_text("a")
    git("add", "-A")
    git("commit", "-qm", "start")
    git("checkout", "-qb", "feature")
    (tmp_path / "mine.bvh").write_text("b")
    git("add", "-A")
    git("commit", "-qm", "the branch's clip")
    head = git("rev-parse", "HEAD")
    git("checkout", "-q", "main")
    (tmp_path / "theirs.bvh").write_text("c")  # landed on main after the branch point,
    (tmp_path / "old.bvh").write_text("a, changed")  # and so did this change: a two-dot diff lists it
    git("add", "-A")
    git("commit", "-qm", "main moves on")
    base = git("rev-parse", "HEAD")  # what a pull request event gives as the base
    command = _diff_line(path.read_text()).split(" | ")[0]
    out = subprocess.run(["bash", "-c", command], cwd=tmp_path, capture_output=True, text=True, check=True,
                         env={"PATH": "/usr/bin:/bin", base_var: base, head_var: head}).stdout
    assert out.split() == ["mine.bvh"]
