"""Result objects print as one short line: what they are, their shapes, a few numbers; never bytes."""

from __future__ import annotations

import re

import pytest

import kaihara_kf as kk


@pytest.fixture(scope="module")
def summary(walk_path):
    return kk.summarize(walk_path, backend="fake")


def test_reprs_are_one_short_line_with_shapes_and_no_arrays(summary):
    a = summary.analysis
    objects = [summary, a, a.clip, a.clip.skeleton, a.poses, a.features, a.selection]
    for obj in objects:
        text = repr(obj)
        assert text.startswith(type(obj).__name__ + "(") and "\n" not in text and len(text) < 200, text
        assert "array(" not in text and "b'" not in text and "\\x" not in text, text
    n, p = a.poses.positions.shape[:2]
    assert f"positions ({n}, {p}, 3)" in repr(a.poses) and f"values ({n}, 17)" in repr(a.features)
    assert f"{a.clip.n_frames} frames at {a.clip.fps:g} fps" in repr(a.clip)
    width, height = summary.sidecar["image"]["width"], summary.sidecar["image"]["height"]
    assert f"{width}x{height} PNG" in repr(summary)
    shown = [int(v) for v in re.findall(r"\d+", repr(a.selection).split("[", 1)[1].split("]")[0])]
    assert shown[0] == a.selection.keyframes[0] and shown[-1] == a.selection.keyframes[-1]


def test_the_sheet_is_still_what_jupyter_shows(summary):
    assert summary._repr_png_() is summary.png and summary.png.startswith(b"\x89PNG")


def test_frames_text_shows_the_first_and_the_last():
    from kaihara_kf.model import frames_text

    assert frames_text([5]) == "[5]" and frames_text(range(10), limit=4) == "[0, 1, 2, …, 9]"
