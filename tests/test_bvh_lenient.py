"""What other BVH readers accept, read here too, with one warning (issue 28), on small files
written by ``tests/_bvh_synth.py``: a first node written ``JOINT`` (Mixamo T-pose exports),
vendor keywords in HIERARCHY (Kinect v2's ``ROT x y z w`` after each OFFSET). And what
protects the user is still refused: typos of keywords, stray numbers, truncation, wrong
column counts.
"""

from __future__ import annotations

import numpy as np
import pytest

import _bvh_synth as S
from conftest import run_cli
from kaihara_kf.errors import BvhError
from kaihara_kf.io import read_motion_bytes
from kaihara_kf.kinematics import forward_kinematics


def _read(data: bytes, name: str = "clip.bvh"):
    return read_motion_bytes(data, name)


def _hierarchy_notes(clip) -> list[str]:
    return [w for w in clip.warnings if "landmarks by" not in w]


def test_first_node_written_joint_is_the_root_with_one_warning():
    plain = _read(S.humanoid_bvh(prefix="Beta:"))
    joint = _read(S.humanoid_bvh(first="JOINT", prefix="Beta:"))
    assert _hierarchy_notes(plain) == []
    assert _hierarchy_notes(joint) == ["clip.bvh: line 2: the first node is written 'JOINT Beta:SpineBase', "
                                       "not 'ROOT'; read as the root, as other BVH readers do"]
    assert joint.skeleton.names == plain.skeleton.names and joint.skeleton.parents[0] == -1
    np.testing.assert_array_equal(forward_kinematics(joint).positions, forward_kinematics(plain).positions)


def test_a_second_top_level_node_is_still_refused():
    text = S.humanoid_bvh(first="JOINT").decode()
    second = text.replace("MOTION", "JOINT Extra\n{\n\tOFFSET 0 0 0\n}\nMOTION")
    with pytest.raises(BvhError, match=r"JOINT 'Extra' outside the ROOT's braces"):
        _read(second.encode())
    second_root = text.replace("JOINT SpineBase", "ROOT SpineBase").replace("MOTION", "ROOT Extra\n{\nMOTION")
    with pytest.raises(BvhError, match="a second ROOT"):
        _read(second_root.encode())


def test_rot_lines_are_ignored_with_one_warning_and_leave_the_pose_as_written():
    """Kinect v2's ``ROT x y z w``: one warning naming the first line, and the positions are
    exactly those of the file without the lines (the pose is OFFSETs + CHANNELS, as in every
    BVH reader; applying ROT as a rest rotation would turn each joint's children away from
    where its OFFSETs put them)."""
    data = S.humanoid_bvh(after_offset=S.rot_line())
    first = data.decode().splitlines().index(next(l for l in data.decode().splitlines() if "ROT" in l)) + 1
    clip, plain = _read(data, "kinect.bvh"), _read(S.humanoid_bvh(), "kinect.bvh")
    notes = _hierarchy_notes(clip)
    assert notes == [f"kinect.bvh: line {first}: unknown keyword 'ROT' in HIERARCHY, 26 lines ignored as other "
                     "BVH readers do (the pose comes from OFFSET and CHANNELS)"]
    np.testing.assert_array_equal(forward_kinematics(clip).positions, forward_kinematics(plain).positions)
    assert clip.skeleton.landmarks == plain.skeleton.landmarks


def test_rot_before_channels_or_in_end_sites_reads_the_same():
    text = S.humanoid_bvh(after_offset=S.rot_line()).decode()
    # ROT after CHANNELS instead of before it: move each ROT line one down.
    lines = text.splitlines()
    for i in range(len(lines) - 1):
        if lines[i].strip().startswith("ROT") and lines[i + 1].strip().startswith("CHANNELS"):
            lines[i], lines[i + 1] = lines[i + 1], lines[i]
    moved = _read(("\n".join(lines) + "\n").encode())
    np.testing.assert_array_equal(moved.values, _read(text.encode()).values)


def test_several_unknown_keywords_are_one_warning_listing_each():
    rot = S.rot_line()

    def two(name):
        return rot(name) if name != "Head" else "SCALE 1 1 1"
    clip = _read(S.humanoid_bvh(after_offset=two))
    notes = _hierarchy_notes(clip)
    assert len(notes) == 1
    assert "unknown keywords 'ROT', 'SCALE' (line " in notes[0] and "26 lines ignored" in notes[0]


def test_cli_prints_the_warning_once_not_per_joint(tmp_path):
    path = tmp_path / "kinect.bvh"
    path.write_bytes(S.humanoid_bvh(first="JOINT", after_offset=S.rot_line()))
    proc = run_cli("select", path, "--json")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert sum("unknown keyword 'ROT'" in l for l in lines) == 1
    assert sum("written 'JOINT SpineBase'" in l for l in lines) == 1
    assert len(lines) == 3  # those two and the guessed unit / up axis


