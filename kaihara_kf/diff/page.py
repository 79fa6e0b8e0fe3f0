"""The diff sheet's page: header with verdict and colour key, numbered tiles with captions, the plot.

The same fonts, badges, colours and PNG writer as a contact sheet
(:mod:`kaihara_kf.render.labels`, :mod:`~kaihara_kf.render.compose`); the tiles come
composed from :mod:`kaihara_kf.diff.picture`, the plot from :mod:`kaihara_kf.diff.plot`.
"""

from __future__ import annotations

import numpy as np

from .report import verdict_line

__all__ = ["draw_sheet", "MIN_WIDTH"]

#: Narrowest page: the plot needs the room.
MIN_WIDTH = 560


def _key(scene):
    from .picture import GHOST_ALPHA, GHOST_RGB, MARK_ALPHA, MARK_RGB
    from ..render.labels import mix

    fs, white = scene.figure, scene.tile.background
    return (("NEW left", fs.left), ("NEW right", fs.right),
            ("OLD (ghost)", mix(white, GHOST_RGB, GHOST_ALPHA)), ("changed limb", mix(white, MARK_RGB, MARK_ALPHA)))


def _caption_two(result, row: int, parts, font, width: int) -> tuple[str, bool]:
    """The second caption line: the changed parts and the deviation, the placement's, or 'within'."""
    from ..render.labels import fit

    dev = float(result.pose_per_frame[row]) if result.pose_deviation.size else 0.0
    if dev <= result.tolerance_m:
        moved = float(result.placement_deviation[row]) if result.placement_deviation.size else 0.0
        if moved > result.tolerance_m:
            return fit(font, f"placement · {moved * 100:.1f} cm", width), True
        return fit(font, f"within {result.tolerance_m * 100:g} cm", width), False
    where = (parts[0] + (f" +{len(parts) - 1}" if len(parts) > 1 else "")) if parts else "pose"
    return fit(font, f"{where} · {dev * 100:.1f} cm", width), True


def draw_sheet(result, plan, atlas: np.ndarray, origins: np.ndarray, moments, parts, scene, *,
               name: str, ghost_placed: bool) -> tuple[np.ndarray, list]:
    """Lay out and paint the page; returns ``(rgb (H, W, 3) uint8, tile boxes on the page)``."""
    from PIL import Image, ImageDraw

    from ..render.compose import filled
    from ..render.labels import accent, caption, fit, load_font, mix, text_width, wrap
    from .picture import MARK_RGB
    from .plot import PLOT_HEIGHT, draw_deviation

    st, lab = scene.sheet, scene.labels.colour
    font = load_font(scene.labels.size)
    bold = load_font(int(round(scene.labels.size * 1.5)), bold=True)
    pad = st.padding
    tw, th = plan.camera.width, plan.camera.height
    T = len(moments)
    cols = max(1, min(T, 6))
    W = max(cols * tw + (cols - 1) * pad, MIN_WIDTH) + 2 * pad
    cap_h = font.size + 6
    texts, boxes = [], []  # (x, y, text, font, colour) and ((x0, y0, x1, y1), colour)
    y = pad
    texts.append((pad, y, fit(bold, f"What changed: {name}", W - 2 * pad), bold, lab))
    y += bold.size + 6
    kx = pad
    for label, rgb in _key(scene):  # the colour key
        boxes.append(((kx, y + 2, kx + font.size - 2, y + font.size), rgb))
        texts.append((kx + font.size + 2, y, label, font, lab))
        kx += font.size + 2 + text_width(font, label) + 14
    y += font.size + 5
    dim = mix(lab, st.background, 0.2)
    ghost = "OLD turned and shifted onto NEW (one rigid move explains the placement)" if ghost_placed else ""
    parts_line = [f"OLD {result.old.label}", f"NEW {result.new.label}"] + ([ghost] if ghost else [])
    verdict = verdict_line(result).replace(" — ", " · ").split(" · ")
    for line in wrap(font, verdict, W - 2 * pad)[:3] + wrap(font, parts_line, W - 2 * pad)[:2]:
        texts.append((pad, y, line, font, dim))
        y += font.size + 3
    y += 6
    badge = accent(scene)
    tile_boxes = []
    for i, ((row, _kind), p) in enumerate(zip(moments, parts)):
        c, r = i % cols, i // cols
        x, ty = pad + c * (tw + pad), y + r * (th + 2 * cap_h + pad)
        tile_boxes.append((x, ty, x + tw, ty + th))
        num = str(i + 1)
        nw = text_width(font, num) + 6
        boxes.append(((x, ty + th + 2, x + nw, ty + th + cap_h), badge))
        texts.append((x + 3, ty + th + 3, num, font, scene.tile.background))
        frame = int(result.timeline.frames[row])
        texts.append((x + nw + 4, ty + th + 3, caption(font, frame, result.new.fps, tw - nw - 4), font, lab))
        line, over = _caption_two(result, row, p, font, tw)
        texts.append((x, ty + th + cap_h + 1, line, font, MARK_RGB if over else mix(lab, st.background, 0.35)))
    n_rows = -(-T // cols) if T else 0
    y += n_rows * (th + 2 * cap_h + pad)
    plot_box = (pad, y, W - pad, y + PLOT_HEIGHT)
    H = y + PLOT_HEIGHT + pad
    sheet = filled(H, W, st.background)
    for (x0, y0, x1, y1), (ox, oy) in zip(tile_boxes, origins.tolist()):  # per tile: one slice copy
        sheet[y0:y1, x0:x1] = atlas[oy:oy + th, ox:ox + tw]
    img = Image.fromarray(sheet, "RGB")
    draw = ImageDraw.Draw(img)
    for box, colour in boxes:
        draw.rectangle(list(box), fill=colour)
    for x, ty, text, f, colour in texts:
        draw.text((x, ty), text, font=f, fill=colour)
    draw_deviation(draw, plot_box, result, [int(result.timeline.frames[r]) for r, _ in moments], scene, font,
                   accent=badge, mark=MARK_RGB)
    return np.asarray(img), tile_boxes
