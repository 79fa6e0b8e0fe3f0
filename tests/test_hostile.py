"""Hostile input, property-based: mutated REAL files give exit 2 with one line, or a right result.

Each example takes a real clip (the bundled sample always; two short CMU trials and a
CMU BVH when ../shared is present), mutates one of its files (truncation, byte flips,
duplicated or deleted lines, extreme numbers such as 1e300 / -0 / nan / inf / 1e400,
CR-only line ends, a BOM, NUL bytes, huge frame and channel counts) and runs
``kaihara-kf select --json`` on it. A clean answer (``tests/_hostile.py``: ``verdict``)
is exit 2 with exactly one stderr line and nothing on stdout, or exit 0 with sorted,
unique keyframes inside the clip and finite numbers; never a traceback, an internal
error or a numpy warning.

Bounded: in-process runs (most kinds, for speed) have a 30 s wall-clock alarm; the huge
counts, which could ask for a lot of memory, run in a child with a 2 GB address-space
limit and a 60 s timeout. Derandomised (fixed examples, no database) so CI sees the same
inputs every run; ``benchmarks/bench_hostile.py`` runs a larger fixed set and reports
the figures in the README.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import _hostile as H
from conftest import CMU, CMU_BVH

SOURCES = H.sources(CMU, CMU_BVH)
_SETTINGS = dict(derandomize=True, database=None, deadline=None, print_blob=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


@pytest.mark.slow
@settings(max_examples=400, **_SETTINGS)
@given(src=st.sampled_from(SOURCES), kind=st.sampled_from(H.IN_PROCESS), seed=st.integers(0, 2**32 - 1))
def test_mutated_file_in_process_is_clean(src, kind, seed):
    why = H.try_variant(src, kind, seed)
    assert why is None, f"{src.label} {kind} seed={seed}: {why}"


@pytest.mark.slow
@settings(max_examples=20, **_SETTINGS)
@given(src=st.sampled_from(SOURCES), kind=st.sampled_from(("count", "count", "number", "truncate")),
       seed=st.integers(0, 2**32 - 1))
def test_mutated_file_in_a_bounded_child_is_clean(src, kind, seed):
    why = H.try_variant(src, kind, seed, child=True)
    assert why is None, f"{src.label} {kind} seed={seed}: {why}"


@pytest.mark.parametrize("value", ["1e300", "-1e300", "500000", "1e-300", "-0"])
def test_extreme_root_value_through_render(value, tmp_path):
    # The render path too: 1e300 once blanked every tile (exit 0) or raised LinAlgError (exit 1).
    src = SOURCES[0]
    files = dict(src.files)
    lines = files[src.motion].decode().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("root ")) + 30 * 12  # a root line, frame 13
    parts = lines[i].split()
    assert parts[0] == "root"
    parts[1] = value
    lines[i] = " ".join(parts)
    files[src.motion] = ("\n".join(lines) + "\n").encode()
    H.write(files, tmp_path)
    out = tmp_path / "t.png"
    code, stdout, err, numpy_warnings = H.run_in_process(
        ["thumbnail", str(tmp_path / src.motion), "-o", str(out)], timeout_s=120)
    assert not numpy_warnings and not stdout
    if value == "500000":  # 28 km: past the stage check, inside the reader's bound on one value
        assert code == 2 and len(err) == 1 and "kinematics:" in err[0] and "at frame 12 (point root)" in err[0], err
        assert not out.exists()
    elif value in ("1e300", "-1e300"):  # the reader's own bound
        assert code == 2 and len(err) == 1 and err[0].startswith("kaihara-kf: error: "), err
        assert not out.exists()
    else:
        assert code == 0 and err == [] and out.read_bytes().startswith(b"\x89PNG")


def test_huge_frame_count_in_bvh_header_is_bounded():
    # "Frames: 2**63" with a few rows: an error, never an allocation of the declared size.
    bvh = next((s for s in SOURCES if s.motion.endswith(".bvh")), None)
    text = (bvh.files[bvh.motion] if bvh else _tiny_bvh()).decode()
    head, _, rest = text.partition("Frames:")
    rows = rest.splitlines()[2:5]
    files = {"h.bvh": (head + f"Frames: {2**63}\nFrame Time: 0.0083333\n" + "\n".join(rows) + "\n").encode()}
    with tempfile.TemporaryDirectory() as tmp:
        H.write(files, Path(tmp))
        code, stdout, err = H.run_child(["select", str(Path(tmp) / "h.bvh"), "--json"])
    assert H.verdict(code, stdout, err) is None and code == 2, (code, err)


@pytest.mark.parametrize("frame_time", ["1e300", "1e-300", "1e6", "1e-7", "2"])
def test_frame_time_outside_any_capture_rate_is_exit_2(frame_time, tmp_path):
    # Frame Time 1e300 once hung the archive (the score plot's tick loop) and 1e-300 overflowed.
    bvh = next((s for s in SOURCES if s.motion.endswith(".bvh")), None)
    text = (bvh.files[bvh.motion] if bvh else _tiny_bvh()).decode()
    head, _, rest = text.partition("Frame Time:")
    (tmp_path / "t.bvh").write_text(head + f"Frame Time: {frame_time}\n" + rest.split("\n", 1)[1])
    code, stdout, err, numpy_warnings = H.run_in_process(["select", str(tmp_path / "t.bvh"), "--json"])
    assert code == 2 and H.verdict(code, stdout, err, numpy_warnings) is None, err
    assert "frame" in err[0].lower() and "--fps" in err[0], err
    code, stdout, err, _ = H.run_in_process(["select", str(tmp_path / "t.bvh"), "--json", "--fps", "30"])
    assert code == 0 and H.verdict(code, stdout, err) is None, err


def _tiny_bvh() -> bytes:
    from test_bvh import tiny_bvh

    return tiny_bvh().encode()
