"""``kaihara-kf thumbnail`` for CI: many inputs, folders, paths on stdin, Markdown, failures.

Real short CMU clips (141-173 frames) copied into a temporary tree, the real
CLI in a subprocess with real OSMesa; the CI examples are parsed as YAML and
their ``kaihara-kf thumbnail`` command lines checked against the real parser.
"""

from __future__ import annotations

import re
import shlex
import shutil
from pathlib import Path

import pytest

from conftest import run_cli
from kaihara_kf.render.thumbnails import ThumbItem, _md, markdown_summary


pytestmark = pytest.mark.wheel  # what the installed package ships (make wheel-check)
REPO = Path(__file__).resolve().parent.parent
ODD = "odd|name_*[x]"  # Markdown table specials in a file name


def _run(*args, cwd=None, stdin=None):
    return run_cli("thumbnail", *args, cwd=cwd, input=stdin, timeout=600)


def _size(path: Path):
    from PIL import Image

    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        return im.size


@pytest.fixture(scope="module")
def repo(tmp_path_factory, cmu_dir):
    """A checkout-like tree: clips in two folders (same stem in both), a broken one, other files."""
    root = tmp_path_factory.mktemp("ci")
    for sub, (subject, trial) in {"a": ("09", "09_06"), "b": ("16", "16_35")}.items():
        d = root / "motions" / sub
        d.mkdir(parents=True)
        shutil.copyfile(cmu_dir / f"{subject}.asf", d / f"{subject}.asf")
        shutil.copyfile(cmu_dir / f"{trial}.amc", d / f"{trial}.amc")
    # The same file name in another folder must not overwrite the first image.
    shutil.copyfile(cmu_dir / "09.asf", root / "motions" / "b" / "09.asf")
    shutil.copyfile(cmu_dir / "09_06.amc", root / "motions" / "b" / "09_06.amc")
    shutil.copyfile(cmu_dir / "02.asf", root / "motions" / "02.asf")
    shutil.copyfile(cmu_dir / "02_03.amc", root / "motions" / "02_03.amc")
    (root / "motions" / f"{ODD}.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    (root / "README.md").write_text("docs\n")
    return root


def test_stdin_paths_from_a_diff_folder_and_markdown(repo, tmp_path):
    diff = "\n".join([
        "README.md",                       # not a motion: noted, skipped
        "motions/a/09_06.amc",
        "motions/deleted_01.amc",          # deleted in the diff: noted, skipped
        "motions/b/16.asf",                # a changed skeleton brings its clips
        f"motions/{ODD}.bvh",              # broken: fails alone
        "motions/b/09_06.amc",
        "",
    ])
    out = tmp_path / "thumbs"
    md = out / "summary.md"
    run = _run("-", "-o", out, "--markdown", md, cwd=repo, stdin=diff)
    assert run.returncode == 3, run.stderr
    err = run.stderr
    assert "Traceback" not in err
    assert re.search(r"note: ignored 1 path\(s\) from standard input that are not motion files: README\.md", err)
    assert re.search(r"note: ignored 1 motion path\(s\) .* do not exist \(deleted\?\): motions/deleted_01\.amc", err)
    failed = [ln for ln in err.splitlines() if ln.startswith("kaihara-kf: failed: ")]
    assert len(failed) == 1 and failed[0].startswith(f"kaihara-kf: failed: {ODD}.bvh:")
    # One image per clip, mirrored under the inputs' common folder.
    images = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.png"))
    assert images == ["a/09_06.png", "b/09_06.png", "b/16_35.png"]
    for p in out.rglob("*.png"):
        w, h = _size(p)
        assert 100 < w < 2000 and 80 < h < 400
    text = md.read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| ![")]
    assert len(rows) == 3
    seen = []
    for row in rows:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]
        assert len(cells) == 6, row
        image = re.fullmatch(r"!\[.*\]\((.+)\)", cells[0]).group(1)
        seen.append(image)
        assert (md.parent / image).is_file()
        assert cells[1] == _md(image[:-4] + ".amc")
        assert int(cells[2]) > 100 and cells[3].endswith(" s") and int(cells[4]) >= 1
    assert sorted(seen) == images
    # The failure table keeps the name's pipes and brackets escaped: still 2 cells.
    fail_rows = [ln for ln in text.splitlines() if ln.startswith("| odd")]
    assert len(fail_rows) == 1
    assert len(re.split(r"(?<!\\)\|", fail_rows[0])[1:-1]) == 2
    assert r"odd\|name\_\*\[x\]" in fail_rows[0]


def test_folder_input_image_url_and_json(repo, tmp_path):
    out = tmp_path / "t"
    md = tmp_path / "report" / "thumbs.md"
    run = _run(repo / "motions" / "a", repo / "motions" / "02_03.amc", "-o", out, "--markdown", md,
               "--image-url", "https://ci.example/job/7/artifacts", "--json")
    assert run.returncode == 0, run.stderr
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.png")) == ["02_03.png", "a/09_06.png"]
    assert (out / "a" / "09_06.json").is_file()
    text = md.read_text()
    assert "](https://ci.example/job/7/artifacts/a/09_06.png)" in text
    assert "](https://ci.example/job/7/artifacts/02_03.png)" in text


def test_single_file_keeps_the_old_form(repo, tmp_path):
    out = tmp_path / "one.png"
    run = _run(repo / "motions" / "02_03.amc", "-o", out)
    assert run.returncode == 0, run.stderr
    assert _size(out)[0] > 100
    bad = _run(repo / "motions" / f"{ODD}.bvh", "-o", tmp_path / "bad.png")
    assert bad.returncode == 2 and bad.stderr.startswith("kaihara-kf: error: ")
    assert len(bad.stderr.strip().splitlines()) == 1


def test_bad_usage_exits_2_and_an_empty_diff_is_fine(repo, tmp_path):
    run = _run(tmp_path / "nope.amc", repo / "README.md", "-o", tmp_path / "x")
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1].startswith("kaihara-kf: error: ")
    assert "nope.amc: no such file or folder" in run.stderr and "Traceback" not in run.stderr
    # A diff with no motion in it: nothing to do, a summary that says so, exit 0.
    md = tmp_path / "s.md"
    run = _run("-", "-o", tmp_path / "y", "--markdown", md, cwd=repo, stdin="README.md\nsrc/x.py\n")
    assert run.returncode == 0, run.stderr
    assert "No motion files among the inputs." in md.read_text()
    # -o must be a folder with several clips.
    (tmp_path / "file.png").write_bytes(b"x")
    run = _run(repo / "motions" / "a", "-o", tmp_path / "file.png")
    assert run.returncode == 2 and "-o" in run.stderr


