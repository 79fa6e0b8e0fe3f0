"""Diff benchmark: ``kaihara-kf diff`` of two 2,000-frame clips against ``thumbnail`` of one of them.

    python benchmarks/bench_diff.py [--repeat 5] [--frames 2000] [--cold 3] [--images docs/images]

OLD is the first ``--frames`` frames of CMU 01_01 (forward jumps, 2,751 frames), NEW the
same with two edits (the left thigh +20° over 100 frames, the right elbow −30° over 80),
both written as AMC beside a copy of 01.asf in a temporary folder. In one process, warm
(one OpenGL context, made before timing), the two commands alternate through
``kaihara_kf.cli.main``:

- **thumbnail**: ``kaihara-kf thumbnail NEW -o thumb.png`` (read, analysis, strip, PNG);
- **diff**: ``kaihara-kf diff OLD NEW -o DIR --markdown FILE`` (read both, compare, NEW's
  keyframes, the picture, the JSON report and the Markdown).

Medians and the ratio diff / thumbnail are printed (target < 2×), then the diff's steps
timed alone, then ``--cold`` runs of both as fresh processes (import, OpenGL context and
all). Figures vary with machine load: compare the ratios measured in one run.

``--images DIR`` also writes the README's example: ``DIR/diff_02_01.png`` and
``DIR/diff_02_01.md``, CMU 02_01 against itself with the left thigh turned +20° over
frames 100-149 (the edit ``tests/test_diff.py`` checks).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))
CMU = SHARED / "data" / "cmu"


def _frames_of(text: str, n: int) -> str:
    """The AMC ``text`` cut to its first ``n`` frames."""
    out, frame = [], 0
    for line in text.splitlines():
        tokens = line.split()
        if len(tokens) == 1 and tokens[0].isdigit():
            frame += 1
            if frame > n:
                break
        out.append(line)
    return "\n".join(out) + "\n"


def _edited(text: str, edits) -> str:
    """``edits``: (bone, channel index, degrees, first frame, last frame) added to the AMC's values."""
    out, frame = [], -1
    for line in text.splitlines():
        tokens = line.split()
        if len(tokens) == 1 and tokens[0].isdigit():
            frame += 1
        elif frame >= 0 and tokens:
            for bone, index, amount, a, b in edits:
                if tokens[0] == bone and a <= frame <= b:
                    values = [float(v) for v in tokens[1:]]
                    values[index] += amount
                    line = bone + " " + " ".join(f"{v:.6g}" for v in values)
        out.append(line)
    return "\n".join(out) + "\n"


def make_clips(folder: Path, frames: int) -> tuple[Path, Path]:
    text = _frames_of((CMU / "01_01.amc").read_text(), frames)
    for name in ("old", "new"):
        (folder / name).mkdir(parents=True, exist_ok=True)
        (folder / name / "01.asf").write_bytes((CMU / "01.asf").read_bytes())
    old, new = folder / "old" / "01_01.amc", folder / "new" / "01_01.amc"
    old.write_text(text)
    new.write_text(_edited(text, [("lfemur", 0, 20.0, 800, 899), ("rradius", 0, -30.0, 1500, 1579)]))
    return old, new


def _median(xs):
    return statistics.median(xs) if xs else float("nan")


def warm(old: Path, new: Path, out: Path, repeat: int) -> dict:
    from kaihara_kf.cli import main
    from kaihara_kf.render.backend import get_renderer

    get_renderer()  # the context once, before timing (both commands share it)
    thumb = ["thumbnail", str(new), "-o", str(out / "thumb.png")]
    diff = ["diff", str(old), str(new), "-o", str(out / "diff"), "--markdown", str(out / "diff" / "diff.md")]
    times: dict = {"thumbnail": [], "diff": []}
    devnull = open(os.devnull, "w")
    stdout = sys.stdout
    for i in range(repeat + 1):  # the first round warms caches and shaders: not counted
        for name, argv, want in (("thumbnail", thumb, 0), ("diff", diff, 1)):
            sys.stdout = devnull
            t0 = time.perf_counter()
            code = main(argv)
            dt = time.perf_counter() - t0
            sys.stdout = stdout
            if code != want:
                raise SystemExit(f"{name} exited {code}")
            if i:
                times[name].append(dt)
    devnull.close()
    return times


