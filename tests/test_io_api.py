"""The bytes-in reader API: the format table, read_motion_bytes, the companion-skeleton rule."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from conftest import run_cli
from kaihara_kf.errors import AmcError, BvhError, InputError, UsageError
from kaihara_kf.io import (FORMATS, MOTION_SUFFIXES, ReadLimitError, ReadOptions, companion_skeletons,
                           find_skeleton, read_motion, read_motion_bytes)

REPO = Path(__file__).resolve().parent.parent


def test_format_table_is_the_one_list_of_suffixes():
    assert MOTION_SUFFIXES == tuple(FORMATS) == (".amc", ".bvh")
    assert FORMATS[".amc"].needs_skeleton and FORMATS[".amc"].skeleton_suffix == ".asf"
    assert not FORMATS[".bvh"].needs_skeleton


def test_bytes_and_path_readers_agree(cmu_dir, cmu_bvh_dir):
    a = read_motion(cmu_dir / "02_01.amc")
    b = read_motion_bytes((cmu_dir / "02_01.amc").read_bytes(), "02_01.amc",
                          skeleton=(cmu_dir / "02.asf").read_bytes(), skeleton_name="02.asf")
    np.testing.assert_array_equal(a.values, b.values)
    assert a.skeleton.names == b.skeleton.names and b.source == "02_01.amc"
    c = read_motion(cmu_bvh_dir / "16_15.bvh")
    d = read_motion_bytes((cmu_bvh_dir / "16_15.bvh").read_bytes(), "upload.BVH")
    np.testing.assert_array_equal(c.values, d.values)
    assert c.skeleton.landmarks == d.skeleton.landmarks and c.fps == d.fps


def test_bytes_reader_errors_name_the_given_name(cmu_dir):
    amc = (cmu_dir / "02_01.amc").read_bytes().replace(b"lfemur ", b"lfemurx ", 1)
    with pytest.raises(AmcError, match=r"^clip\.amc:\d+: unknown bone 'lfemurx' \(not in subject\.asf\)$"):
        read_motion_bytes(amc, "clip.amc", skeleton=(cmu_dir / "02.asf").read_bytes(), skeleton_name="subject.asf")
    with pytest.raises(UsageError, match=r"clip\.amc: a \.amc motion needs its \.asf skeleton"):
        read_motion_bytes(amc, "clip.amc")
    with pytest.raises(UsageError, match="carries its own skeleton"):
        read_motion_bytes(b"HIERARCHY\n", "x.bvh", skeleton=b"")
    with pytest.raises(UsageError, match=r"x\.c3d: unknown motion format '\.c3d'; known: \.amc, \.bvh"):
        read_motion_bytes(b"", "x.c3d")
    with pytest.raises(BvhError, match=r"^x\.bvh:1: not a BVH file"):
        read_motion_bytes(b"hello\n", "dir/x.bvh")


def test_companion_rule_tries_every_prefix_then_the_only_asf(tmp_path):
    hdm = tmp_path / "HDM_bd_hopBothLegs1hops_001_120.amc"
    assert [p.name for p in companion_skeletons(hdm)] == [
        "HDM_bd_hopBothLegs1hops_001_120.asf", "HDM_bd_hopBothLegs1hops_001.asf",
        "HDM_bd_hopBothLegs1hops.asf", "HDM_bd.asf", "HDM.asf"]
    (tmp_path / "HDM_bd.asf").write_text("x")
    (tmp_path / "HDM.asf").write_text("x")
    assert find_skeleton(hdm) == tmp_path / "HDM_bd.asf"
    # No prefix matches: the folder's only .asf, whatever its name.
    other = tmp_path / "other"
    other.mkdir()
    (other / "actor.asf").write_text("x")
    assert companion_skeletons(other / "walk_03.amc")[-1] == other / "actor.asf"
    assert find_skeleton(other / "walk_03.amc") == other / "actor.asf"
    (other / "second.asf").write_text("x")  # two candidates: no guess
    with pytest.raises(UsageError, match=r"walk_03\.amc: no skeleton given; walk_03\.asf or walk\.asf not found in .*other, and the folder has 2 \.asf files \(actor\.asf, second\.asf\), so none is assumed; name its \.asf skeleton$") as info:
        find_skeleton(other / "walk_03.amc")
    assert info.value.option == "skeleton"
    assert companion_skeletons(tmp_path / "x.bvh") == []


def test_hdm05_reads_with_no_flags(cmu_dir):
    folder = cmu_dir.parent / "external" / "hdm05"  # beside the CMU data, wherever ../shared is
    assert folder.is_dir(), folder
    latin1 = folder / "HDM_bd_hopBothLegs1hops_001_120.amc"
    assert b"\xfc" in latin1.read_bytes()[:200]  # the Latin-1 'ü' in the first comment
    clip = read_motion(latin1)
    assert clip.values.shape == (82, 62) and clip.fps == 120.0
    assert Path(clip.skeleton.source).name == "HDM_bd.asf"
    assert read_motion(folder / "HDM_mm_squat1Reps_037_120.amc").values.shape == (189, 62)


# --- only regular files, never blocking -------------------------------------------------

def test_fifo_is_named_and_never_opened(tmp_path, cmu_dir):
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    with pytest.raises(UsageError, match=r"pipe\.bvh: is a FIFO \(named pipe\), not a regular file"):
        read_motion(fifo)
    shutil.copy(cmu_dir / "02_01.amc", tmp_path / "02_01.amc")
    os.mkfifo(tmp_path / "02.asf")
    with pytest.raises(UsageError, match=r"02_01\.amc: no skeleton given; 02_01\.asf or 02\.asf \(02\.asf: not a regular file\) not found in .*, and the folder has no \.asf file"):
        read_motion(tmp_path / "02_01.amc")  # a FIFO is not a skeleton
    with pytest.raises(UsageError, match=r"02\.asf: is a FIFO"):
        read_motion(tmp_path / "02_01.amc", tmp_path / "02.asf")


def test_cli_on_fifo_exits_2_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    proc = run_cli("select", fifo, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"kaihara-kf: error: {fifo}: is a FIFO (named pipe), "
                                                "not a regular file; give a motion file"]


def test_device_and_directory_are_named(tmp_path):
    link = tmp_path / "zero.bvh"
    link.symlink_to("/dev/zero")
    with pytest.raises(UsageError, match=r"zero\.bvh: is a character device, not a regular file"):
        read_motion(link)
    folder = tmp_path / "folder.bvh"
    folder.mkdir()
    with pytest.raises(UsageError, match=r"folder\.bvh: is a directory, not a regular file"):
        read_motion(folder)
    with pytest.raises(UsageError, match=r"missing\.bvh: no such file$"):
        read_motion(tmp_path / "missing.bvh")


# --- limits ------------------------------------------------------------------------------

def test_max_bytes_refuses_before_parsing(cmu_dir, cmu_bvh_dir):
    size = (cmu_bvh_dir / "16_15.bvh").stat().st_size
    with pytest.raises(ReadLimitError, match=rf"^16_15\.bvh: {size} bytes is over the read limit of 1000 bytes$"):
        read_motion(cmu_bvh_dir / "16_15.bvh", options=ReadOptions(max_bytes=1000))
    assert read_motion(cmu_bvh_dir / "16_15.bvh", options=ReadOptions(max_bytes=size)).n_frames == 471
    asf = (cmu_dir / "02.asf").read_bytes()
    with pytest.raises(ReadLimitError, match=r"^02\.asf: \d+ bytes is over"):
        read_motion_bytes(b"1\n", "02_01.amc", skeleton=asf, skeleton_name="02.asf",
                          options=ReadOptions(max_bytes=len(asf) - 1))
    assert issubclass(ReadLimitError, InputError)


def test_mapping_fifo_is_refused_not_waited_on(tmp_path, cmu_bvh_dir):
    from kaihara_kf.errors import MappingError

    fifo = tmp_path / "m.toml"
    os.mkfifo(fifo)
    with pytest.raises(MappingError, match=r"^m\.toml: cannot read mapping file: is a FIFO \(named pipe\)"):
        read_motion(cmu_bvh_dir / "16_15.bvh", options=ReadOptions(mapping=str(fifo)))
