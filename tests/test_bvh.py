"""BVH reader: the CMU conversions in ../shared/data/cmu-bvh, rewritten and broken copies."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import run_cli
from kaihara_kf.errors import BvhError, MappingError, UsageError
from kaihara_kf.options import describe
from kaihara_kf.io import ReadOptions, read_motion
from kaihara_kf.io.bvh import parse, read
from kaihara_kf.kinematics import forward_kinematics
from kaihara_kf.model import LANDMARKS
from kaihara_kf.rotations import euler_to_matrix, matrix_to_euler

_TOKEN = {"tx": "Xposition", "ty": "Yposition", "tz": "Zposition",
          "rx": "Xrotation", "ry": "Yrotation", "rz": "Zrotation"}


# --- helpers ------------------------------------------------------------------

def write_bvh(parsed, channels=None, values=None, offsets=None, frame_time="0.00833333", nl="\n") -> str:
    """BVH text for a parsed file with (optionally) new channels/values/offsets."""
    channels = parsed.channels if channels is None else channels
    values = parsed.values if values is None else values
    offsets = parsed.offsets if offsets is None else offsets
    children = [[] for _ in parsed.names]
    for p, parent in enumerate(parsed.parents):
        if parent >= 0:
            children[parent].append(p)
    out = ["HIERARCHY"]

    def emit(p, depth):
        pad = "\t" * depth
        if parsed.is_end[p]:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {parsed.names[p]}")
        out.append(pad + "{")
        out.append(f"{pad}\tOFFSET " + " ".join(repr(float(v)) for v in offsets[p]))
        if not parsed.is_end[p]:
            out.append(f"{pad}\tCHANNELS {len(channels[p])} " + " ".join(_TOKEN[c] for c in channels[p]))
        for c in children[p]:
            emit(c, depth + 1)
        out.append(pad + "}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {values.shape[0]}", f"Frame Time: {frame_time}"]
    out += [" ".join(repr(float(v)) for v in row) for row in values]
    return nl.join(out) + nl


def _bvh_matrix(angles_deg, chans):
    """M = R(c1) R(c2) R(c3) for file-order angles (F, 3) and channel letters."""
    order = "".join(c[1] for c in chans)[::-1].upper()
    return euler_to_matrix(np.radians(angles_deg[:, ::-1]), order)


def _bvh_angles(M, chans):
    order = "".join(c[1] for c in chans)[::-1].upper()
    return np.degrees(matrix_to_euler(M, order))[:, ::-1]


def _positions(path, **options):
    return forward_kinematics(read(Path(path), None, ReadOptions(**options))).positions


@pytest.fixture(scope="module")
def parsed_16_15(cmu_bvh_dir):
    parsed, _ = parse((cmu_bvh_dir / "16_15.bvh").read_bytes(), "16_15.bvh")
    return parsed


# --- the real files -----------------------------------------------------------

@pytest.mark.parametrize("name, frames, channels, family, unit", [
    ("02_01", 343, 96, "CMU BVH conversion", "CMU ASF units"),
    ("05_06", 885, 96, "CMU BVH conversion", "CMU ASF units"),
    ("16_15", 471, 90, "CMU ASF names at BVH joints", "centimetres"),
])
def test_cmu_bvh_files_load(cmu_bvh_dir, name, frames, channels, family, unit):
    clip = read_motion(cmu_bvh_dir / f"{name}.bvh")
    sk = clip.skeleton
    assert clip.values.shape == (frames, channels)
    assert clip.fps == 120.0  # Frame Time 0.008333 is 120 fps to 6 decimals
    assert sk.convention == "bvh" and sk.up == "y"
    assert set(sk.landmarks) == set(LANDMARKS)
    assert len(set(sk.names)) == len(sk.names)
    assert all(sk.parents[p] < p for p in range(1, sk.n_points))
    note = clip.warnings[0]
    assert family in note and unit in note and "y-up" in note and "the unit/up options override" in note
    # A standing adult, feet near the floor.
    pos = forward_kinematics(clip).positions
    height = np.median(pos[:, sk.landmarks["head"], 1] - pos[:, sk.landmarks["lfoot"], 1])
    assert 1.2 < height < 2.0


def test_landmarks_are_points_not_names(cmu_bvh_dir):
    """SPEC §6: CMU names mean bone ends, BVH joints are bone starts."""
    expected = {
        "02_01": {"root": "Hips", "lfoot": "LeftToeBase", "ltoes": "LeftToeBase_end", "head": "Head_end",
                  "lhand": "LeftHandIndex1", "lclavicle": "LeftArm", "lhipjoint": "LeftUpLeg",
                  "thorax": "Neck"},
        "16_15": {"root": "root", "lfoot": "ltoes", "ltoes": "ltoes_end", "head": "head_end",
                  "lhand": "lfingers", "lclavicle": "lhumerus", "lhipjoint": "lfemur",
                  "thorax": "lowerneck", "thorax_start": "thorax"},
    }
    for name, want in expected.items():
        sk = read_motion(cmu_bvh_dir / f"{name}.bvh").skeleton
        got = {lm: sk.names[i] for lm, i in sk.landmarks.items()}
        assert {k: got[k] for k in want} == want


def test_zero_length_thorax_is_lengthened(cmu_bvh_dir):
    # 02_01.bvh's Neck sits on Spine1 (the converter dropped the thorax bone): the
    # raised/lowered plane still needs a direction, so thorax_start walks up to Spine.
    sk = read_motion(cmu_bvh_dir / "02_01.bvh").skeleton
    assert sk.names[sk.landmarks["thorax_start"]] == "Spine"
    assert any("ltoes" in w and "zero-length" in w for w in read_motion(cmu_bvh_dir / "02_01.bvh").warnings)


def test_16_15_matches_its_asf_amc(cmu_bvh_dir, cmu_dir):
    """Same trial, same skeleton (IMUSim's MotionBuilder conversion): landmarks within mm."""
    bvh = forward_kinematics(read_motion(cmu_bvh_dir / "16_15.bvh"))
    amc = forward_kinematics(read_motion(cmu_dir / "16_15.amc"))
    # The AMC's first two frames have the left arm at zero (a capture gap) that the
    # conversion smoothed over frames 0-7; compare from frame 8.
    for lm in LANDMARKS:
        d = np.linalg.norm(bvh.point(lm)[8:] - amc.point(lm)[8:], axis=1)
        assert np.median(d) < 0.006, lm
        assert d.max() < 0.03, lm


def _nearest(a, b):
    return np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :]).min(axis=1)


