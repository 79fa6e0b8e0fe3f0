"""Outputs are what their names say: the image format follows the suffix, or the command refuses.

Real renders (OSMesa) of the walk; each written image is opened by Pillow and
compared with the PNG of the same sheet, so a JPEG that is really a PNG, or a
WebP of the wrong picture, fails.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from conftest import run_cli
from kaihara_kf import pipeline
from kaihara_kf.errors import UsageError
from kaihara_kf.render.imagefile import IMAGE_SUFFIXES, encode_image, image_format

_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP"}


@pytest.fixture(scope="module")
def walk_summary(walk_path):
    return pipeline.summarize(walk_path, scene="thumbnail")


def _pixels(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.int16)


def test_the_suffix_table_is_png_jpeg_webp():
    assert IMAGE_SUFFIXES == _FORMATS
    for suffix, fmt in _FORMATS.items():
        assert image_format(f"a/sheet{suffix.upper()}") == fmt  # case-insensitive


@pytest.mark.parametrize("name", ["sheet.tiff", "sheet.gif", "sheet", "sheet.png.bak"])
def test_other_names_are_refused_naming_what_is_written(name):
    with pytest.raises(UsageError) as info:
        image_format(name)
    msg = str(info.value)
    assert msg.startswith(f"{name}: ") and ".png, .jpg, .jpeg or .webp" in msg
    assert "--" not in msg  # neutral: the shells say how to set the name


@pytest.mark.parametrize("suffix", [".png", ".jpg", ".jpeg", ".webp"])
def test_write_summary_writes_the_format_of_the_suffix(walk_summary, suffix, tmp_path):
    out = tmp_path / f"sheet{suffix}"
    pipeline.write_summary(walk_summary, out)
    data = out.read_bytes()
    img = Image.open(io.BytesIO(data))
    assert img.format == _FORMATS[suffix]
    reference = _pixels(walk_summary.png)
    assert img.size == (reference.shape[1], reference.shape[0])
    got = _pixels(data)
    if suffix == ".png":
        assert data == walk_summary.png  # the sheet's own bytes, not re-encoded
    else:  # lossy, but the same picture: small mean error, the figures still drawn
        assert np.abs(got - reference).mean() < 3.0
        assert len(Image.open(io.BytesIO(data)).convert("RGB").getcolors(1 << 24)) > 50


def test_encode_image_refuses_an_unknown_format(walk_summary):
    with pytest.raises(ValueError):
        encode_image(walk_summary.png, "TIFF")


def test_write_summary_refuses_before_writing_anything(walk_summary, tmp_path):
    with pytest.raises(UsageError, match="'.tiff' is not an image format"):
        pipeline.write_summary(walk_summary, tmp_path / "sheet.tiff", tmp_path / "sheet.json")
    assert list(tmp_path.iterdir()) == []


def test_render_cli_writes_jpeg_and_refuses_tiff(walk_path, tmp_path):
    out = tmp_path / "sheet.jpg"
    r = run_cli("render", walk_path, "-o", out, "--scene", "thumbnail", "--json")
    assert r.returncode == 0, r.stderr
    assert Image.open(out).format == "JPEG" and out.with_suffix(".json").is_file()
    for name in ("sheet.tiff", "sheet"):
        r = run_cli("render", walk_path, "-o", tmp_path / name)
        assert r.returncode == 2 and r.stdout == ""
        line, = r.stderr.splitlines()
        assert line.startswith("kaihara-kf: error: ") and ".png, .jpg, .jpeg or .webp" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sheet.jpg", "sheet.json"]


def test_thumbnail_cli_follows_the_suffix_too(walk_path, tmp_path):
    r = run_cli("thumbnail", walk_path, "-o", tmp_path / "t.webp")
    assert r.returncode == 0, r.stderr
    img = Image.open(tmp_path / "t.webp")
    assert img.format == "WEBP" and img.size[0] > 200
    r = run_cli("thumbnail", walk_path, "-o", tmp_path / "t.tiff")
    assert r.returncode == 2 and "'.tiff' is not an image format" in r.stderr
    assert not (tmp_path / "t.tiff").exists()
    # No suffix: a folder, as before (one PNG per clip inside).
    r = run_cli("thumbnail", walk_path, "-o", tmp_path / "thumbs")
    assert r.returncode == 0, r.stderr
    assert Image.open(tmp_path / "thumbs" / f"{walk_path.stem}.png").format == "PNG"
