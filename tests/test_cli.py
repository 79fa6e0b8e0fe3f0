"""The core CLI commands through a subprocess, on the real clips."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest


def kk(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "kaihara_kf", *map(str, args)], capture_output=True, text=True, cwd=cwd)


def test_select_json_on_every_clip(cmu_dir):
    for amc in sorted(cmu_dir.glob("*.amc")):
        proc = kk("select", amc, "--json")
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout)
        assert {"frames", "fps", "keyframes", "uniform", "params"} <= set(out)
        assert out["fps"] == 120.0
        ks = out["keyframes"]
        assert ks == sorted(ks) and 0 <= ks[0] and ks[-1] < out["frames"]
        assert len(out["uniform"]) == len(ks)


def test_select_options(cmu_dir):
    out = json.loads(kk("select", cmu_dir / "02_01.amc", "--json", "--count", "6", "--delta", "10",
                        "--gamma", "8", "--fps", "60").stdout)
    assert len(out["keyframes"]) == 6 and out["fps"] == 60.0
    assert out["params"]["delta_frames"] == 10 and out["params"]["gamma_frames"] == 8
    text = kk("select", cmu_dir / "02_01.amc", "--count", "3")
    assert text.returncode == 0 and len(text.stdout.strip().splitlines()) == 4


def test_explicit_skeleton(cmu_dir, tmp_path):
    (tmp_path / "walk.amc").write_bytes((cmu_dir / "02_01.amc").read_bytes())
    proc = kk("select", tmp_path / "walk.amc", "--skeleton", cmu_dir / "02.asf", "--json")
    assert proc.returncode == 0, proc.stderr
    missing = kk("select", tmp_path / "walk.amc", "--json")
    assert missing.returncode == 2 and "walk.asf not found" in missing.stderr and "--skeleton" in missing.stderr


def test_positions_npz_and_csv_match_reference(cmu_dir, reference_dir, tmp_path):
    assert kk("positions", cmu_dir / "02_01.amc", "-o", tmp_path / "p.npz").returncode == 0
    got = np.load(tmp_path / "p.npz")
    ref = np.load(reference_dir / "02_01_positions.npz")
    names = list(got["joint_names"])
    assert names[0] == "root"
    idx = [names.index(n) for n in ref["joint_names"]]
    assert np.abs(got["positions"][:, idx] - ref["positions_m"]).max() < 1e-3
    assert kk("positions", cmu_dir / "02_01.amc", "-o", tmp_path / "p.csv").returncode == 0
    table = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1)
    assert table.shape == (343, 1 + 3 * len(names))
    np.testing.assert_allclose(table[:, 1:].reshape(343, -1, 3), got["positions"], atol=1e-6)


def test_features_csv(cmu_dir, tmp_path):
    assert kk("features", cmu_dir / "13_39.amc", "-o", tmp_path / "f.csv").returncode == 0
    lines = (tmp_path / "f.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:2] == ["frame", "time_s"] and len(header) == 19 and "lfoot_height" in header
    assert len(lines) == 352


@pytest.mark.parametrize("args, fragment", [
    (["select", "nope.amc"], "no such file"),
    (["select", "x.fbx"], "unknown motion format"),
    (["select", "{cmu}/02_01.amc", "--count", "0"], "must be at least 1"),
])
def test_bad_arguments_exit_2(args, fragment, cmu_dir):
    proc = kk(*[a.format(cmu=cmu_dir) for a in args])
    assert proc.returncode == 2 and fragment in proc.stderr and "Traceback" not in proc.stderr


def test_version_and_help():
    assert kk("--version").stdout.startswith("kaihara-kf ")
    assert kk("--help").returncode == 0
