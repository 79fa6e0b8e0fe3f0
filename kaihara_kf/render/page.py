"""The page: where header, tiles, captions, badges and the score plot go, and drawing it.

:func:`layout_page` decides every position (no pixels): the header (clip name,
colour key, one or two lines of facts), the section titles, each tile's place
with its number badge and caption, and the score plot's box. :func:`draw_page`
paints that layout: tiles copied in with numpy, then boxes and text with Pillow,
then the score plot (:mod:`kaihara_kf.render.plot`). Every text of a sheet is drawn
here, measured with the fonts of :mod:`kaihara_kf.render.labels`, in a fixed order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .compose import filled
from .labels import accent, caption, count, fit, load_font, mix, seconds, text_width, wrap
from .plan import CARD_COLUMNS, STRIP_COLUMNS
from .plot import draw_plot

if TYPE_CHECKING:
    from .compose import ComposedTiles
    from .plan import TilePlan
    from .scenes import Scene
    from .sheet import SheetInput

__all__ = ["TileInfo", "TextItem", "BoxItem", "TilePlacement", "PageLayout", "layout_page", "draw_page",
           "HEADER_LINES"]

#: Most lines the header's facts may take before the page widens for them (a card: one).
HEADER_LINES = 2


# --- lay out ------------------------------------------------------------------------------

@dataclass(frozen=True)
class TextItem:
    """One string: ``(x, y)`` top-left, ``font`` 'label' | 'title', ``colour`` RGB."""

    x: float
    y: float
    text: str
    font: str
    colour: tuple


@dataclass(frozen=True)
class BoxItem:
    """A filled rectangle ``(x0, y0, x1, y1)`` (number badges, the colour key)."""

    box: tuple
    colour: tuple


@dataclass(frozen=True)
class TilePlacement:
    """Tile ``tile`` of the plan at ``(x, y)`` on the page."""

    tile: int
    x: int
    y: int


@dataclass(frozen=True, eq=False)
class PageLayout:
    """Where everything goes on the page; :func:`draw_page` only paints it.

    Attributes
    ----------
    size : tuple[int, int]
    placements : tuple[TilePlacement, ...]
    texts : tuple[TextItem, ...]
    boxes : tuple[BoxItem, ...]
    plot : tuple[int, int, int, int] or None
        The score plot's box.
    """

    size: tuple
    placements: tuple
    texts: tuple
    boxes: tuple
    plot: tuple | None


def _columns(layout: str, scene: Scene, n: int) -> int:
    if layout == "strip":
        return n if n <= STRIP_COLUMNS else -(-n // 2)
    if layout == "card":
        return n if n <= CARD_COLUMNS else -(-n // 2)
    if layout == "overlay":
        return 1
    if scene.sheet.columns == 0 or n <= scene.sheet.columns:
        return n
    rows = -(-n // scene.sheet.columns)
    return -(-n // rows)  # rows as even as they go: 9 keyframes read as 5 + 4, not 8 + 1


def _header_parts(inp: SheetInput, plan: TilePlan) -> list:
    p = inp.params
    n_all = len(inp.keyframes)
    dur = inp.n_frames / inp.fps
    shown = len(plan.keyframes)
    if plan.layout == "card":  # one short line: what the card shows first
        return [f"{shown} of {n_all} key poses" if shown < n_all else count(n_all, "key pose"), seconds(dur),
                count(inp.n_frames, "frame")]
    how_many = f"{shown} of {n_all} keyframes (most important)" if shown < n_all else count(n_all, "keyframe")
    if p.get("auto_count"):
        how_many += " (adaptive)"
    parts = [count(inp.n_frames, "frame"), seconds(dur), f"{inp.fps:g} fps", how_many]
    if p.get("method"):
        parts.append(f"method {p['method']}")
    # δ and γ mean something only to the paper's method; elsewhere they would mislead.
    if p.get("delta_frames") is not None and p.get("method", "kaihara") == "kaihara":
        delta, gamma = p["delta_frames"], p.get("gamma_frames", 0)
        parts.append(f"δ {delta:g}, γ {gamma:g} {'frame' if delta == gamma == 1 else 'frames'}")
    v = plan.view
    parts.append(f"view {v.mode} (az {v.azimuth:.0f}°, el {v.elevation:.0f}°)")
    return parts


def _header_width(font, parts, max_lines: int) -> int:
    """The narrowest width at which ``parts`` wrap into at most ``max_lines`` lines, none cut."""
    lo = max(text_width(font, part) for part in parts)
    hi = max(lo, text_width(font, " · ".join(parts)))
    while lo < hi:  # greedy filling: never more lines on a wider line, so bisect
        mid = (lo + hi) // 2
        if len(wrap(font, parts, mid)) <= max_lines:
            hi = mid
        else:
            lo = mid + 1
    return lo


def layout_page(inp: SheetInput, plan: TilePlan, scene: Scene) -> PageLayout:
    """Header, section titles, tiles with captions and the plot, top to bottom.

    The page is as wide as its tiles, at least as wide as the score plot needs
    (360 px) or a card's three tiles, and at least as wide as the header needs to
    say its facts in :data:`HEADER_LINES` lines (one on a card); a strip narrower
    than its page (one tile and a long header) is centred.
    """
    st = scene.sheet
    layout = plan.layout
    font = load_font(scene.labels.size)
    pad = st.padding
    tw = plan.camera.width
    cols = _columns(layout, scene, len(plan.keyframes))
    content_w = cols * tw + (cols - 1) * pad
    min_w = {"strip": 0 if not st.plot else 360, "card": CARD_COLUMNS * tw + (CARD_COLUMNS - 1) * pad}.get(layout, 360)
    parts = _header_parts(inp, plan) if st.header else []
    max_lines = 1 if layout == "card" else HEADER_LINES
    header_w = _header_width(font, parts, max_lines) if parts else 0
    W = max(content_w, min_w, header_w) + 2 * pad
    texts: list[tuple] = []
    boxes: list[tuple] = []
    y = pad
    if parts:
        y = _layout_header(inp, scene, parts, max_lines, W, texts, boxes)
    left = pad + (W - 2 * pad - content_w) // 2 if layout == "strip" else pad
    placements, y = _layout_tiles(inp, plan, scene, cols, left, y, texts, boxes)
    plot = None
    if st.plot and layout != "card":
        plot = (pad, y, W - pad, y + st.plot_height)
        y += st.plot_height + pad
    return PageLayout(size=(int(W), int(y)), placements=tuple(placements), texts=tuple(texts), boxes=tuple(boxes),
                      plot=plot)


def _layout_header(inp: SheetInput, scene: Scene, parts, max_lines: int, W: int, texts: list, boxes: list) -> int:
    """Title, colour key and fact lines into ``texts``/``boxes``; returns the y below the header."""
    st, fs = scene.sheet, scene.figure
    font = load_font(scene.labels.size)
    bold = load_font(int(round(scene.labels.size * 1.5)), bold=True)
    pad, lab = st.padding, scene.labels.colour
    y = pad
    key_w = 2 * (font.size + 14) + text_width(font, "left") + text_width(font, "right")
    texts.append(TextItem(pad, y, fit(bold, inp.name, W - 2 * pad - key_w), "title", lab))
    kx = W - pad
    for label, rgb in (("right", fs.right), ("left", fs.left)):  # the colour key, right-aligned
        kx -= text_width(font, label)
        texts.append(TextItem(kx, y + bold.size - font.size, label, "label", lab))
        kx -= font.size + 4
        boxes.append(BoxItem((kx, y + bold.size - font.size + 2, kx + font.size - 2, y + bold.size), rgb))
        kx -= 10
    lines = wrap(font, parts, W - 2 * pad)[:max_lines]
    for i, line in enumerate(lines):
        texts.append(TextItem(pad, y + bold.size + 4 + i * (font.size + 3), line, "label",
                              mix(lab, st.background, 0.2)))
    return y + bold.size + 4 + (font.size + 3) * len(lines) + 5


def _layout_tiles(inp: SheetInput, plan: TilePlan, scene: Scene, cols: int, left: int, y: int,
                  texts: list, boxes: list) -> tuple[list, int]:
    """Section titles, tiles and their captions from ``y`` down; returns the placements and the y below."""
    layout, pad, lab = plan.layout, scene.sheet.padding, scene.labels.colour
    font = load_font(scene.labels.size)
    dim = mix(lab, scene.sheet.background, 0.25)
    badge = accent(scene)
    tw, th = plan.camera.width, plan.camera.height
    cap_h = font.size + 6
    label_rows = 2 if layout == "overlay" else 1
    if layout == "overlay":
        sections = [("overlay", "Logical keyframes along the path of travel, early (faded) to late")]
    else:
        sections = [("keyframes", f"Logical keyframes ({len(plan.keyframes)}, in time order)")]
        if "uniform" in plan.rows:
            sections.append(("uniform", f"Evenly spaced frames ({plan.rows.count('uniform')}, for comparison)"))
    show_titles = layout in ("grid", "overlay")
    kf_number = {int(k): i + 1 for i, k in enumerate(plan.keyframes)}
    placements = []
    for name, title in sections:
        if show_titles:
            texts.append(TextItem(pad, y, title, "label", lab))
            y += font.size + 6
        group = [t for t, r in enumerate(plan.rows) if r == name]
        for r0 in range(0, len(group), cols):  # rows of tiles
            for c, t in enumerate(group[r0:r0 + cols]):
                x = left + c * (tw + pad)
                placements.append(TilePlacement(t, x, y))
                frame = int(plan.frames[t])
                if name == "keyframes":
                    num = str(kf_number[frame])
                    nw = text_width(font, num) + 6
                    boxes.append(BoxItem((x, y + th + 2, x + nw, y + th + cap_h), badge))
                    texts.append(TextItem(x + 3, y + th + 3, num, "label", scene.tile.background))
                    texts.append(TextItem(x + nw + 4, y + th + 3, caption(font, frame, inp.fps, tw - nw - 4),
                                          "label", lab))
                elif name == "uniform":
                    texts.append(TextItem(x, y + th + 3, caption(font, frame, inp.fps, tw), "label", dim))
                else:
                    texts.extend(_overlay_labels(inp, plan, font, x, y, cap_h, lab))
            y += th + cap_h * label_rows + pad
    return placements, y


def _overlay_labels(inp: SheetInput, plan: TilePlan, font, x: int, y: int, cap_h: int, colour) -> list:
    """Each pose's label under it, on the second line where it would touch its left neighbour."""
    w, h = plan.camera.width, plan.camera.height
    out = []
    prev_end = [-1e9, -1e9]
    for i, (k, lx) in enumerate(zip(plan.keyframes.tolist(), plan.label_x.tolist())):  # K labels
        text = f"{i + 1}: f{k} {seconds(k / inp.fps).replace(' ', '')}"
        wtxt = text_width(font, text)
        tx = min(max(x + lx - wtxt / 2, x), x + w - wtxt)
        line = 0 if tx > prev_end[0] + 4 else 1
        prev_end[line] = tx + wtxt
        out.append(TextItem(tx, y + h + 3 + line * cap_h, text, "label", colour))
    return out