@pytest.mark.parametrize("name", ["02_01", "16_15"])
def test_keyframes_agree_with_asf_amc(cmu_bvh_dir, cmu_dir, name):
    from kaihara_kf.pipeline import analyze_file

    # The thresholds below were measured with the paper's method; pin it (the default may change).
    amc = analyze_file(cmu_dir / f"{name}.amc", method="kaihara").selection
    bvh = analyze_file(cmu_bvh_dir / f"{name}.bvh", count=amc.count, method="kaihara").selection
    d = _nearest(amc.keyframes, bvh.keyframes)
    # Measured: 02_01 (retargeted onto subject 01) median 1, max 9 frames; 16_15 max 1.
    assert np.median(d) <= 2
    assert np.mean(d <= 3) >= 0.8
    assert d.max() <= (12 if name == "02_01" else 3)


def test_line_endings_do_not_matter(tmp_path, cmu_bvh_dir):
    raw = (cmu_bvh_dir / "16_15.bvh").read_bytes()
    assert b"\r\n" not in raw
    ref = read(cmu_bvh_dir / "16_15.bvh").values
    for nl in (b"\r\n", b"\r"):
        path = tmp_path / "x.bvh"
        path.write_bytes(raw.replace(b"\n", nl))
        np.testing.assert_array_equal(read(path).values, ref)
    crlf = read(cmu_bvh_dir / "02_01.bvh")  # CRLF in the wild
    assert crlf.values.shape == (343, 96)


