"""The core CLI commands, on the real clips: results, option ranges, one-line errors, unwritable outputs.

Most error cases call :func:`kaihara_kf.cli.main` in-process (fast); a few go through a
subprocess (:func:`conftest.run_cli`) to see exactly what a user's terminal shows.
"""

from __future__ import annotations

import errno
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli, run_python
from kaihara_kf import cli, pipeline
from kaihara_kf.errors import NumericError, OutputError, UsageError


def _main(capsys, *args):
    """``(exit status, stdout, stderr lines)`` of ``kaihara-kf ARGS`` run in this process."""
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err.splitlines()


def _one_error_line(err_lines, *fragments):
    assert len(err_lines) == 1, err_lines
    line = err_lines[0]
    assert line.startswith("kaihara-kf: error: ") and "Traceback" not in line and "usage:" not in line
    for f in fragments:
        assert f in line, (f, line)
    return line


def _mutated_amc(src, dst, frame: int, bone: str, index: int, value: str):
    """Copy an AMC with one value of ``bone`` in (1-based) ``frame`` replaced by ``value``."""
    out, current = [], None
    for line in src.read_text().splitlines():
        if line.strip().isdigit():
            current = int(line)
        elif current == frame and line.split()[0] == bone:
            parts = line.split()
            parts[1 + index] = value
            line = " ".join(parts)
        out.append(line)
    dst.write_text("\n".join(out) + "\n")
    return dst


# --- results ---------------------------------------------------------------------------


@pytest.mark.slow
def test_select_json_on_every_clip(cmu_dir):
    for amc in sorted(cmu_dir.glob("*.amc")):
        proc = run_cli("select", amc, "--json")
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout)
        assert {"frames", "fps", "keyframes", "uniform", "params"} <= set(out)
        assert out["fps"] == 120.0
        ks = out["keyframes"]
        assert ks == sorted(ks) and 0 <= ks[0] and ks[-1] < out["frames"]
        assert len(out["uniform"]) == len(ks)


def test_select_options(walk_path, capsys):
    code, out, _ = _main(capsys, "select", walk_path, "--json", "--count", "6", "--delta", "10",
                         "--gamma", "8", "--fps", "60", "--method", "kaihara")
    out = json.loads(out)
    assert code == 0 and len(out["keyframes"]) == 6 and out["fps"] == 60.0
    assert out["params"]["delta_frames"] == 10 and out["params"]["gamma_frames"] == 8
    assert out["params"]["method"] == "kaihara"
    code, text, _ = _main(capsys, "select", walk_path, "--count", "3")
    assert code == 0 and len(text.strip().splitlines()) == 4


@pytest.mark.wheel
def test_explicit_skeleton(cmu_dir, tmp_path):
    (tmp_path / "walk.amc").write_bytes((cmu_dir / "02_01.amc").read_bytes())
    proc = run_cli("select", tmp_path / "walk.amc", "--skeleton", cmu_dir / "02.asf", "--json")
    assert proc.returncode == 0, proc.stderr
    missing = run_cli("select", tmp_path / "walk.amc", "--json")
    assert missing.returncode == 2 and "walk.asf not found" in missing.stderr and "--skeleton" in missing.stderr


@pytest.mark.wheel
def test_positions_npz_and_csv_match_reference(cmu_dir, reference_dir, tmp_path):
    assert run_cli("positions", cmu_dir / "02_01.amc", "-o", tmp_path / "p.npz").returncode == 0
    got = np.load(tmp_path / "p.npz")
    ref = np.load(reference_dir / "02_01_positions.npz")
    names = list(got["joint_names"])
    assert names[0] == "root"
    idx = [names.index(n) for n in ref["joint_names"]]
    assert np.abs(got["positions"][:, idx] - ref["positions_m"]).max() < 1e-3
    assert run_cli("positions", cmu_dir / "02_01.amc", "-o", tmp_path / "p.csv").returncode == 0
    table = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1)
    assert table.shape == (343, 1 + 3 * len(names))
    np.testing.assert_allclose(table[:, 1:].reshape(343, -1, 3), got["positions"], atol=1e-6)


