"""The score plot under a grid sheet: the selection score over time, the keyframes marked.

Labelled from ``params["score_label"]``/``["score_unit"]``, else the method's
entry in ``selection.SCORE_LABELS``; the time axis has at most ~11 ticks at a
1-2-2.5-5 step for any frame rate; frames without a finite score are a red band,
not zero. :func:`kaihara_kf.render.page.draw_page` calls :func:`draw_plot` in the
box :func:`~kaihara_kf.render.page.layout_page` reserved.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .labels import count, fit, mix, text_width

if TYPE_CHECKING:
    from .scenes import Scene
    from .sheet import SheetInput

__all__ = ["draw_plot", "score_title", "nice_step"]


def nice_step(span: float, max_ticks: int = 10) -> float:
    """A 1-2-2.5-5 × 10^n step giving at most ``max_ticks`` intervals over ``span`` (any span)."""
    if not (math.isfinite(span) and span > 0):
        return 1.0
    raw = span / max_ticks
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * mag >= raw * (1 - 1e-12):
            return m * mag
    return 10.0 * mag


def score_title(inp: SheetInput) -> str:
    """What the plotted score is: ``params["score_label"]`` (+ ``score_unit``), else the
    method's entry in ``selection.SCORE_LABELS``, else "selection score (METHOD)"; then
    how many frames have no finite score, if any."""
    from .. import selection

    p = inp.params
    method = p.get("method")
    label = p.get("score_label") or selection.SCORE_LABELS.get(method or "kaihara")
    if not label:
        label = f"selection score ({method})" if method else "selection score"
    unit = p.get("score_unit")
    title = f"{label} ({unit})" if unit else str(label)
    n_bad = int((~np.isfinite(np.asarray(inp.score, dtype=np.float64))).sum())
    return f"{title} · {count(n_bad, 'frame')} without a finite score (red)" if n_bad else title


def draw_plot(draw, box, inp: SheetInput, scene: Scene, accent, font, keyframes):
    """The score over time with the keyframes marked; frames without a finite score are shown, not hidden."""
    x0, y0, x1, y1 = box
    lab = scene.labels.colour
    grey = mix(lab, scene.sheet.background, 0.6)
    warn = (0xC0, 0x20, 0x20)
    F = inp.n_frames
    raw = np.asarray(inp.score, dtype=np.float64).reshape(-1)
    finite = np.isfinite(raw)
    draw.text((x0, y0), fit(font, score_title(inp), x1 - x0), font=font, fill=lab)
    th = font.size + 4
    px0, px1 = x0 + 44, x1 - 8
    py0, py1 = y0 + th + 2 * (font.size + 3), y1 - font.size - 8  # two rows of numbers above, time axis below
    s = np.where(finite, raw, 0.0)
    smax = float(s.max()) if len(s) and float(s.max()) > 0 else 1.0
    smin = min(float(s.min()) if len(s) else 0.0, 0.0)
    span = smax - smin if smax > smin else 1.0
    fx = lambda f: px0 + (px1 - px0) * (f / max(F - 1, 1))  # noqa: E731
    fy = lambda v: py1 - (py1 - py0) * ((v - smin) / span)  # noqa: E731
    draw.rectangle([px0, py0, px1, py1], outline=grey)
    n_cols = max(2, min(F, int(px1 - px0)))
    cols = np.linspace(0, max(F - 1, 0), n_cols)
    idx = np.clip(np.round(cols).astype(np.int64), 0, max(len(raw) - 1, 0))
    vals = np.interp(cols, np.arange(len(s)), s) if len(s) > 1 else np.zeros_like(cols)
    ok = finite[idx] if len(raw) else np.ones(n_cols, dtype=bool)
    xs = [fx(c) for c in cols.tolist()]
    fill = mix(accent, scene.sheet.background, 0.82)
    line = mix(accent, lab, 0.5)
    # The curve in runs of finite values; each gap is a red band, not a zero.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    for a, b in zip(edges[::2].tolist(), edges[1::2].tolist()):  # runs of finite columns
        pts = [(xs[i], fy(float(vals[i]))) for i in range(a, b)]
        if len(pts) > 1:
            draw.polygon([(pts[0][0], py1)] + pts + [(pts[-1][0], py1)], fill=fill)
            draw.line(pts, fill=line, width=1)
        else:
            draw.line([(pts[0][0], py1), pts[0]], fill=line, width=1)
    bad = np.flatnonzero(np.diff(np.concatenate([[0], (~ok).astype(np.int8), [0]])))
    for a, b in zip(bad[::2].tolist(), bad[1::2].tolist()):  # runs of non-finite columns
        draw.rectangle([xs[a], py0 + 1, max(xs[b - 1], xs[a] + 1), py1 - 1], fill=mix(warn, scene.sheet.background, 0.7))
    draw.text((x0, py0 - 2), f"{smax:.3g}", font=font, fill=lab)
    draw.text((x0, py1 - font.size), f"{smin:.3g}" if smin < 0 else "0", font=font, fill=lab)
    # Time axis: at most ~10 ticks at a 1-2-5 step whatever the duration (fps may be extreme).
    dur = (F - 1) / inp.fps if F > 1 and inp.fps > 0 else 0.0
    if math.isfinite(dur) and dur > 0:
        step = nice_step(dur)
        for t in (np.arange(int(math.floor(dur / step + 1e-9)) + 1) * step).tolist():  # ≤ 11 ticks
            x = fx(t * inp.fps)
            draw.line([(x, py1), (x, py1 + 3)], fill=grey)
            label = f"{t:g} s"
            draw.text((min(max(x - text_width(font, label) / 2, px0), px1 - text_width(font, label)), py1 + 4),
                      label, font=font, fill=lab)
    for u in inp.uniform:
        x = fx(int(u))
        draw.line([(x, py1 - 6), (x, py1)], fill=mix(lab, scene.sheet.background, 0.3), width=2)
    ends = [-1e9, -1e9]  # right end of the last number in each of two label rows
    for i, k in enumerate(keyframes):
        k = int(k)
        x = fx(k)
        y = fy(float(s[k])) if 0 <= k < len(s) else py1
        label = str(i + 1)
        lw = text_width(font, label)
        row = 0 if x - lw / 2 > ends[0] + 2 else 1
        ends[row] = x + lw / 2
        top = py0 - (font.size + 3) * (row + 1)
        draw.line([(x, top + font.size + 2), (x, py1)], fill=accent, width=1)
        draw.ellipse([x - 3, y - 3, x + 3, y + 3], fill=accent)
        draw.text((x - lw / 2, top), label, font=font, fill=accent)