def test_frame_rate_from_frame_time_and_override(tmp_path, parsed_16_15):
    path = tmp_path / "x.bvh"
    path.write_text(write_bvh(parsed_16_15, values=parsed_16_15.values[:20], frame_time="0.04"))
    assert read(path).fps == 25.0
    assert read(path, None, ReadOptions(fps=60)).fps == 60.0
    path.write_text(write_bvh(parsed_16_15, values=parsed_16_15.values[:20], frame_time="0.0123"))
    assert read(path).fps == pytest.approx(1 / 0.0123)


# --- rewrites that must not change the positions ------------------------------

@st.composite
def _orders(draw, channels):
    """A new channel tuple per joint: rotations permuted, translations interleaved anywhere."""
    out = []
    for chans in channels:
        rot = [c for c in chans if c[0] == "r"]
        trans = [c for c in chans if c[0] == "t"]
        if len(rot) == 3:
            rot = list(draw(st.permutations(rot)))
        new = rot
        for t in draw(st.permutations(trans)) if trans else []:
            new.insert(draw(st.integers(0, len(new))), t)
        out.append(tuple(new))
    return out


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_channel_order_rewrite_keeps_positions(tmp_path_factory, parsed_16_15, data):
    parsed = parsed_16_15
    values = parsed.values[::12]  # 40 frames over the whole walk
    new_channels = data.draw(_orders(parsed.channels))
    old_sl, start = [], 0
    for chans in parsed.channels:
        old_sl.append(slice(start, start + len(chans)))
        start += len(chans)
    new_values = np.empty_like(values)
    col = 0
    for p, (old, new) in enumerate(zip(parsed.channels, new_channels)):
        block = values[:, old_sl[p]]
        rot_old = [c for c in old if c[0] == "r"]
        rot_new = [c for c in new if c[0] == "r"]
        by_name = {c: block[:, i] for i, c in enumerate(old)}
        if rot_old:
            M = _bvh_matrix(np.stack([by_name[c] for c in rot_old], axis=1), rot_old)
            angles = _bvh_angles(M, rot_new)
            by_name.update({c: angles[:, i] for i, c in enumerate(rot_new)})
        for c in new:
            new_values[:, col] = by_name[c]
            col += 1
    folder = tmp_path_factory.mktemp("rewrite")
    a, b = folder / "orig.bvh", folder / "rewritten.bvh"
    a.write_text(write_bvh(parsed, values=values))
    b.write_text(write_bvh(parsed, channels=new_channels, values=new_values))
    assert read(b).skeleton.channels == tuple(new_channels)
    np.testing.assert_allclose(_positions(b), _positions(a), atol=1e-6, rtol=0)


def test_z_up_file_is_detected_and_turned_upright(tmp_path, parsed_16_15):
    parsed = parsed_16_15
    values = parsed.values[::10].copy()
    root = parsed.channels[0]
    rot = [i for i, c in enumerate(root) if c[0] == "r"]
    trans = [root.index(c) for c in ("tx", "ty", "tz")]
    Q = euler_to_matrix(np.radians([90.0]), "X")  # +y -> +z
    M = _bvh_matrix(values[:, rot], [root[i] for i in rot])
    values[:, rot] = _bvh_angles(Q @ M, [root[i] for i in rot])
    values[:, trans] = values[:, trans] @ Q.T
    offsets = parsed.offsets.copy()
    offsets[0] = Q @ offsets[0]
    y_up, z_up = tmp_path / "y.bvh", tmp_path / "z.bvh"
    y_up.write_text(write_bvh(parsed, values=parsed.values[::10]))
    z_up.write_text(write_bvh(parsed, values=values, offsets=offsets))
    clip = read(z_up)
    assert clip.skeleton.up == "z" and "z-up" in clip.warnings[0]
    np.testing.assert_allclose(_positions(z_up), _positions(y_up), atol=1e-6, rtol=0)
    forced = _positions(z_up, up="y")  # --up overrides
    assert np.abs(forced - _positions(y_up)).max() > 0.5


