"""Fonts and label text: which font, how wide a text is, fitting, wrapping, counts in words.

What :mod:`kaihara_kf.render.page` and :mod:`kaihara_kf.render.plot` write on a
sheet is measured here. Fixed fonts (DejaVu Sans, else Pillow's bundled font) with
the basic layout engine keep the bytes of a sheet the same on every run.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .scenes import Scene

__all__ = ["FONT_CANDIDATES", "load_font", "text_width", "fit", "wrap", "mix", "seconds", "caption", "count",
           "accent"]

FONT_CANDIDATES = (
    "/usr/share/fonts/truetype/dejavu/DejaVuSans{}.ttf",  # Debian/Ubuntu fonts-dejavu-core
    "/usr/share/fonts/dejavu/DejaVuSans{}.ttf",  # Fedora
    "/usr/share/fonts/TTF/DejaVuSans{}.ttf",  # Arch
    "/Library/Fonts/DejaVuSans{}.ttf",
)


@lru_cache(maxsize=16)
def load_font(size: int, bold: bool = False):
    """DejaVu Sans at ``size`` px from the first existing candidate, else Pillow's bundled font."""
    from PIL import ImageFont

    for pattern in FONT_CANDIDATES:
        path = pattern.format("-Bold" if bold else "")
        if Path(path).is_file():
            return ImageFont.truetype(path, size, layout_engine=ImageFont.Layout.BASIC)
    try:
        return ImageFont.load_default(size)
    except TypeError:  # Pillow < 10.1: fixed-size bitmap font
        return ImageFont.load_default()


def text_width(font, text: str) -> int:
    return int(math.ceil(font.getlength(text)))


def fit(font, text: str, width: int) -> str:
    if text_width(font, text) <= width:
        return text
    while text and text_width(font, text + "…") > width:
        text = text[:-1]
    return text + "…"


def wrap(font, parts, width: int, sep: str = " · ") -> list[str]:
    """Greedy line filling of ``parts`` joined by ``sep``; over-long parts are cut."""
    lines, cur = [], ""
    for part in parts:
        trial = part if not cur else cur + sep + part
        if cur and text_width(font, trial) > width:
            lines.append(cur)
            cur = part
        else:
            cur = trial
    if cur:
        lines.append(cur)
    return [fit(font, ln, width) for ln in lines]



def mix(a, b, t: float) -> tuple:
    return tuple(int(round(x * (1 - t) + y * t)) for x, y in zip(a, b))


def seconds(t: float, digits: int = 2) -> str:
    """A time for a label: ``10.73 s``; huge or odd values stay short (``1e+202 s``)."""
    if not math.isfinite(t):
        return "? s"
    return f"{t:.{digits}f} s" if abs(t) < 1e5 else f"{t:.3g} s"


def _captions(frame: int, fps: float) -> tuple:
    """Caption texts for a tile, longest first; the first that fits is drawn."""
    t = seconds(frame / fps)
    return (f"f{frame} · {t}", t, f"f{frame}")


def caption(font, frame: int, fps: float, width: int) -> str:
    options = _captions(frame, fps)
    for text in options:
        if text_width(font, text) <= width:
            return text
    return min(options, key=lambda s: text_width(font, s))


def count(n: int, noun: str) -> str:
    """``1 keyframe``, ``2 keyframes``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def accent(scene: Scene) -> tuple:
    """The badge and plot colour: the left limbs' colour, unless both sides look alike."""
    fs = scene.figure
    return fs.left if fs.left != fs.right else scene.labels.colour
