"""Readers on hostile input: absurd numbers, cycles, limits, encodings, line ends (issue #12)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from kaihara_kf.errors import AmcError, AsfError, BvhError
from kaihara_kf.io import ReadLimitError, ReadOptions, read_motion, read_motion_bytes


@pytest.fixture(scope="module")
def cmu02(cmu_dir):
    return (cmu_dir / "02.asf").read_bytes(), (cmu_dir / "02_01.amc").read_bytes()


def _amc(data, asf, name="02_01.amc", **options):
    return read_motion_bytes(data, name, skeleton=asf, skeleton_name="02.asf", options=ReadOptions(**options))


def _line_of(data: bytes, needle: bytes, nth: int = 0) -> int:
    hits = [i + 1 for i, line in enumerate(data.split(b"\n")) if line.startswith(needle)]
    return hits[nth]


def _one_line(exc) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


# --- absurd and non-finite values -----------------------------------------------------

@pytest.mark.parametrize("careful", [False, True], ids=["bulk", "line-by-line"])
def test_amc_root_translation_1e300_names_its_line(cmu02, careful):
    asf, amc = cmu02
    lines = amc.split(b"\n")
    at = _line_of(amc, b"root ", 100)
    tokens = lines[at - 1].split()
    tokens[1] = b"1e300"
    lines[at - 1] = b" ".join(tokens)
    if careful:
        lines.insert(3, b"")  # a blank line: only the careful parser reads this file
        at += 1
    with pytest.raises(AmcError) as info:
        _amc(b"\n".join(lines), asf)
    assert re.fullmatch(rf"02_01\.amc:{at}: bone 'root': tx 1e\+?300 is out of range \(over 100000 m\); "
                        r"the file is corrupt", _one_line(info))


def test_amc_nan_from_the_bulk_parser_names_its_line(cmu02):
    asf, amc = cmu02
    at = _line_of(amc, b"lfemur ", 200)
    lines = amc.split(b"\n")
    lines[at - 1] = b"lfemur 1 nan 3"
    with pytest.raises(AmcError, match=rf"^02_01\.amc:{at}: bone 'lfemur': value 'nan' is not finite$"):
        _amc(b"\n".join(lines), asf)


def test_asf_bone_length_1e300(cmu02):
    asf, amc = cmu02
    head, bones = asf.split(b":bonedata", 1)
    bad = head + b":bonedata" + re.sub(rb"(?m)^(\s*length\s+)\S+", rb"\g<1>1e300", bones, count=1)
    line = next(i + 1 for i, t in enumerate(bad.split(b"\n")) if b"1e300" in t)
    with pytest.raises(AsfError, match=rf"^02\.asf:{line}: bone '\w+': length 1e\+300 is [\d.e+]+ m; "):
        _amc(amc, bad)


def test_asf_cycle_is_named_as_a_cycle(cmu02):
    asf, amc = cmu02
    text = asf.decode()
    # Detach lhumerus..lhand from the tree and loop them: lhand is lhumerus's parent.
    text = re.sub(r"(?m)^(\s*lclavicle)\s+lhumerus\s*$", r"\1", text)
    text = text.replace(":hierarchy\n  begin\n", ":hierarchy\n  begin\n    lhand lhumerus\n")
    assert "lhand lhumerus" in text
    with pytest.raises(AsfError) as info:
        _amc(amc, text.encode())
    msg = _one_line(info)
    assert "cycle" in msg and "lhumerus" in msg and "not in the :hierarchy" not in msg
    assert msg.startswith("02.asf:")


def test_ten_thousand_missing_bones_give_one_warning(cmu02):
    asf, amc = cmu02
    n = 10_000
    extra = "".join(f"  begin\n     id {1000 + i}\n     name extra{i}\n     direction 0 1 0\n     length 1\n"
                    f"     axis 0 0 0  XYZ\n    dof rx\n  end\n" for i in range(n))
    text = asf.decode().replace("\r\n", "\n")
    text = text.replace(":hierarchy", extra + ":hierarchy", 1)
    text = text.replace(":hierarchy\n  begin\n", ":hierarchy\n  begin\n    root "
                        + " ".join(f"extra{i}" for i in range(n)) + "\n", 1)
    clip = _amc(amc, text.encode())
    assert clip.values.shape == (343, 62 + n)
    warnings = [w for w in clip.warnings if "extra" in w]
    assert warnings == ["02_01.amc: 10000 bones of 02.asf never appear (extra0, extra1, extra2, extra3, "
                        "extra4, ...); held at their rest pose"]


def _tiny_bvh(frame_time=b"0.0333333", frames=4, rows=None):
    from test_bvh import tiny_bvh

    text = tiny_bvh().encode().replace(b"Frame Time: 0.0333333", b"Frame Time: " + frame_time)
    head, body = text.split(b"Frame Time: " + frame_time + b"\n")
    body_rows = body.strip().split(b"\n")
    rows = body_rows if rows is None else rows(body_rows)
    head = head.replace(b"Frames: 4", b"Frames: %d" % frames)
    return head + b"Frame Time: " + frame_time + b"\n" + b"\n".join(rows) + b"\n"


@pytest.mark.parametrize("frame_time", [b"1e300", b"1e-300", b"5e-324"])
def test_bvh_frame_time_outside_fps_range(frame_time):
    data = _tiny_bvh(frame_time)
    line = _line_of(data, b"Frame Time")
    with pytest.raises(BvhError, match=rf"^t\.bvh:{line}: Frame Time .* is not 1 to 10000 frames per second; "
                                       r"give the frame rate$") as info:
        read_motion_bytes(data, "t.bvh")
    assert info.value.option == "fps"
    assert read_motion_bytes(data, "t.bvh", options=ReadOptions(fps=30)).fps == 30.0


def test_bvh_value_1e300_names_its_line():
    def poison(rows):
        rows = list(rows)
        tokens = rows[2].split()
        tokens[0] = b"1e300"  # root Xposition
        rows[2] = b" ".join(tokens)
        return rows

    data = _tiny_bvh(rows=poison)
    line = _line_of(data, b"Frame Time") + 3
    with pytest.raises(BvhError, match=rf"^t\.bvh:{line}: frame 2: value 1e\+300 in column 1 is over 100000 m"):
        read_motion_bytes(data, "t.bvh")


# --- frame limit, applied while parsing ----------------------------------------------------

def test_amc_max_frames_stops_at_the_first_frame_over(cmu02):
    asf, amc = cmu02
    line = _line_of(amc, b"11")
    with pytest.raises(ReadLimitError, match=rf"^02_01\.amc:{line}: frame 11: over the limit of 10 frames"):
        _amc(amc, asf, max_frames=10)
    assert _amc(amc, asf, max_frames=343).n_frames == 343
    # A corrupt frame past the limit is never reached: the limit is checked while parsing.
    lines = amc.split(b"\n")
    lines[_line_of(amc, b"lfemur ", 300) - 1] = b"lfemur garbage"
    with pytest.raises(ReadLimitError, match=rf"^02_01\.amc:{line}: frame 11"):
        _amc(b"\n".join(lines), asf, max_frames=10)


def test_bvh_max_frames_stops_while_parsing():
    data = _tiny_bvh()
    frames_line = _line_of(data, b"Frames:")
    with pytest.raises(ReadLimitError, match=rf"^t\.bvh:{frames_line}: Frames: 4 is over the limit of 2 frames"):
        read_motion_bytes(data, "t.bvh", options=ReadOptions(max_frames=2))
    # The header understates the rows: the row past the limit stops the parse, before a broken row.
    lied = _tiny_bvh(frames=2, rows=lambda rows: rows[:3] + [b"not numbers at all"])
    row3 = _line_of(lied, b"Frame Time") + 3
    with pytest.raises(ReadLimitError, match=rf"^t\.bvh:{row3}: frame 3: over the limit of 2 frames"):
        read_motion_bytes(lied, "t.bvh", options=ReadOptions(max_frames=2))


# --- encodings and line ends ------------------------------------------------------------

def test_bom_is_accepted_in_asf_and_amc(cmu02):
    asf, amc = cmu02
    ref = _amc(amc, asf).values
    np.testing.assert_array_equal(_amc(b"\xef\xbb\xbf" + amc, b"\xef\xbb\xbf" + asf).values, ref)


def test_cr_only_amc_reads_the_same(cmu02):
    asf, amc = cmu02
    lf = amc.replace(b"\r\n", b"\n")
    ref = _amc(lf, asf).values
    np.testing.assert_array_equal(_amc(lf.replace(b"\n", b"\r"), asf).values, ref)
    np.testing.assert_array_equal(_amc(lf, asf.replace(b"\n", b"\r")).values, ref)


def test_latin1_names_match_between_asf_and_amc(cmu02):
    asf, amc = cmu02
    # A Latin-1 byte in a bone name (and a comment) of both files: read, same values.
    a2 = asf.replace(b"lfemur", b"lf\xe9mur") + b"# caf\xe9\n"
    m2 = b"# \xfc\n" + amc.replace(b"lfemur", b"lf\xe9mur")
    clip = _amc(m2, a2)
    np.testing.assert_array_equal(clip.values, _amc(amc, asf).values)
    assert "lf\xe9mur" in clip.skeleton.names
    # ...and a UTF-8 name beside a Latin-1 comment stays the UTF-8 name.
    a3 = asf.replace(b"lfemur", "lfémur".encode())
    m3 = b"# \xfc\n" + amc.replace(b"lfemur", "lfémur".encode())
    np.testing.assert_array_equal(_amc(m3, a3).values, clip.values)


def test_bvh_latin1_joint_name_reads():
    data = _tiny_bvh().replace(b"JOINT Spine1", b"JOINT Sp\xe9ine1")
    clip = read_motion_bytes(data, "t.bvh")
    assert "Sp\xe9ine1" in clip.skeleton.names


def test_path_reader_uses_the_same_checks(tmp_path, cmu02):
    asf, amc = cmu02
    (tmp_path / "02.asf").write_bytes(asf)
    (tmp_path / "02_01.amc").write_bytes(amc)
    with pytest.raises(ReadLimitError, match=r"02_01\.amc:\d+: frame 6"):
        read_motion(tmp_path / "02_01.amc", options=ReadOptions(max_frames=5))


def test_thousand_digit_frame_numbers_are_one_line_errors(cmu02):
    asf, amc = cmu02
    with pytest.raises(AmcError, match=r"^02_01\.amc:\d+: frame number 9{20}\.\.\. is not plausible$"):
        _amc(amc.replace(b"\n2\n", b"\n" + b"9" * 5000 + b"\n", 1).replace(b"\r\n2\r\n", b"\r\n" + b"9" * 5000 + b"\r\n", 1), asf)
    data = _tiny_bvh().replace(b"Frames: 4", b"Frames: " + b"9" * 5000)
    with pytest.raises(BvhError, match=r"^t\.bvh:\d+: Frames: 9{20}\.\.\. is not a plausible frame count$"):
        read_motion_bytes(data, "t.bvh")


@pytest.mark.parametrize("options, fragment", [
    (dict(fps=1e-200), "fps 1e-200: must be from 1 to 10000"),
    (dict(fps=float("nan")), "fps nan"),
    (dict(max_frames=0), "max_frames 0: must be a whole number of at least 1"),
    (dict(max_bytes=-5), "max_bytes -5"),
])
def test_read_options_out_of_range(cmu02, options, fragment):
    from kaihara_kf.errors import UsageError

    asf, amc = cmu02
    with pytest.raises(UsageError, match=re.escape(fragment)):
        _amc(amc, asf, **options)


@pytest.mark.parametrize("offset", [b"1e300", b"1e200"])
def test_bvh_offset_1e300_is_refused_before_the_guesses(offset):
    data = _tiny_bvh().replace(b"OFFSET 0 -40 0", b"OFFSET 0 -" + offset + b" 0", 1)
    line = next(i + 1 for i, t in enumerate(data.split(b"\n")) if b"JOINT LeftLeg" in t)
    with pytest.raises(BvhError, match=rf"^t\.bvh:{line}: OFFSET of 'LeftLeg' is over 100000 m from its parent"):
        read_motion_bytes(data, "t.bvh")


def test_asf_direction_1e300_normalises_without_overflow(cmu02):
    asf, amc = cmu02
    head, bones = asf.split(b":bonedata", 1)
    big = head + b":bonedata" + re.sub(rb"(?m)^(\s*direction\s+).*$", rb"\g<1>1e300 1e300 0", bones, count=1)
    sk = _amc(amc, big).skeleton
    ref = _amc(amc, head + b":bonedata" + re.sub(rb"(?m)^(\s*direction\s+).*$", rb"\g<1>1 1 0", bones, count=1))
    np.testing.assert_allclose(sk.offsets, ref.skeleton.offsets, rtol=1e-15)


# --- property: mutated real files read cleanly or fail in one line ---------------------------

_JUNK = [b"", b"nan", b"1e300", b"-1e308", b"1e-320", b"9" * 400, b"\xfc", b"\xff\xfe", b"\x00", b"\x01",
         b"root", b":bonedata", b"begin", b"end", b"}", b"{", b"MOTION", b"Frame Time: 0", b"1 2 3", b"\r"]


def _mutate(data: bytes, how: str, where: float, junk: bytes) -> bytes:
    lines = data.split(b"\n")
    i = int(where * (len(lines) - 1))
    if how == "truncate":
        return data[: int(where * len(data))]
    if how == "flip":
        k = int(where * (len(data) - 1))
        return data[:k] + bytes([data[k] ^ 0x5A]) + data[k + 1:]
    if how == "delete":
        del lines[i]
    elif how == "replace":
        lines[i] = junk
    else:  # a token
        tokens = lines[i].split()
        if tokens:
            tokens[int(where * 97) % len(tokens)] = junk
        lines[i] = b" ".join(tokens)
    return b"\n".join(lines)


def _check_read(read):
    from kaihara_kf.errors import KaiharaError
    from kaihara_kf.kinematics import forward_kinematics

    try:
        clip = read()
    except KaiharaError as exc:
        assert "\n" not in str(exc) and str(exc).strip(), repr(exc)
        return
    assert np.isfinite(clip.values).all()
    positions = forward_kinematics(clip).positions
    assert np.isfinite(positions).all() and np.abs(positions).max() < 1e7


@pytest.fixture(scope="module")
def short_files(cmu_dir, cmu_bvh_dir):
    amc = (cmu_dir / "02_01.amc").read_bytes()
    cut = amc.index(b"\n41\r\n") if b"\n41\r\n" in amc else amc.index(b"\n41\n")
    bvh = (cmu_bvh_dir / "16_15.bvh").read_bytes()
    head, rows = bvh.split(b"Frame Time:", 1)
    ft, rows = rows.split(b"\n", 1)
    bvh = head.replace(b"Frames: 471", b"Frames: 30") + b"Frame Time:" + ft + b"\n" + b"\n".join(rows.split(b"\n")[:30]) + b"\n"
    return (cmu_dir / "02.asf").read_bytes(), amc[: cut + 1], bvh


def test_mutated_files_read_cleanly_or_fail_in_one_line(short_files):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    asf, amc, bvh = short_files

    @settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(which=st.sampled_from(["amc", "asf", "bvh"]), how=st.sampled_from(["truncate", "flip", "delete",
           "replace", "token"]), where=st.floats(0, 1), junk=st.sampled_from(_JUNK))
    def check(which, how, where, junk):
        if which == "bvh":
            data = _mutate(bvh, how, where, junk)
            _check_read(lambda: read_motion_bytes(data, "16_15.bvh"))
        else:
            m = _mutate(amc, how, where, junk) if which == "amc" else amc
            s = _mutate(asf, how, where, junk) if which == "asf" else asf
            _check_read(lambda: read_motion_bytes(m, "02_01.amc", skeleton=s, skeleton_name="02.asf"))

    check()


def test_latin1_nel_byte_does_not_end_an_asf_line(cmu02):
    asf, amc = cmu02
    # 0x85 is NEL in Latin-1; were it a line end, every later line number would be off by one.
    a2 = asf.replace(b"# AST/ASF file", b"# \x85 AST/ASF file", 1).replace(b"dof rx ry rz", b"dof rx qq rz", 1)
    line = next(i + 1 for i, t in enumerate(a2.split(b"\n")) if b"qq" in t)
    with pytest.raises(AsfError, match=rf"^02\.asf:{line}: unknown dof 'qq'"):
        _amc(amc, a2)
