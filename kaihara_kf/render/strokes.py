"""The motion cues' lines, projected with each tile's camera and drawn with numpy under the figures.

Trails and the root path (:mod:`kaihara_kf.render.cues`) are 3-D geometry; this
module projects it with the tile's own orthographic camera (the one the renderer
drew the figure with, so a trail ends exactly at its hand or foot) and rasterises it
into coverage layers of the atlas, one per colour: each line is sampled every
:data:`SAMPLE_FRACTION` of its width (at least :data:`SAMPLE_PX`) and every sample stamps an antialiased disc
(coverage ``clip(w/2 + 0.5 − distance, 0, 1)`` times its alpha), the strongest stamp
winning, so a line crossing itself does not darken and its width stays constant.
Everything is clipped to the line's own tile: a trail leaving its tile never shows
in the neighbour's.

Why projected and not drawn by the GL renderer: the cues are illustrations laid
*behind* the figure (the compositor puts them between floor and figure, so the body
always hides them), they fade with true alpha over the floor shadow and each other,
they keep one pixel width at any scale, and numpy on the CPU gives the same bytes
under OSMesa and EGL by construction; a few thousand samples cost a few
milliseconds, where tubes would be thousands of extra instanced cylinders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .figures import CENTRE, LEFT, RIGHT

if TYPE_CHECKING:
    from .atlas import RenderedTiles
    from .cues import SheetCues
    from .plan import TilePlan
    from .scenes import Scene

__all__ = ["Strokes", "SAMPLE_PX", "TRAIL_ALPHA", "trail_width", "draw_strokes", "stamp_lines"]

#: Spacing of the samples along a line: this fraction of its width, at least half a pixel
#: (the envelope of the stamps then stays within a few hundredths of a pixel of the line's
#: edge, and its middle is solid).
SAMPLE_FRACTION = 0.3
SAMPLE_PX = 0.5
#: Opacity of a trail at its figure's frame; it fades towards the past as (time fraction)^1.5.
TRAIL_ALPHA = 0.9
#: The root path, in the label colour: opacity of the line and of the keyframe marks in the
#: overlay, and in tiles (where every tile shows the whole clip's path: lighter, so it stays floor).
PATH_ALPHA = {"overlay": 0.55, "tiles": 0.3}
MARK_ALPHA = {"overlay": 0.8, "tiles": 0.55}


@dataclass(frozen=True, eq=False)
class Strokes:
    """The cue lines of a sheet, composited, at the atlas pixels they touch.

    Attributes
    ----------
    index : (n,) int64
        Sorted flat indices of the atlas pixels (``y * Wa + x``).
    rgb : (n, 3) float32
        Premultiplied colour, sRGB 0..1.
    alpha : (n,) float32
    """

    index: np.ndarray
    rgb: np.ndarray
    alpha: np.ndarray


def trail_width(plan: TilePlan) -> float:
    """Trail width in pixels: 60 % of a limb's radius, between 1.5 and 4 px."""
    r_px = plan.body.radius / plan.camera.metres_per_pixel
    return float(min(max(0.6 * r_px, 1.5), 4.0))


def _samples(xy: np.ndarray, alpha: np.ndarray, line: np.ndarray, size, reach: float, step: float):
    """Points every ``step`` pixels along the polylines ``xy`` ``(n, 2)`` (``line`` ``(n,)`` ids).

    Returns ``(points (m, 2), alpha (m,), source (m,))``: the start and evenly spaced
    interior points of every segment that comes within ``reach`` of the tile
    ``size = (w, h)``, and every polyline's last point; ``source`` is the index of the
    point each sample comes from (a segment's start).
    """
    w, h = size
    same = line[1:] == line[:-1]
    lo, hi = np.minimum(xy[:-1], xy[1:]), np.maximum(xy[:-1], xy[1:])
    near = (hi[:, 0] > -reach) & (lo[:, 0] < w + reach) & (hi[:, 1] > -reach) & (lo[:, 1] < h + reach)
    start = np.nonzero(same & near)[0]
    p0, p1 = xy[start], xy[start + 1]
    a0, a1 = alpha[start], alpha[start + 1]
    n = np.maximum(np.ceil(np.linalg.norm(p1 - p0, axis=1) / step), 1).astype(np.int64)
    seg = np.repeat(np.arange(len(p0)), n)
    first = np.repeat(np.cumsum(n) - n, n)
    t = ((np.arange(len(seg)) - first) / n[seg])[:, None]
    last = np.nonzero(np.append(~same, True))[0]  # the end point of every polyline (and lone points)
    pts = np.concatenate([p0[seg] + t * (p1 - p0)[seg], xy[last]])
    al = np.concatenate([a0[seg] + t[:, 0] * (a1 - a0)[seg], alpha[last]])
    return pts, al, np.concatenate([start[seg], last])