# --- draw ------------------------------------------------------------------------------

@dataclass(frozen=True)
class TileInfo:
    """One tile as placed on the sheet.

    Attributes
    ----------
    frame : int
    row : str
        'keyframes' | 'uniform' | 'overlay'
    box : tuple[int, int, int, int]
        ``(x0, y0, x1, y1)`` of the tile in the sheet, pixels.
    figure_box : tuple[int, int, int, int] or None
        Bounding box of the figure's pixels inside the tile, or None if empty.
    trails : tuple[dict, ...]
        The trails drawn in the tile (:meth:`kaihara_kf.render.cues.Trail.to_dict`).
    ghosts : tuple[int, ...]
        The frames of the ghosts drawn in the tile.
    """

    frame: int
    row: str
    box: tuple
    figure_box: tuple | None
    trails: tuple = ()
    ghosts: tuple = ()


def draw_page(inp: SheetInput, plan: TilePlan, composed: ComposedTiles, page: PageLayout,
              scene: Scene) -> tuple[np.ndarray, tuple]:
    """Paint ``page``: tiles copied in with numpy, then badges, text and the plot with Pillow.

    Returns ``(rgb, tiles)``: the sheet ``(H, W, 3) uint8`` and a :class:`TileInfo`
    per placed tile.
    """
    from PIL import Image, ImageDraw

    W, H = page.size
    sheet = filled(H, W, scene.sheet.background)
    tw, th = plan.camera.width, plan.camera.height
    tiles = []
    for pl in page.placements:  # per tile: one slice copy
        sheet[pl.y:pl.y + th, pl.x:pl.x + tw] = composed.tile(pl.tile)
        tiles.append(TileInfo(frame=int(plan.frames[pl.tile]), row=plan.rows[pl.tile],
                              box=(pl.x, pl.y, pl.x + tw, pl.y + th), figure_box=composed.figure_boxes[pl.tile]))
    img = Image.fromarray(sheet, "RGB")
    draw = ImageDraw.Draw(img)
    fonts = {"label": load_font(scene.labels.size), "title": load_font(int(round(scene.labels.size * 1.5)), bold=True)}
    for b in page.boxes:
        draw.rectangle(list(b.box), fill=b.colour)
    for t in page.texts:
        draw.text((t.x, t.y), t.text, font=fonts[t.font], fill=t.colour)
    if page.plot is not None:
        draw_plot(draw, page.plot, inp, scene, accent(scene), fonts["label"], plan.keyframes)
    return np.asarray(img), tuple(tiles)