def test_markdown_escapes_cells():
    items = [ThumbItem(motion=Path("x"), name="a|b<c>&_d.amc", image=Path("/o/a|b.png"), status="ok", frames=10,
                       duration_s=0.5, keyframes=2, warnings=["w | <script>"]),
             ThumbItem(motion=Path("y"), name="y.bvh", status="failed", error="y.bvh:1: bad | worse\nline")]
    text = markdown_summary(items, Path("/o"))
    assert "<script>" not in text and "&lt;script&gt;" in text
    row = next(ln for ln in text.splitlines() if ln.startswith("| !["))
    assert len(re.split(r"(?<!\\)\|", row)[1:-1]) == 6
    assert "](a%7Cb.png)" in row
    assert "y.bvh:1: bad \\| worse line" in text


def _thumbnail_commands(text: str) -> list[list[str]]:
    """The ``kaihara-kf thumbnail ...`` command lines of a CI file (after the pipe), variables as words."""
    out = []
    flat = re.sub(r"\\\n\s*", " ", text)
    for m in re.finditer(r"kaihara-kf thumbnail ([^\n|]+(?:\n\s+--[^\n]+)*)", flat):
        words = shlex.split(m.group(1).replace("\n", " "))
        out.append(words)
    return out


@pytest.mark.parametrize("name", ["github-thumbnails.yml", "gitlab-ci.yml"])
def test_ci_examples_parse_and_use_the_real_options(name):
    import yaml

    from kaihara_kf.cli import build_parser

    path = REPO / "examples" / "ci" / name
    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict)
    if name.startswith("github"):
        triggers = data.get("on", data.get(True))  # YAML 1.1 reads the key `on` as true
        assert "pull_request" in triggers
        steps = data["jobs"]["thumbnails"]["steps"]
        script = "\n".join(s.get("run", "") for s in steps)
        assert any(s.get("uses", "").startswith("actions/upload-artifact@") for s in steps)
        assert "$GITHUB_STEP_SUMMARY" in script
    else:
        job = data["keyframe-thumbnails"]
        script = "\n".join(job["script"])
        assert job["artifacts"]["paths"] == ["thumbs/"] and job["allow_failure"] == {"exit_codes": [3]}
        assert any(r.get("if", "").startswith("$CI_PIPELINE_SOURCE == \"merge_request_event\"") for r in job["rules"])
    commands = _thumbnail_commands(script)
    assert commands, script
    parser = build_parser()
    for words in commands:
        args = parser.parse_args(["thumbnail", *words])
        assert args.inputs == ["-"] and args.markdown and args.output