def stamp_lines(coverage: np.ndarray, xy, alpha, line, origin, size, width: float, hit=None) -> None:
    """Draw polylines into ``coverage`` ``(Ha, Wa)`` float32 in place (the strongest stamp wins).

    ``xy`` ``(n, 2)`` pixel coordinates inside each polyline's tile, ``alpha`` ``(n,)``
    opacity at each point (linear between points), ``line`` ``(n,)`` which polyline a
    point belongs to (consecutive points of one line are joined; a line of one point
    is a dot of diameter ``width``), ``origin`` ``(n, 2)`` int its tile's top-left in
    the atlas, ``size`` ``(w, h)`` the tile size. Nothing is drawn outside a line's tile.
    ``hit`` ``(Ha, Wa)`` bool, if given, is set wherever a stamp lands.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if len(xy) == 0:
        return
    w, h = size
    hw = 0.5 * float(width)
    # Pixel centres within hw + 0.5 of a sample in pixel ix lie in ix - reach .. ix + reach.
    reach = int(math.floor(hw + 1.0))
    step = max(SAMPLE_PX, SAMPLE_FRACTION * float(width))
    pts, al, src = _samples(xy, np.asarray(alpha, dtype=np.float64), np.asarray(line), size, reach + 1, step)
    org = np.asarray(origin, dtype=np.int64)[src]
    # A stamp fainter than a quarter of a level changes no byte: skip it (a trail's oldest end).
    keep = ((pts[:, 0] > -reach) & (pts[:, 0] < w + reach) & (pts[:, 1] > -reach) & (pts[:, 1] < h + reach)
            & (al > 0.25 / 255))
    pts, al, org = pts[keep].astype(np.float32), al[keep].astype(np.float32), org[keep]
    d = np.arange(-reach, reach + 1, dtype=np.int64)
    centre = d.astype(np.float32) + np.float32(0.5)  # pixel centres relative to the sample's pixel
    W = coverage.shape[1]
    offsets = (d[:, None] * W + d[None, :]).ravel()  # the stamp's pixels, as flat index offsets
    flat = coverage.reshape(-1)
    edge = np.float32(hw + 0.5)
    chunk = max(1, (1 << 19) // len(d) ** 2)  # bounds the temporaries
    for c in range(0, len(pts), chunk):  # usually one
        p, a, o = pts[c:c + chunk], al[c:c + chunk], org[c:c + chunk]
        cell = np.floor(p)
        cx, cy = cell[:, 0].astype(np.int64), cell[:, 1].astype(np.int64)
        ex = centre[None, :] - (p[:, 0] - cell[:, 0])[:, None]
        ey = centre[None, :] - (p[:, 1] - cell[:, 1])[:, None]
        cov = ((edge - np.sqrt(ey[:, :, None] ** 2 + ex[:, None, :] ** 2)) * a[:, None, None]).reshape(len(p), -1)
        ok = cov > 0
        edge_of_tile = (cx < reach) | (cx >= w - reach) | (cy < reach) | (cy >= h - reach)
        if edge_of_tile.any():  # stamps of samples near a tile's border: only the pixels inside it
            inside = ((((cx[:, None] + d[None, :]) >= 0) & ((cx[:, None] + d[None, :]) < w))[:, None, :]
                      & (((cy[:, None] + d[None, :]) >= 0) & ((cy[:, None] + d[None, :]) < h))[:, :, None])
            ok &= inside.reshape(len(p), -1) | ~edge_of_tile[:, None]
        base = (cy + o[:, 1]) * W + (cx + o[:, 0])
        idx = (base[:, None] + offsets[None, :])[ok]
        np.maximum.at(flat, idx, np.minimum(cov[ok], np.float32(1.0)))
        if hit is not None:
            hit.reshape(-1)[idx] = True


def _rgb01(rgb) -> np.ndarray:
    return np.asarray(rgb, dtype=np.float32) / np.float32(255.0)


def _project(plan: TilePlan, points: np.ndarray, tiles: np.ndarray) -> np.ndarray:
    """``(n, 2)`` pixel coordinates of ``points`` ``(n, 3)``, each in its own tile (``Camera.project``)."""
    cam = plan.camera
    d = points - cam.targets[tiles]
    x = (d @ cam.view.right) / cam.half_width
    y = (d @ cam.view.up) / cam.half_height
    return np.stack([(x + 1) * 0.5 * cam.width, (1 - y) * 0.5 * cam.height], axis=-1)


def _lines(pieces) -> tuple:
    """``(points (n, 3), line ids (n,), fraction along each line (n,))`` of a list of ``(m_i, 3)`` arrays."""
    n = np.array([len(p) for p in pieces], dtype=np.int64)
    ids = np.repeat(np.arange(len(n)), n)
    first = np.repeat(np.cumsum(n) - n, n)
    frac = (np.arange(len(ids)) - first) / np.maximum(n[ids] - 1, 1)
    return np.concatenate(pieces), ids, frac


def _path_layers(plan: TilePlan, cues: SheetCues, rendered: RenderedTiles, width: float, hit: np.ndarray) -> list:
    """The root path's line and its marks as ``[(coverage (Ha, Wa), rgb key)]``, drawn once and placed per tile.

    Every tile shows the same world path, moved by the difference of the tile targets
    (one view, one scale): it is drawn once on a canvas with tile 0's camera and copied
    into each tile at that offset rounded to whole pixels (at most half a pixel from
    its exact place; in the overlay, exact). Drawing it per tile would cost the whole
    clip's path once per tile.
    """
    cam, path = plan.camera, cues.root_path
    assert path is not None  # called only for a sheet with a root path
    kind = "overlay" if plan.layout == "overlay" else "tiles"
    t0 = int(path.tiles[0])
    here = cam.targets[t0][None]
    shifts = np.round(_project(plan, np.repeat(here, len(path.tiles), axis=0), path.tiles)
                      - cam.project(here, t0)).astype(np.int64)  # (T, 2) whole pixels
    out = []
    for pts, alpha, ids, w, key in ((path.points, PATH_ALPHA[kind], None, max(1.4, 0.5 * width), "path"),
                                    (path.marks, MARK_ALPHA[kind], "dots", max(2.6, 1.2 * width), "mark")):
        xy = cam.project(pts, t0)
        reach = int(math.ceil(0.5 * w)) + 2
        c0 = np.floor(xy.min(axis=0)).astype(np.int64) - reach
        cw, ch = (np.ceil(xy.max(axis=0)).astype(np.int64) - c0 + reach + 1).tolist()
        canvas = np.zeros((ch, cw), np.float32)
        line = np.arange(len(xy)) if ids == "dots" else np.zeros(len(xy), np.int64)
        stamp_lines(canvas, xy - c0, np.full(len(xy), alpha), line, np.zeros((len(xy), 2), np.int64), (cw, ch), w)
        cov = np.zeros(hit.shape, np.float32)
        for t, shift in zip(path.tiles.tolist(), shifts):  # per tile: one slice copy
            _blit(cov, hit, canvas, c0 + shift, rendered.origins[t], (cam.width, cam.height))
        out.append((cov, key))
    return out


def _blit(cov: np.ndarray, hit: np.ndarray, canvas: np.ndarray, at, origin, size) -> None:
    """Copy the part of ``canvas`` whose top-left lies at tile pixel ``at`` that falls inside the tile."""
    (x0, y0), (ox, oy), (w, h) = np.asarray(at).tolist(), np.asarray(origin).tolist(), size
    ch, cw = canvas.shape
    sx0, sy0, sx1, sy1 = max(0, x0), max(0, y0), min(w, x0 + cw), min(h, y0 + ch)
    if sx1 <= sx0 or sy1 <= sy0:
        return
    src = canvas[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0]
    dst = cov[oy + sy0:oy + sy1, ox + sx0:ox + sx1]
    np.maximum(dst, src, out=dst)
    hit[oy + sy0:oy + sy1, ox + sx0:ox + sx1] |= src > 0


def _trail_lines(plan: TilePlan, cues: SheetCues, origins: np.ndarray, width: float):
    """``[(points, alpha, ids, origins, width, side)]`` of the trails, one entry per side."""
    out = []
    for side in (CENTRE, LEFT, RIGHT):
        trails = [t for t in cues.trails if t.side == side]
        if not trails:
            continue
        pts, ids, frac = _lines([t.points for t in trails])
        tiles = np.array([t.tile for t in trails], dtype=np.int64)[ids]
        # Fading towards the past: opaque at the pose, clear at the previous frame.
        alpha = TRAIL_ALPHA * np.array([t.opacity for t in trails])[ids] * frac ** 1.5
        out.append((_project(plan, pts, tiles), alpha, ids, origins[tiles], width, side))
    return out


def draw_strokes(plan: TilePlan, cues: SheetCues, rendered: RenderedTiles, scene: Scene) -> Strokes | None:
    """The root path (line, then keyframe marks) and the trails (centre, left, right), composited in that order.

    None when there is nothing to draw.
    """
    width = trail_width(plan)
    lines = _trail_lines(plan, cues, rendered.origins, width)
    if cues.root_path is None and not lines:
        return None
    colours = {"path": scene.labels.colour, "mark": scene.labels.colour, CENTRE: scene.figure.centre,
               LEFT: scene.figure.left, RIGHT: scene.figure.right}
    size = (plan.camera.width, plan.camera.height)
    hit = np.zeros(rendered.atlas.shape[:2], dtype=bool)
    layers = []
    if cues.root_path is not None:
        layers += [(cov, _rgb01(colours[key])) for cov, key in _path_layers(plan, cues, rendered, width, hit)]
    for xy, alpha, ids, org, w, key in lines:  # at most three
        cov = np.zeros(hit.shape, np.float32)
        stamp_lines(cov, xy, alpha, ids, org, size, w, hit=hit)
        layers.append((cov, _rgb01(colours[key])))
    index = np.flatnonzero(hit)
    rgb = np.zeros((len(index), 3), np.float32)
    a_out = np.zeros(len(index), np.float32)
    for cov, c in layers:  # "over", premultiplied, in order
        a = cov.reshape(-1)[index]
        keep = np.float32(1.0) - a
        rgb *= keep[:, None]
        rgb += a[:, None] * c[None, :]
        a_out *= keep
        a_out += a
    return Strokes(index=index, rgb=rgb, alpha=a_out)