def steps(old: Path, new: Path, repeat: int) -> dict:
    """The diff's own steps, each timed alone (median of ``repeat``)."""
    from kaihara_kf.diff import compare, read_version
    from kaihara_kf.diff.picture import render_diff
    from kaihara_kf.diff.report import diff_report, markdown_block
    from kaihara_kf.pipeline import analyze

    out: dict = {k: [] for k in ("read OLD", "read NEW", "compare", "NEW's keyframes", "picture", "reports")}
    for _ in range(repeat):
        c = [time.perf_counter()]
        a = read_version(old)
        c.append(time.perf_counter())
        b = read_version(new)
        c.append(time.perf_counter())
        result = compare(a, b)
        c.append(time.perf_counter())
        keyframes = analyze(b.clip).selection.keyframes
        c.append(time.perf_counter())
        render_diff(result, keyframes=keyframes)
        c.append(time.perf_counter())
        diff_report(result)
        markdown_block(result)
        c.append(time.perf_counter())
        for key, t0, t1 in zip(out, c, c[1:]):
            out[key].append(t1 - t0)
    return out


def cold(old: Path, new: Path, out: Path, runs: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["PYTHONPATH"] = str(REPO)
    cmds = {"thumbnail": ["thumbnail", str(new), "-o", str(out / "cold-thumb.png")],
            "diff": ["diff", str(old), str(new), "-o", str(out / "cold-diff")]}
    times: dict = {k: [] for k in cmds}
    for _ in range(runs):
        for name, args in cmds.items():
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "kaihara_kf", *args], env=env, capture_output=True, check=False)
            times[name].append(time.perf_counter() - t0)
    return times


def example(folder: Path, images: Path) -> None:
    """The README's example picture and Markdown (02_01, left thigh +20° over frames 100-149)."""
    from kaihara_kf.cli import main as cli

    here = folder / "example"
    for side in ("old", "new"):
        (here / side).mkdir(parents=True)
        (here / side / "02.asf").write_bytes((CMU / "02.asf").read_bytes())
    text = (CMU / "02_01.amc").read_text()
    (here / "old" / "02_01.amc").write_text(text)
    (here / "new" / "02_01.amc").write_text(_edited(text, [("lfemur", 0, 20.0, 100, 149)]))
    cwd, stdout = os.getcwd(), sys.stdout
    os.chdir(here)  # relative paths: the picture and the Markdown name old/ and new/, not this machine
    sys.stdout = open(os.devnull, "w")
    try:
        code = cli(["diff", "old/02_01.amc", "new/02_01.amc", "-o", "out", "--markdown", "out/02_01.md"])
    finally:
        sys.stdout.close()
        sys.stdout = stdout
        os.chdir(cwd)
    if code != 1:
        raise SystemExit(f"the example diff exited {code}")
    images.mkdir(parents=True, exist_ok=True)
    (images / "diff_02_01.png").write_bytes((here / "out" / "02_01.png").read_bytes())
    md = (here / "out" / "02_01.md").read_text().replace("](02_01.png)", "](diff_02_01.png)")
    (images / "diff_02_01.md").write_text(md)
    print(f"wrote {images / 'diff_02_01.png'} and {images / 'diff_02_01.md'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--cold", type=int, default=3, help="fresh-process runs of each command (0: none)")
    ap.add_argument("--images", type=Path, help="also write the README's example picture and Markdown here")
    args = ap.parse_args(argv)
    if not (CMU / "01_01.amc").is_file():
        print(f"needs {CMU / '01_01.amc'} (set KAIHARA_KF_SHARED)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        old, new = make_clips(folder, args.frames)
        times = warm(old, new, folder, args.repeat)
        th, df = _median(times["thumbnail"]), _median(times["diff"])
        ratios = [d / t for d, t in zip(times["diff"], times["thumbnail"])]
        print(f"kaihara_kf diff benchmark: two {args.frames}-frame clips (CMU 01_01, NEW edited), "
              f"median of {args.repeat} warm runs, {os.cpu_count()} CPUs (the commands alternate in one process)")
        print(f"  thumbnail NEW                          {th * 1000:8.1f} ms")
        print(f"  diff OLD NEW -o DIR --markdown FILE    {df * 1000:8.1f} ms   {df / th:.2f} x thumbnail (target < 2)")
        print(f"  per-run ratio diff / thumbnail         median {_median(ratios):.2f}  min {min(ratios):.2f}  "
              f"max {max(ratios):.2f}")
        print("diff steps, each alone:")
        for key, xs in steps(old, new, args.repeat).items():
            print(f"  {key:<36} {_median(xs) * 1000:8.1f} ms")
        if args.cold:
            c = cold(old, new, folder, args.cold)
            ct, cd = _median(c["thumbnail"]), _median(c["diff"])
            print(f"fresh processes (import, OpenGL context and all), median of {args.cold}:")
            print(f"  kaihara-kf thumbnail                   {ct * 1000:8.1f} ms")
            print(f"  kaihara-kf diff                        {cd * 1000:8.1f} ms   {cd / ct:.2f} x thumbnail")
        if args.images:
            example(folder, args.images)
    return 0


if __name__ == "__main__":
    sys.exit(main())