def test_features_csv(walk_path, walk_clip, tmp_path, capsys):
    code, _, _ = _main(capsys, "features", walk_path, "-o", tmp_path / "f.csv")
    assert code == 0
    lines = (tmp_path / "f.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:2] == ["frame", "time_s"] and len(header) == 19 and "lfoot_height" in header
    assert len(lines) == walk_clip.n_frames + 1


@pytest.mark.wheel
def test_version_and_help():
    assert run_cli("--version").stdout.startswith("kaihara-kf ")
    proc = run_cli("select", "--help")
    assert proc.returncode == 0
    # The flags come from options.OPTIONS: ranges and choices are in the help.
    assert "--method" in proc.stdout and "0.5 to 100000" in proc.stdout and "y|z" in proc.stdout


@pytest.mark.wheel
@pytest.mark.parametrize("command", ["select", "render", "thumbnail"])
def test_method_is_offered_where_keyframes_are_chosen(command, walk_path, tmp_path):
    argv = [command, str(walk_path), "--method", "KAIHARA"]
    if command != "select":
        argv += ["-o", str(tmp_path / "x.png")]
    assert cli.build_parser().parse_args(argv).method == "kaihara"


# --- one-line errors, exit 2 -------------------------------------------------------------


@pytest.mark.parametrize("args, fragments", [
    (["select", "nope.amc"], ["no such file"]),
    (["select", "x.fbx"], ["unknown motion format"]),
    (["select", "{walk}", "--count", "0"], ["--count", "from 1 to 10000", "got 0"]),
    (["select", "{walk}", "--count", "2.5"], ["--count", "whole number"]),
    (["select", "{walk}", "--fps", "1e-200"], ["--fps", "from 1 to 10000"]),
    (["select", "{walk}", "--fps", "nan"], ["--fps", "finite"]),
    (["select", "{walk}", "--delta", "1e-200"], ["--delta", "from 0.5 to 100000"]),
    (["select", "{walk}", "--delta", "1e300"], ["--delta", "from 0.5 to 100000"]),
    (["select", "{walk}", "--gamma", "inf"], ["--gamma", "finite"]),
    (["select", "{walk}", "--method", "fancy"], ["--method", "'fancy' is not one of", "kaihara"]),
    (["select", "{walk}", "--unit", "parsec"], ["--unit 'parsec'"]),
    (["select", "{walk}", "--up", "x"], ["--up", "not one of y, z"]),
    (["select", "{walk}", "--bogus"], ["unrecognized arguments: --bogus"]),
    (["select"], ["select:", "required: MOTION", "kaihara-kf select --help"]),
    (["frobnicate"], ["invalid choice: 'frobnicate'"]),
    ([], ["required: COMMAND"]),
    (["render", "{walk}"], ["required: -o/--output"]),
    (["render", "{walk}", "-o", "x.png", "--layout", "mosaic"], ["--layout", "grid, strip, overlay"]),
    (["thumbnail", "{walk}", "-o", "x.png", "--backend", "vulkan"], ["--backend", "osmesa, egl"]),
])
def test_bad_arguments_exit_2_with_one_line(args, fragments, walk_path, capsys):
    code, out, err = _main(capsys, *[a.format(walk=walk_path) for a in args])
    assert code == 2 and out == ""
    _one_error_line(err, *fragments)


@pytest.mark.wheel
def test_argparse_errors_are_one_line_in_a_terminal_too(walk_path):
    for args in (["select", walk_path, "--fps", "1e-200"], ["select"], ["select", walk_path, "--nope"]):
        proc = run_cli(*args)
        assert proc.returncode == 2 and proc.stdout == ""
        _one_error_line(proc.stderr.splitlines())


def test_library_callers_get_the_same_ranges(walk_clip, walk_path):
    # The pipeline checks what the CLI checks: δ = 1e300 would overflow the Gaussian.
    for kw, flag in (({"delta": 1e300}, "delta"), ({"delta": 1e-200}, "delta"), ({"gamma": float("nan")}, "gamma"),
                     ({"count": 0}, "count"), ({"method": "fancy"}, "method")):
        with pytest.raises(UsageError, match=flag):
            pipeline.analyze(walk_clip, **kw)
    with pytest.raises(UsageError, match="fps"):
        pipeline.load_clip(walk_path, fps=1e-200)


# --- unwritable outputs --------------------------------------------------------------------


def _no_part_files(folder):
    return [p.name for p in folder.iterdir() if p.name.endswith(".part")]


@pytest.mark.parametrize("target, fragment", [
    ("{tmp}", "is a directory"),
    ("/dev/full", "not a regular file"),
    ("/proc/kaihara-kf/out.npz", "cannot write /proc/kaihara-kf/out.npz"),  # a folder nobody can write, root too
])
def test_unwritable_output_is_exit_2_naming_the_path(target, fragment, walk_path, tmp_path, capsys):
    target = target.format(tmp=tmp_path)
    for command in ("positions", "features"):
        code, _, err = _main(capsys, command, walk_path, "-o", target)
        assert code == 2
        _one_error_line(err, f"cannot write {target}", fragment)
    assert os.path.exists("/dev/full") and not os.path.isfile("/dev/full")  # the device is still a device


def test_full_disk_is_exit_2_and_leaves_no_temp_file(walk_path, tmp_path, capsys, monkeypatch):
    from kaihara_kf.io import fsutil

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(fsutil.os, "fsync", full)
    out = tmp_path / "p.npz"
    code, _, err = _main(capsys, "positions", walk_path, "-o", out)
    assert code == 2
    _one_error_line(err, f"cannot write {out}", "No space left on device")
    assert not out.exists() and _no_part_files(tmp_path) == []


@pytest.mark.wheel
def test_file_size_limit_is_exit_2_in_a_real_process(walk_path, tmp_path):
    # A real write failure from the kernel (EFBIG past RLIMIT_FSIZE), not a mock.
    out = tmp_path / "p.csv"
    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))\n"
            "from kaihara_kf.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    proc = run_python(code, "positions", walk_path, "-o", out)
    assert proc.returncode == 2, proc.stderr
    _one_error_line(proc.stderr.splitlines(), f"cannot write {out}", "File too large")
    assert not out.exists() and _no_part_files(tmp_path) == []


