"""Checks on a rendered sheet's pixels shared by the sheet and plan tests."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image


def sheet_pixels(result) -> np.ndarray:
    """``(H, W, 3) uint8`` of ``result.png``, checked to be a PNG of ``result.size``."""
    img = Image.open(io.BytesIO(result.png))
    assert img.format == "PNG" and img.size == tuple(result.size)
    return np.asarray(img.convert("RGB"))


def assert_figures_inside(result, scene_bg) -> None:
    """Every tile has a figure, drawn (not just boxed), at least a pixel inside its tile."""
    arr = sheet_pixels(result)
    for tile in result.tiles:
        x0, y0, x1, y1 = tile.box
        assert tile.figure_box is not None, tile  # non-empty figure in every tile
        fx0, fy0, fx1, fy1 = tile.figure_box
        w, h = x1 - x0, y1 - y0
        assert fx0 >= 1 and fy0 >= 1 and fx1 <= w - 1 and fy1 <= h - 1, tile  # fully inside
        crop = arr[y0:y1, x0:x1]
        assert (np.abs(crop.astype(int) - scene_bg).sum(axis=-1) > 60).mean() > 0.01  # figure drawn
