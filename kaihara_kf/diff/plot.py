"""The deviation plot under a diff sheet: how far NEW is from OLD at every moment.

The largest joint deviation of the pose (filled, in the accent colour) and of the
placement (a grey line) over NEW's time, the tolerance as a dashed line, the pose's
changed ranges shaded in the mark colour, and the sheet's tiles numbered where they
are. Drawn with Pillow into the box :mod:`kaihara_kf.diff.picture` reserves; the time
axis is the render plot's (:func:`kaihara_kf.render.plot.nice_step`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["draw_deviation", "PLOT_HEIGHT"]

#: Pixels of the plot box.
PLOT_HEIGHT = 150


def draw_deviation(draw, box, result, tile_frames, scene, font, *, accent, mark) -> None:
    """Draw the plot of ``result`` (a :class:`~kaihara_kf.diff.model.MotionDiff`) in ``box``.

    ``tile_frames``: NEW's frame of each tile of the sheet, numbered 1.. in the plot.
    """
    from ..render.labels import fit, mix, text_width
    from ..render.plot import nice_step

    x0, y0, x1, y1 = box
    lab = scene.labels.colour
    bg = scene.sheet.background
    grey = mix(lab, bg, 0.6)
    tol_cm = result.tolerance_m * 100
    title = f"largest joint deviation, cm: pose (filled) · placement (line) · tolerance {tol_cm:g} cm (dashed)"
    draw.text((x0, y0), fit(font, title, x1 - x0), font=font, fill=lab)
    px0, px1 = x0 + 44, x1 - 8
    py0, py1 = y0 + 2 * (font.size + 4), y1 - font.size - 8
    frames = result.timeline.frames
    T = len(frames)
    fps = result.new.fps
    last = max(result.new.n_frames - 1, 1)
    pose = result.pose_per_frame * 100
    place = result.placement_deviation * 100
    top = max(float(pose.max()) if T else 0.0, float(place.max()) if T else 0.0, 2 * tol_cm)
    step = nice_step(top, max_ticks=4)
    top = step * math.ceil(top / step - 1e-9)
    fx = lambda f: px0 + (px1 - px0) * (f / last)  # noqa: E731
    fy = lambda v: py1 - (py1 - py0) * (min(v, top) / top)  # noqa: E731
    shade = mix(mark, bg, 0.78)
    for rng in result.ranges:  # changed pose ranges, a few
        draw.rectangle([fx(rng.start) - 0.5, py0 + 1, max(fx(rng.end) + 0.5, fx(rng.start) + 1.5), py1 - 1], fill=shade)
    draw.rectangle([px0, py0, px1, py1], outline=grey)
    for k in range(1, int(round(top / step))):  # horizontal grid
        y = fy(k * step)
        draw.line([(px0 + 1, y), (px1 - 1, y)], fill=mix(grey, bg, 0.6))
    if T:
        n_cols = max(2, min(T, int(px1 - px0)))
        rows = np.linspace(0, T - 1, n_cols)
        xs = [fx(f) for f in np.interp(rows, np.arange(T), frames).tolist()]
        # Column maxima so a one-frame spike survives the thinning.
        edges = np.linspace(0, T, n_cols + 1).astype(np.int64)
        peak = np.maximum.reduceat(pose, np.minimum(edges[:-1], T - 1))
        peak_place = np.maximum.reduceat(place, np.minimum(edges[:-1], T - 1))
        pts = [(x, fy(float(v))) for x, v in zip(xs, peak.tolist())]
        draw.polygon([(pts[0][0], py1)] + pts + [(pts[-1][0], py1)], fill=mix(accent, bg, 0.7))
        draw.line(pts, fill=mix(accent, lab, 0.3), width=1)
        draw.line([(x, fy(float(v))) for x, v in zip(xs, peak_place.tolist())], fill=mix(lab, bg, 0.35), width=1)
    ty = fy(tol_cm)
    for xa in np.arange(px0, px1, 8.0).tolist():  # dashed tolerance line
        draw.line([(xa, ty), (min(xa + 4, px1), ty)], fill=mark, width=1)
    for k in range(int(round(top / step)) + 1):
        v = k * step
        label = f"{v:g}"
        draw.text((px0 - 6 - text_width(font, label), fy(v) - font.size / 2), label, font=font, fill=lab)
    duration = last / fps
    tstep = nice_step(duration)
    for t in (np.arange(int(math.floor(duration / tstep + 1e-9)) + 1) * tstep).tolist():  # ≤ 11 ticks
        x = fx(t * fps)
        draw.line([(x, py1), (x, py1 + 3)], fill=grey)
        label = f"{t:g} s"
        draw.text((min(max(x - text_width(font, label) / 2, px0), px1 - text_width(font, label)), py1 + 4),
                  label, font=font, fill=lab)
    ends = -1e9
    for i, frame in enumerate(tile_frames):  # the tiles' moments, numbered as on the sheet
        x = fx(frame)
        label = str(i + 1)
        lw = text_width(font, label) + 4
        lx = max(x - lw / 2, ends + 1)
        ends = lx + lw
        draw.line([(x, py0 - 2), (x, py1)], fill=accent, width=1)
        draw.rectangle([lx, py0 - font.size - 5, lx + lw, py0 - 2], fill=accent)
        draw.text((lx + 2, py0 - font.size - 4), label, font=font, fill=scene.tile.background)