@pytest.mark.parametrize("scale, unit, word", [(0.01, "m", "metres"), (1 / 2.54, "in", "inches"),
                                               (10.0, "mm", "millimetres")])
def test_unit_is_guessed_from_height(tmp_path, parsed_16_15, scale, unit, word):
    parsed = parsed_16_15
    values = parsed.values[::10].copy()
    trans = [i for i, c in enumerate(parsed.channels[0]) if c[0] == "t"]
    values[:, trans] *= scale
    ref, path = tmp_path / "cm.bvh", tmp_path / f"{unit}.bvh"
    ref.write_text(write_bvh(parsed, values=parsed.values[::10]))
    path.write_text(write_bvh(parsed, values=values, offsets=parsed.offsets * scale))
    clip = read(path)
    height = re.search(r"height \d+\.\d+ m", read(ref).warnings[0]).group()
    assert word in clip.warnings[0] and height in clip.warnings[0]
    np.testing.assert_allclose(_positions(path), _positions(ref), atol=1e-6, rtol=0)
    # The unit option overrides the guess (and the note says so).
    forced = read(path, None, ReadOptions(unit="cm"))
    assert forced.skeleton.length_to_metres == 0.01
    assert not any("look like" in w for w in forced.warnings[:1])
    if unit != "in":  # 0.70 m tall is odd but possible; 17.7 m and 1.8 cm are not
        assert any("check the unit option" in w for w in forced.warnings)


def test_bad_unit_and_up_options(cmu_bvh_dir):
    # Neutral messages that start with the option's name, which each shell spells its way.
    for opts, name in ((ReadOptions(unit="furlong"), "unit"), (ReadOptions(unit=-1.0), "unit"),
                       (ReadOptions(up="x"), "up")):
        with pytest.raises(UsageError, match=f"^{name} ") as info:
            read(cmu_bvh_dir / "16_15.bvh", None, opts)
        assert info.value.option == name and "--" not in str(info.value)
        assert describe(info.value, "cli").startswith(f"--{name} ")
    assert read(cmu_bvh_dir / "16_15.bvh", None, ReadOptions(unit="0.01", up="y")).warnings == ()
    with pytest.raises(UsageError, match="carries its own skeleton") as info:
        read(cmu_bvh_dir / "16_15.bvh", cmu_bvh_dir / "16.asf")
    assert info.value.option == "skeleton" and describe(info.value, "cli").endswith("(--skeleton)")


# --- malformed files ------------------------------------------------------------

TINY = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT LeftUpLeg
\t{
\t\tOFFSET 10 -5 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT LeftLeg
\t\t{
\t\t\tOFFSET 0 -40 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tJOINT LeftFoot
\t\t\t{
\t\t\t\tOFFSET 0 -40 0
\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\tJOINT LeftToeBase
\t\t\t\t{
\t\t\t\t\tOFFSET 0 -5 12
\t\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\t\tEnd Site
\t\t\t\t\t{
\t\t\t\t\t\tOFFSET 0 0 6
\t\t\t\t\t}
\t\t\t\t}
\t\t\t}
\t\t}
\t}
@RIGHTLEG@
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Spine1
\t\t{
\t\t\tOFFSET 0 20 0
\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tJOINT Neck
\t\t\t{
\t\t\t\tOFFSET 0 20 0
\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\tJOINT Head
\t\t\t\t{
\t\t\t\t\tOFFSET 0 10 0
\t\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\t\tEnd Site
\t\t\t\t\t{
\t\t\t\t\t\tOFFSET 0 15 0
\t\t\t\t\t}
\t\t\t\t}
\t\t\t}
@LEFTARM@
@RIGHTARM@
\t\t}
\t}
}
MOTION
Frames: 4
Frame Time: 0.0333333
@ROWS@"""


def _arm(side, sign):
    return f"""\t\t\tJOINT {side}Shoulder