@pytest.mark.parametrize("line, message", [
    ("OFSET 0 -40 0", r"unexpected 'OFSET' in HIERARCHY \(a misspelled OFFSET\?\)"),
    ("CHANELS 3 Zrotation Xrotation Yrotation", r"unexpected 'CHANELS' in HIERARCHY \(a misspelled CHANNELS\?\)"),
    ("JIONT Extra", r"unexpected 'JIONT' in HIERARCHY \(a misspelled JOINT\?\)"),
    ("0.5 0.25 1", r"unexpected '0\.5' in HIERARCHY"),
    ("Frames: 10", r"unexpected 'Frames:' in HIERARCHY"),
])
def test_what_could_be_a_typo_or_junk_is_still_refused_with_its_line(line, message):
    lines = S.humanoid_bvh().decode().splitlines()
    at = lines.index(next(l for l in lines if l.strip().startswith("JOINT KneeLeft"))) + 3  # after its OFFSET
    lines.insert(at, "\t\t\t" + line)
    with pytest.raises(BvhError, match=rf"^clip\.bvh:{at + 1}: {message}"):
        _read(("\n".join(lines) + "\n").encode())


def test_an_ignored_line_where_the_offset_should_be_is_named():
    text = S.humanoid_bvh().decode().replace("JOINT Neck\n\t\t\t{\n\t\t\t\tOFFSET 0.0000 6.0000 0.0000",
                                             "JOINT Neck\n\t\t\t{\n\t\t\t\tPOSITION 0 6 0")
    with pytest.raises(BvhError, match=r"joint 'Neck' \(line \d+\) has no OFFSET \(the 'POSITION' on line \d+ "
                                       r"is no BVH keyword\)"):
        _read(text.encode())


def test_refusals_that_protect_the_user_stay(tmp_path):
    data = S.humanoid_bvh(after_offset=S.rot_line())
    text = data.decode()
    with pytest.raises(BvhError, match="truncated hierarchy"):
        _read(text[:text.index("JOINT HipLeft")].encode())
    rows = text.splitlines()
    rows[-1] = rows[-1] + " 0.5"  # one column too many
    with pytest.raises(BvhError, match=r"has 67 values; the hierarchy declares 66 channels"):
        _read(("\n".join(rows) + "\n").encode())
    with pytest.raises(BvhError, match=r"file ends after 119 of the 120 frames"):
        _read(("\n".join(text.splitlines()[:-1]) + "\n").encode())
    with pytest.raises(BvhError, match="OFFSET: values must be finite"):
        _read(text.replace("OFFSET 0.0000 26.0000 0.0000", "OFFSET 0 inf 0").encode())


# --- no unit gives a human height (the Kinect v2 giant) ----------------------------------

def _height_warnings(clip) -> list[str]:
    return [w for w in clip.warnings if "human height" in w or "m tall in" in w]


def test_a_skeleton_that_never_stands_and_fits_no_unit_is_said_so_and_drawn_as_a_person():
    # Kinect v2 layout, ROT lines, every bone along its own axis, 3.5 m tall were it millimetres.
    data = S.humanoid_bvh(after_offset=S.rot_line(), along_bones=True, scale=31.0)
    clip = _read(data, "kinect.bvh")
    assert _height_warnings(clip) == [
        "kinect.bvh: no length unit gives a human height (3.50 m in millimetres is the nearest); likely cause: "
        "the skeleton never stands upright in the file (no pose has its legs below its spine), so its height "
        "is measured along its bones; its ROT lines, which BVH readers ignore, may hold the rest orientation "
        "its exporter meant; drawn 1.70 m tall instead (0.000486 m per file unit): give the length unit if "
        "you know it"]
    assert clip.skeleton.length_to_metres == pytest.approx(1.70 / 3500.0, rel=0.01)


def test_an_upright_body_in_no_known_unit_names_the_unit_as_the_cause():
    clip = _read(S.humanoid_bvh(scale=35.0), "big.bvh")  # 6.2 m were it millimetres, 62 m in cm
    [warning] = _height_warnings(clip)
    assert warning.startswith("big.bvh: no length unit gives a human height (6.15 m in millimetres is the "
                              "nearest); likely cause: the file's length unit is none of m, dm, cm, mm, in or CMU's")
    pos = forward_kinematics(clip).positions
    extent = pos[:, clip.skeleton.body, 1].max(axis=1) - pos[:, clip.skeleton.body, 1].min(axis=1)
    assert 1.6 <= extent.max() <= 1.8  # a person, not a giant


def test_a_unit_the_user_gives_is_kept_and_the_giant_is_named():
    from kaihara_kf.io import ReadOptions

    data = S.humanoid_bvh(after_offset=S.rot_line(), along_bones=True, scale=31.0)
    clip = read_motion_bytes(data, "kinect.bvh", options=ReadOptions(unit="mm"))
    assert clip.skeleton.length_to_metres == 0.001
    assert _height_warnings(clip) == ["kinect.bvh: skeleton would be 3.50 m tall in millimetres; check the unit option"]


@pytest.mark.parametrize("scale, unit", [(1.0, "cm"), (10.0, "mm"), (0.01, "m"), (0.1, "dm")])
def test_bodies_a_unit_fits_keep_their_unit(scale, unit):
    from kaihara_kf.options import UNITS

    clip = _read(S.humanoid_bvh(scale=scale))
    assert clip.skeleton.length_to_metres == UNITS[unit] and _height_warnings(clip) == []