def test_output_error_class():
    err = OutputError("/x/y.png", "No space\nleft on device")
    assert str(err) == "cannot write /x/y.png: No space left on device" and err.exit_code == 2
    assert err.path == "/x/y.png"


# --- values that are not numbers, or not sensible ------------------------------------------


def _copy_walk(walk_path, walk_clip, folder):
    """The walk's skeleton copied into ``folder``; returns (its path, the motion's name)."""
    asf = Path(walk_clip.skeleton.source)
    (folder / asf.name).write_bytes(asf.read_bytes())
    return folder / asf.name, walk_path.name


def test_huge_root_translation_names_stage_frame_and_point(walk_path, walk_clip, tmp_path, capsys):
    _, name = _copy_walk(walk_path, walk_clip, tmp_path)
    # 500000 units = 28 km: inside the reader's bound on one value (100 km), outside the 10 km of the check.
    amc = _mutated_amc(walk_path, tmp_path / name, 13, "root", 0, "500000")
    code, _, err = _main(capsys, "select", amc)
    assert code == 2
    _one_error_line(err, f"{name}: kinematics:", "at frame 12 (point root)", "more than 10000 m")


def test_huge_bone_length_is_caught_before_rendering(walk_path, walk_clip, tmp_path):
    # Once LinAlgError inside the renderer (exit 1): the check comes before the camera.
    asf_path, name = _copy_walk(walk_path, walk_clip, tmp_path)
    asf = asf_path.read_text().splitlines()
    first = next(i for i, line in enumerate(asf) if line.split()[:1] == ["length"] and i > 10)
    asf[first] = "     length 900000"  # 51 km: the reader takes it (under 100 km), the stage check does not
    asf_path.write_text("\n".join(asf) + "\n")
    (tmp_path / name).write_bytes(walk_path.read_bytes())
    proc = run_cli("render", tmp_path / name, "-o", tmp_path / "s.png", "--scene", "thumbnail")
    assert proc.returncode == 2, proc.stderr
    _one_error_line(proc.stderr.splitlines(), "kinematics:", "at frame 0")
    assert not (tmp_path / "s.png").exists()