\t\t\t{{
\t\t\t\tOFFSET {sign * 3} 18 0
\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\tJOINT {side}Arm
\t\t\t\t{{
\t\t\t\t\tOFFSET {sign * 15} 0 0
\t\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\t\tJOINT {side}ForeArm
\t\t\t\t\t{{
\t\t\t\t\t\tOFFSET {sign * 30} 0 0
\t\t\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\t\t\tJOINT {side}Hand
\t\t\t\t\t\t{{
\t\t\t\t\t\t\tOFFSET {sign * 25} 0 0
\t\t\t\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\t\t\t\t\t\tEnd Site
\t\t\t\t\t\t\t{{
\t\t\t\t\t\t\t\tOFFSET {sign * 8} 0 0
\t\t\t\t\t\t\t}}
\t\t\t\t\t\t}}
\t\t\t\t\t}}
\t\t\t\t}}
\t\t\t}}"""


def tiny_bvh() -> str:
    """A small valid CMU-BVH-named file (cm), 4 frames; line numbers stable."""
    left_leg = TINY.split("\tJOINT LeftUpLeg\n", 1)[1].split("@RIGHTLEG@", 1)[0]
    right_leg = ("\tJOINT LeftUpLeg\n" + left_leg).replace("Left", "Right").replace("OFFSET 10 -5 0", "OFFSET -10 -5 0")
    text = TINY.replace("@RIGHTLEG@\n", right_leg).replace("@LEFTARM@", _arm("Left", 1)).replace(
        "@RIGHTARM@", _arm("Right", -1))
    n_channels = 6 + 3 * text.count("CHANNELS 3")
    rows = "\n".join(" ".join(["0", "90", "0"] + [str((r * 7 + c) % 11 - 5) for c in range(n_channels - 3)])
                     for r in range(4))
    return text.replace("@ROWS@", rows + "\n")


def _line_of(text, needle, nth=0):
    hits = [i + 1 for i, line in enumerate(text.split("\n")) if needle in line]
    return hits[nth]


def test_tiny_file_is_valid(tmp_path):
    path = tmp_path / "tiny.bvh"
    path.write_text(tiny_bvh())
    clip = read(path)
    assert clip.values.shape == (4, 66) and clip.fps == 30.0
    assert "centimetres" in clip.warnings[0]
    names = clip.skeleton.names
    assert names[clip.skeleton.landmarks["lhand"]] == "LeftHand_end"


def _first_row(text):
    return _line_of(text, "Frame Time") + 1


def _mutations():
    t = tiny_bvh()
    lines = t.split("\n")
    row1 = _first_row(t)  # 1-based line of frame 0

    def set_line(n, new):
        out = list(lines)
        out[n - 1] = new
        return "\n".join(out)

    def row(n):
        return lines[row1 - 1 + n]

    trunc = "\n".join(lines[:_line_of(t, "JOINT LeftFoot") + 3]) + "\n"
    yield "empty", b"", None, "empty file"
    yield "blank", b"  \n\n", None, "empty file"
    yield "not_bvh", b"hello world\n", 1, "expected 'HIERARCHY'"
    yield "truncated_hierarchy", trunc.encode(), trunc.count("\n"), "truncated hierarchy"
    yield "missing_motion", t.split("MOTION")[0].encode(), _line_of(t, "MOTION") - 1, "no MOTION"
    yield ("motion_inside_joint", t.replace("\t}\n}\nMOTION", "\t}\nMOTION").encode(),
           _line_of(t, "MOTION") - 1, "still open")
    yield ("too_few_frames", t.replace("Frames: 4", "Frames: 6").encode(), row1 + 4,
           "file ends after 4 of the 6 frames declared on line")
    yield ("short_row", set_line(row1 + 2, row(2).rsplit(" ", 1)[0]).encode(), row1 + 2, "frame 2 has 65 values; the hierarchy declares 66")
    yield ("long_row", set_line(row1 + 1, row(1) + " 7").encode(), row1 + 1, "frame 1 has 67 values")
    yield ("non_numeric", set_line(row1 + 3, row(3).replace(" 0 ", " abc ", 1)).encode(), row1 + 3, "'abc'")
    yield ("nan", set_line(row1 + 1, row(1).replace(" 90 ", " nan ", 1)).encode(), row1 + 1, "non-finite")
    yield ("inf", set_line(row1, row(0).replace(" 90 ", " -inf ", 1)).encode(), row1, "non-finite")
    yield ("underscore_number", set_line(row1, row(0).replace(" 90 ", " 9_0 ", 1)).encode(), row1, "'9_0'")
    ch = _line_of(t, "JOINT LeftLeg") + 3
    yield ("unknown_channel", set_line(ch, lines[ch - 1].replace("Xrotation", "Wrotation")).encode(), ch,
           "unknown channel 'Wrotation'")
    yield ("channels_count", set_line(ch, lines[ch - 1].replace("CHANNELS 3", "CHANNELS 4")).encode(), ch,
           "CHANNELS says 4 but names 3")
    yield ("channel_twice", set_line(ch, lines[ch - 1].replace("Yrotation", "Xrotation")).encode(), ch,
           "given twice")
    off = _line_of(t, "JOINT LeftLeg") + 2
    yield ("offset_two_numbers", set_line(off, "\t\t\tOFFSET 0 -40").encode(), off, "OFFSET needs 3 numbers")
    yield ("offset_text", set_line(off, "\t\t\tOFFSET 0 x 0").encode(), off, "expected numbers")
    junk = _line_of(t, "JOINT Spine1")
    yield ("nul_bytes", t.encode().replace(b"JOINT Spine1", b"JOINT Sp\x00\x01ine1"), junk, "binary data")
    dup = _line_of(t, "JOINT Spine1")
    yield ("duplicate_joint", t.replace("JOINT Spine1", "JOINT Spine").encode(), dup,
           "duplicate joint name 'Spine' (first on line")
    yield ("frames_text", t.replace("Frames: 4", "Frames: four").encode(), _line_of(t, "Frames:"),
           "whole number")
    yield ("frame_time_text", t.replace("Frame Time: 0.0333333", "Frame Time: fast").encode(),
           _line_of(t, "Frame Time"), "Frame Time must be a number")
    yield ("frame_time_zero", t.replace("Frame Time: 0.0333333", "Frame Time: 0").encode(),
           _line_of(t, "Frame Time"), "(--fps)")
    yield ("extra_brace", t.replace("MOTION", "}\nMOTION").encode(), _line_of(t, "MOTION"), "unbalanced '}'")
    yield ("stray_keyword", set_line(off, "\t\t\tOFSET 0 -40 0").encode(), off, "unexpected 'OFSET'")


MUTATIONS = list(_mutations())


@pytest.mark.parametrize("name, data, line, text", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_malformed_bvh(tmp_path, name, data, line, text):
    path = tmp_path / "bad.bvh"
    path.write_bytes(data)
    with pytest.raises(BvhError) as info:
        read(path)
    err = info.value
    assert err.line == line, str(err)
    assert text in describe(err, "cli")  # where an option fixes it, the CLI names it
    assert "\n" not in str(err) and "--" not in str(err)
    assert str(err).startswith("bad.bvh:" if line is None else f"bad.bvh:{line}: ")


def test_unknown_names_are_resolved_from_the_shape_and_a_mapping_overrides(tmp_path):
    path = tmp_path / "nohead.bvh"
    path.write_text(tiny_bvh().replace("JOINT Head", "JOINT Kopf"))
    clip = read(path)  # no naming family fits: the skeleton's shape decides
    assert clip.skeleton.names[clip.skeleton.landmarks["head"]] == "Kopf_end"
    assert any("skeleton's shape" in w for w in clip.warnings)
    toml = tmp_path / "kopf.toml"
    toml.write_text('[landmarks]\nhead = "Kopf"\n')
    clip = read(path, None, ReadOptions(mapping=str(toml)))
    assert clip.skeleton.names[clip.skeleton.landmarks["head"]] == "Kopf"


def test_unresolvable_skeleton_says_so_and_suggests_mapping(tmp_path):
    path = tmp_path / "flat.bvh"
    path.write_text(re.sub(r"OFFSET [-\d. ]+", "OFFSET 0 0 0", tiny_bvh().replace("JOINT Head", "JOINT Kopf")))
    with pytest.raises(MappingError) as info:
        read(path)
    assert info.value.option == "mapping" and str(info.value).startswith("flat.bvh: ")
    assert "--" not in str(info.value) and describe(info.value, "cli").endswith("(--mapping)")


# --- CLI --------------------------------------------------------------------------

def test_cli_select_bvh_json(cmu_bvh_dir):
    proc = run_cli("select", cmu_bvh_dir / "16_15.bvh", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["frames"] == 471 and report["fps"] == 120.0
    assert len(report["keyframes"]) >= 5 and report["keyframes"] == sorted(report["keyframes"])
    assert "centimetres" in proc.stderr


@pytest.mark.parametrize("name", ["truncated_hierarchy", "short_row", "nul_bytes", "unknown_channel"])
def test_cli_malformed_exits_2_with_one_line(tmp_path, name):
    _, data, line, text = next(m for m in MUTATIONS if m[0] == name)
    path = tmp_path / "bad.bvh"
    path.write_bytes(data)
    proc = run_cli("select", path, "--json")
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert "Traceback" not in proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"kaihara-kf: error: bad.bvh:{line}: ") and text in err[0]


def test_cli_missing_landmark_exits_2(tmp_path):
    path = tmp_path / "nohand.bvh"
    path.write_text(re.sub(r"OFFSET [-\d. ]+", "OFFSET 0 0 0", tiny_bvh().replace("LeftHand", "LeftPaw")))
    proc = run_cli("select", path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "landmarks" in proc.stderr and "--mapping" in proc.stderr


@pytest.mark.parametrize("chunk", [100, 50_000])
def test_rows_in_small_chunks_give_the_same(cmu_bvh_dir, monkeypatch, chunk):
    """Chunk boundaries (100 bytes: shorter than a row) change neither values nor row lines."""
    from kaihara_kf.io import _bvh_motion

    raw = (cmu_bvh_dir / "02_01.bvh").read_bytes()  # CRLF
    ref, _ = parse(raw, "02_01.bvh")
    monkeypatch.setattr(_bvh_motion, "_CHUNK_BYTES", chunk)
    got, _ = parse(raw, "02_01.bvh")
    np.testing.assert_array_equal(got.values, ref.values)
    np.testing.assert_array_equal(got.row_lines, ref.row_lines)
    first = raw.replace(b"\r\n", b"\n").split(b"\n").index(next(
        line for line in raw.replace(b"\r\n", b"\n").split(b"\n") if line.startswith(b"Frame Time"))) + 2
    assert ref.row_lines[0] == first and ref.row_lines[-1] == first + 342
    bad = raw.replace(b"\r\n", b"\n").split(b"\n")
    bad[first - 1 + 200] = bad[first - 1 + 200].replace(b" ", b" x ", 1)
    with pytest.raises(BvhError, match=rf"^02_01\.bvh:{first + 200}: frame 200 has 97 values"):
        parse(b"\n".join(bad), "02_01.bvh")
