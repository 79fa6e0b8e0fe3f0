"""ASF/AMC reader: real CMU files, any conforming layout, and malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _acclaim import rewrite_values, write_amc, write_asf
from conftest import run_cli
from kaihara_kf.errors import AmcError, AsfError, UsageError
from kaihara_kf.io.asfamc import read_amc, read_asf
from kaihara_kf.kinematics import forward_kinematics
from kaihara_kf.pipeline import load_clip

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def test_every_cmu_clip_reads(cmu_dir):
    amcs = sorted(cmu_dir.glob("*.amc"))
    assert len(amcs) >= 19
    for amc in amcs:
        clip = load_clip(amc)
        assert clip.n_frames > 100 and np.isfinite(clip.values).all(), amc.name
        assert clip.fps == 120.0 and clip.warnings == ()


def test_frame_counts_match_sources(cmu_dir):
    assert load_clip(cmu_dir / "02_01.amc").n_frames == 343
    assert load_clip(cmu_dir / "135_06.amc").n_frames == 3261


def test_skeleton_structure(cmu_dir):
    sk = read_asf(cmu_dir / "02.asf")
    assert sk.names[0] == "root" and len(sk.names) == 31
    assert sk.channels[sk.names.index("lclavicle")] == ("ry", "rz")
    assert sk.channels[sk.names.index("lhipjoint")] == ()
    assert sk.channels[0] == ("tx", "ty", "tz", "rx", "ry", "rz")
    assert sk.length_to_metres == pytest.approx(0.0254 / 0.45)
    assert all(sk.parents[i] < i for i in range(1, len(sk.names)))


def test_fps_override(cmu_dir):
    assert load_clip(cmu_dir / "02_01.amc", fps=60).fps == 60.0


def test_crlf_and_lf_give_identical_values(cmu_dir, tmp_path):
    src = (cmu_dir / "16_15.amc").read_bytes()
    lf = src.replace(b"\r\n", b"\n")
    crlf = lf.replace(b"\n", b"\r\n")
    (tmp_path / "16_15.amc").write_bytes(lf)
    (tmp_path / "16_16.amc").write_bytes(crlf)
    (tmp_path / "16.asf").write_bytes((cmu_dir / "16.asf").read_bytes().replace(b"\r\n", b"\n"))
    a, b = load_clip(tmp_path / "16_15.amc"), load_clip(tmp_path / "16_16.amc")
    np.testing.assert_array_equal(a.values, b.values)


def _poses_from_text(tmp_path, asf_text, amc_text, name="t"):
    (tmp_path / f"{name}.asf").write_text(asf_text)
    (tmp_path / f"{name}_01.amc").write_text(amc_text)
    return forward_kinematics(load_clip(tmp_path / f"{name}_01.amc"))


@pytest.fixture(scope="module")
def walk_every_20th(walk_clip):
    """(every 20th frame of the walk as a :class:`Clip`, its positions (F, J, 3))."""
    frames = slice(0, None, 20)
    clip = type(walk_clip)(skeleton=walk_clip.skeleton, values=walk_clip.values[frames], fps=120.0,
                           source=walk_clip.source)
    return clip, forward_kinematics(clip).positions


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_rewritten_orders_give_same_positions(walk_every_20th, tmp_path_factory, data):
    """Another dof order, axis order, root order or bone line order: same positions."""
    clip, expected = walk_every_20th
    sk = clip.skeleton
    three_dof = [n for n, c in zip(sk.names[1:], sk.channels[1:]) if len(c) == 3]
    dof_orders = {n: tuple("r" + c.lower() for c in data.draw(st.sampled_from(ORDERS), label=n))
                  for n in data.draw(st.lists(st.sampled_from(three_dof), unique=True, max_size=6))}
    axis_orders = {n: data.draw(st.sampled_from(ORDERS), label="axis " + n)
                   for n in data.draw(st.lists(st.sampled_from(list(sk.names[1:])), unique=True, max_size=8))}
    root_order = tuple(data.draw(st.permutations(list(sk.channels[0])), label="root"))
    blocks = rewrite_values(sk, clip.values, dof_orders, root_order)
    bone_order = data.draw(st.permutations(list(blocks)), label="lines")
    eol = data.draw(st.sampled_from(["\n", "\r\n"]))
    asf = write_asf(sk, axis_orders=axis_orders, dof_orders=dof_orders, root_order=root_order, eol=eol)
    amc = write_amc(blocks, clip.n_frames, bone_order=bone_order, eol=eol)
    poses = _poses_from_text(tmp_path_factory.mktemp("rw"), asf, amc)
    np.testing.assert_allclose(poses.positions, expected, atol=1e-6)


def test_radians_and_other_length_unit(walk_every_20th, tmp_path):
    clip, expected = walk_every_20th
    sk = clip.skeleton
    rad_sk = type(sk)(**{**sk.__dict__, "angle_to_radians": 1.0})
    blocks = rewrite_values(sk, clip.values, {})
    rot_cols = {name: [i for i, c in enumerate(chans) if c[0] == "r"] for name, (chans, _) in blocks.items()}
    for name, (chans, vals) in blocks.items():
        vals[:, rot_cols[name]] = np.radians(vals[:, rot_cols[name]])
        if name == "root":
            vals[:, [i for i, c in enumerate(chans) if c[0] == "t"]] *= 2.0  # length unit 0.9 = 2 × 0.45
    asf = write_asf(rad_sk, length_unit=0.9).replace(":DEGREES", "")
    amc = write_amc(blocks, clip.n_frames).replace(":DEGREES\n", "")
    poses = _poses_from_text(tmp_path, asf, amc)
    np.testing.assert_allclose(poses.positions, expected, atol=1e-6)


def test_zero_length_and_translation_dofs_change_nothing(walk_every_20th, tmp_path):
    clip, expected = walk_every_20th
    sk = clip.skeleton
    extra = {"ltibia": ("rx", "l"), "rradius": ("tx", "rx", "ty", "tz")}
    blocks = rewrite_values(sk, clip.values, extra)
    asf = write_asf(sk, dof_orders=extra)
    poses = _poses_from_text(tmp_path, asf, write_amc(blocks, clip.n_frames))
    np.testing.assert_allclose(poses.positions, expected, atol=1e-6)


def test_length_dof_stretches_the_bone(walk_every_20th, tmp_path):
    clip, _ = walk_every_20th
    sk = clip.skeleton
    extra = {"ltibia": ("rx", "l")}
    blocks = rewrite_values(sk, clip.values, extra)
    blocks["ltibia"][1][:, 1] = 1.0  # one ASF unit longer
    poses = _poses_from_text(tmp_path, write_asf(sk, dof_orders=extra), write_amc(blocks, clip.n_frames))
    i = sk.names.index("ltibia")
    seg = np.linalg.norm(poses.positions[:, i] - poses.positions[:, sk.parents[i]], axis=1)
    np.testing.assert_allclose(seg, (np.linalg.norm(sk.offsets[i]) + 1.0) * sk.length_to_metres, atol=1e-9)


def test_absent_bone_is_held_with_warning(cmu_dir, tmp_path):
    lines = (cmu_dir / "02_01.amc").read_text().splitlines()
    # drop 'lfemur' from frame 3 only
    start = lines.index("3")
    end = lines.index("4")
    cut = [i for i in range(start, end) if lines[i].startswith("lfemur ")][0]
    held = lines[:cut] + lines[cut + 1:]
    (tmp_path / "02_01.amc").write_text("\n".join(held) + "\n")
    (tmp_path / "02.asf").write_bytes((cmu_dir / "02.asf").read_bytes())
    clip = load_clip(tmp_path / "02_01.amc")
    orig = load_clip(cmu_dir / "02_01.amc")
    sl = clip.skeleton.channel_slices()[clip.skeleton.names.index("lfemur")]
    np.testing.assert_array_equal(clip.values[2, sl], orig.values[1, sl])
    assert any("lfemur" in w and "1 of 343" in w for w in clip.warnings)


def test_asf_comments_commas_and_limits(cmu_dir, tmp_path):
    text = (cmu_dir / "02.asf").read_text()
    text = text.replace("limits (-160.0 20.0)", "limits (-inf, inf)  # unlimited").replace(
        "  length 0.45", "  length 0.45   # CMU")
    (tmp_path / "02.asf").write_text(text)
    (tmp_path / "02_01.amc").write_bytes((cmu_dir / "02_01.amc").read_bytes())
    np.testing.assert_array_equal(load_clip(tmp_path / "02_01.amc").values, load_clip(cmu_dir / "02_01.amc").values)


# --- malformed input ----------------------------------------------------------------

def _amc_lines(cmu_dir):
    return (cmu_dir / "02_01.amc").read_text().splitlines()


def _malformed_cases(cmu_dir):
    amc = _amc_lines(cmu_dir)
    asf = (cmu_dir / "02.asf").read_text()
    line_of = {text: i for i, text in reversed(list(enumerate(amc)))}
    lfemur = next(i for i, t in enumerate(amc) if t.startswith("lfemur ") and i > 1000)

    def amc_with(index, text):
        out = list(amc)
        out[index] = text
        return "\n".join(out) + "\n"

    return {
        # name: (asf text, amc bytes-or-text, expected error class, expected line, expected fragment)
        "empty_amc": (asf, "", AmcError, None, "empty"),
        "truncated_amc": (asf, "\n".join(amc)[: len("\n".join(amc)) // 2 - 3], AmcError, None, ""),
        "wrong_header_amc": (asf, "HIERARCHY\nROOT Hips\n", AmcError, 1, "not an AMC"),
        "unknown_bone": (asf, amc_with(lfemur, "lfemurx 1 2 3"), AmcError, lfemur + 1, "unknown bone 'lfemurx'"),
        "wrong_count": (asf, amc_with(lfemur, "lfemur 1 2"), AmcError, lfemur + 1, "bone 'lfemur' expects 3 values, got 2"),
        "non_numeric": (asf, amc_with(lfemur, "lfemur 1 abc 3"), AmcError, lfemur + 1, "'abc' is not a number"),
        "nan": (asf, amc_with(lfemur, "lfemur 1 nan 3"), AmcError, lfemur + 1, "not finite"),
        "inf": (asf, amc_with(lfemur, "lfemur inf 2 3"), AmcError, lfemur + 1, "not finite"),
        "binary_amc": (asf, b"\x89PNG\r\n\x1a\n\x00\x00\x00", AmcError, 3, "binary"),
        "empty_asf": ("", "\n".join(amc), AsfError, None, "empty"),
        "unknown_rotation_order": (asf.replace("axis 0 0 20  XYZ", "axis 0 0 20  XYQ", 1), "\n".join(amc), AsfError, None, "unknown rotation order 'XYQ'"),
        "missing_hierarchy": (asf[: asf.index(":hierarchy")], "\n".join(amc), AsfError, None, "no :hierarchy"),
        "truncated_asf": (asf[: asf.index("name lfoot")], "\n".join(amc), AsfError, None, "truncated"),
        "wrong_header_asf": ("HIERARCHY\nROOT Hips\n", "\n".join(amc), AsfError, 1, "not an ASF"),
    }


CASES = ["empty_amc", "truncated_amc", "wrong_header_amc", "unknown_bone", "wrong_count", "non_numeric", "nan",
         "inf", "binary_amc", "empty_asf", "unknown_rotation_order", "missing_hierarchy",
         "truncated_asf", "wrong_header_asf"]


def _write(tmp_path, asf, amc):
    (tmp_path / "02.asf").write_bytes(asf if isinstance(asf, bytes) else asf.encode())
    (tmp_path / "02_01.amc").write_bytes(amc if isinstance(amc, bytes) else amc.encode())
    return tmp_path / "02_01.amc"


@pytest.mark.parametrize("case", CASES)
def test_malformed_input_raises_typed_error_with_location(case, cmu_dir, tmp_path):
    asf, amc, error, line, fragment = _malformed_cases(cmu_dir)[case]
    path = _write(tmp_path, asf, amc)
    with pytest.raises(error) as info:
        load_clip(path)
    exc = info.value
    assert fragment in str(exc)
    if line is not None:
        assert exc.line == line
    assert "\n" not in str(exc)
    assert str(exc).startswith(("02_01.amc", "02.asf"))


@pytest.mark.parametrize("case", CASES)
def test_malformed_input_cli_exit_2_one_line(case, cmu_dir, tmp_path):
    asf, amc, _, line, fragment = _malformed_cases(cmu_dir)[case]
    path = _write(tmp_path, asf, amc)
    proc = run_cli("select", path, "--json")
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in proc.stderr
    assert err[0].startswith("kaihara-kf: error: 02")
    if line is not None:
        assert f":{line}:" in err[0]


def test_missing_skeleton_says_what_is_missing(cmu_dir, tmp_path):
    (tmp_path / "77_01.amc").write_bytes((cmu_dir / "02_01.amc").read_bytes())
    with pytest.raises(UsageError, match=r"77_01\.asf or 77\.asf not found in .*, and the folder has no \.asf file; "
                                         r"name its \.asf skeleton$") as info:
        load_clip(tmp_path / "77_01.amc")
    assert info.value.option == "skeleton"  # the CLI adds "(--skeleton)", see test_cli


def test_unknown_bone_names_the_skeleton(cmu_dir, tmp_path):
    asf, amc, *_ = _malformed_cases(cmu_dir)["unknown_bone"]
    with pytest.raises(AmcError, match=r"not in 02\.asf"):
        read_amc(_write(tmp_path, asf, amc), read_asf(tmp_path / "02.asf"))


def test_bulk_and_line_by_line_parsers_agree(cmu_dir):
    """The fast path must be taken on real files, and give what the careful path gives."""
    from kaihara_kf.io import asfamc

    for clip_id, subject in (("02_01", "02"), ("16_15", "16"), ("60_01", "60")):
        sk = read_asf(cmu_dir / f"{subject}.asf")
        path = cmu_dir / f"{clip_id}.amc"
        data = path.read_bytes()
        offset, header_lines, _ = asfamc._amc_header(path, data, 0, sk)
        cols = {n: np.arange(s.start, s.stop) for n, s in zip(sk.names, sk.channel_slices())}
        fast = asfamc._amc_fast(data, cols, sk.n_channels, start=offset)
        assert fast is not None, clip_id
        slow, warnings = asfamc._amc_slow(path, data, offset, header_lines, cols, sk)
        np.testing.assert_array_equal(fast, slow)
        assert warnings == ()


@pytest.mark.parametrize("chunk", [300, 20_000])
def test_bulk_parser_in_small_chunks_gives_the_same(cmu_dir, monkeypatch, chunk):
    """Chunk boundaries (a frame longer than a chunk at 300 bytes) change nothing, limits included."""
    from kaihara_kf.io import ReadLimitError, ReadOptions, read_motion, read_motion_bytes
    from kaihara_kf.io import asfamc

    ref = read_motion(cmu_dir / "16_15.amc")
    monkeypatch.setattr(asfamc, "_CHUNK_BYTES", chunk)
    calls = []
    real = asfamc._amc_fast_chunk
    monkeypatch.setattr(asfamc, "_amc_fast_chunk", lambda *a: calls.append(1) or real(*a))
    clip = read_motion(cmu_dir / "16_15.amc")
    assert len(calls) > 10 and clip.warnings == ()
    np.testing.assert_array_equal(clip.values, ref.values)
    data = (cmu_dir / "16_15.amc").read_bytes()
    lines = data.split(b"\n")
    line = lines.index(b"400\r" if b"400\r" in lines else b"400") + 1
    with pytest.raises(ReadLimitError, match=rf"^16_15\.amc:{line}: frame 400: over the limit of 399 frames"):
        read_motion_bytes(data, "16_15.amc", skeleton=(cmu_dir / "16.asf").read_bytes(), skeleton_name="16.asf",
                          options=ReadOptions(max_frames=399))


# --- what other ASF readers accept (issue 28) ---------------------------------------------

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def _sample(asf_text: str):
    from kaihara_kf.io import read_motion_bytes

    amc = (ASSETS / "sample_01.amc").read_bytes()
    return read_motion_bytes(amc, "sample_01.amc", skeleton=asf_text.encode(), skeleton_name="sample.asf")


def test_vendor_sections_and_keywords_are_ignored_with_one_warning():
    text = (ASSETS / "sample.asf").read_text()
    plain = _sample(text)
    vendor = (text.replace(":root", ":skeleton_extras\n   marker_set full_body\n   hash 0xfe\n:root")
                  .replace("   orientation 0 0 0", "   orientation 0 0 0\n   scale 1.0")
                  .replace("     name lfemur", "     name lfemur\n     color 0.2 0.4 0.8\n     skinweight 1"))
    clip = _sample(vendor)
    lines = vendor.splitlines()
    section_line = lines.index(":skeleton_extras") + 1
    assert [w for w in clip.warnings if "sample.asf" in w] == [
        f"sample.asf: line {section_line}: unknown section or keyword ':skeleton_extras', 'scale' in :root, "
        "'color' in :bonedata, 'skinweight' in :bonedata ignored (4 lines), as other ASF readers do"]
    assert plain.warnings == ()  # :version, :name, :documentation are quiet
    np.testing.assert_array_equal(forward_kinematics(clip).positions, forward_kinematics(plain).positions)


@pytest.mark.parametrize("old, new, message", [
    ("  length 0.45", "  lenght 0.45", r"unknown :units key 'lenght' \(a misspelled length\?\)"),
    ("   position 0 0 0", "   postion 0 0 0", r"unknown :root field 'postion' \(a misspelled position\?\)"),
    ("     axis 0 0 8  XYZ\n    dof rx ry rz", "     axsi 0 0 8  XYZ\n    dof rx ry rz",
     r"unknown bone field 'axsi' \(a misspelled axis\?\)"),
    ("    dof rx ry rz", "    dfo rx ry rz", r"unknown bone field 'dfo' \(a misspelled dof\?\)"),
    ("     direction 0.139173 -0.990268 0", "     direction 0.139173 -0.990268 0\n     0.5 0.5",
     r"unknown bone field '0\.5'"),
])
def test_typos_of_asf_keywords_are_still_errors(old, new, message):
    text = (ASSETS / "sample.asf").read_text()
    assert old in text
    bad = text.replace(old, new, 1)
    line = bad.splitlines().index(next(l for l in bad.splitlines() if l not in text.splitlines())) + 1
    with pytest.raises(AsfError, match=rf"^sample\.asf:{line}: {message}"):
        _sample(bad)


def test_a_vendor_field_does_not_hide_a_missing_one():
    text = (ASSETS / "sample.asf").read_text().replace("     length 7.26378", "     size 7.26378", 1)
    with pytest.raises(AsfError, match=r"bone 'lfemur' has no length"):
        _sample(text)