def test_no_numpy_warning_reaches_stderr(walk_path, walk_clip, tmp_path):
    # Warnings as errors in the child: any RuntimeWarning left unsilenced would be exit 1.
    asf, _ = _copy_walk(walk_path, walk_clip, tmp_path)
    good, bad = f"{asf.stem}_01.amc", f"{asf.stem}_02.amc"
    cases = {good: 0, bad: 2}
    (tmp_path / good).write_bytes(walk_path.read_bytes())
    _mutated_amc(walk_path, tmp_path / bad, 5, "root", 1, "1e308")
    for name, status in cases.items():
        proc = run_cli("features", tmp_path / name, "-o", tmp_path / "f.csv",
                       env={"PYTHONWARNINGS": "error::RuntimeWarning"})
        assert proc.returncode == status, proc.stderr
        assert "Warning" not in proc.stderr and len(proc.stderr.splitlines()) == status // 2


def test_stage_checks_name_stage_and_first_bad_frame(walk_poses, walk_features, walk_analysis):
    from dataclasses import replace

    pos = walk_poses.positions.copy()
    pos[12, walk_poses.landmarks["lhand"]] = np.nan
    pos[30, 0] = np.inf
    with pytest.raises(NumericError, match=r"kinematics: non-finite position at frame 12 \(point lhand\)") as e:
        pipeline.check_poses(replace(walk_poses, positions=pos))
    assert e.value.stage == "kinematics" and e.value.frame == 12 and e.value.exit_code == 2
    vals = walk_features.values.copy()
    vals[7, 3] = np.nan
    with pytest.raises(NumericError, match=r"features: non-finite value at frame 7 \(feature "):
        pipeline.check_features(replace(walk_features, values=vals), "x.amc")
    score = np.array(walk_analysis.selection.score, dtype=float)
    score[5] = np.nan
    with pytest.raises(NumericError, match="selection: non-finite smoothed score at frame 5"):
        pipeline.check_selection(replace(walk_analysis.selection, score=score), walk_analysis.clip.n_frames)
    # The real stages pass their own checks.
    pipeline.check_poses(walk_poses)
    pipeline.check_features(walk_features)
    pipeline.check_selection(walk_analysis.selection, walk_analysis.clip.n_frames)


def test_repeated_warnings_are_summarised(capsys):
    class Clip:
        warnings = tuple(f"bone{i}: not in the AMC file, held at its rest pose" for i in range(10_000))

    cli._warn(Clip())
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 11 and err[0].startswith("kaihara-kf: warning: bone0:")
    assert err[-1] == "kaihara-kf: warning: ... and 9990 more warnings like these"


def test_errors_name_the_flag_that_fixes_them(cmu_bvh_dir, cmu_dir, tmp_path, capsys):
    """The library's messages are neutral; the CLI says the option that fixes them as its flag."""
    bvh = tmp_path / "walk.bvh"
    bvh.write_bytes(re.sub(rb"Frame Time:[ \t]*[0-9.eE+-]+", b"Frame Time: 0", (cmu_bvh_dir / "16_15.bvh").read_bytes()))
    _, _, err = _main(capsys, "select", bvh)
    assert _one_error_line(err).endswith("Frame Time: 0; give the frame rate (--fps)")
    code, _, err = _main(capsys, "select", bvh, "--fps", "0")  # about the value given: the flag leads
    assert code == 2 and _one_error_line(err) == ("kaihara-kf: error: --fps: must be from 1 to 10000, got 0 "
                                                  "(see kaihara-kf select --help)")
    (tmp_path / "77_01.amc").write_bytes((cmu_dir / "02_01.amc").read_bytes())
    _, _, err = _main(capsys, "select", tmp_path / "77_01.amc")
    assert _one_error_line(err).endswith("name its .asf skeleton (--skeleton)")
