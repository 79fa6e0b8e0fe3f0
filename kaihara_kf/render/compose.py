"""Finished tile pictures from the renderer's atlas: floor under, figure over, with numpy.

The renderer gives premultiplied RGBA with a transparent background
(:mod:`kaihara_kf.render.atlas`); :func:`compose_tiles` lays each figure's floor
(:func:`kaihara_kf.render.floor.floor_layers`) over the tile background and the
figure over that ("over", premultiplied), on the whole atlas at once. Between floor
and figure an :class:`Underlay` may lie: the ghosts' atlas at its opacity
(:mod:`kaihara_kf.render.ghosts`), then the motion cues' lines
(:mod:`kaihara_kf.render.strokes`), so the figure always hides them. The sheet and
the animated preview both compose here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .floor import floor_layers

if TYPE_CHECKING:
    from .atlas import RenderedTiles
    from .plan import TilePlan
    from .scenes import Scene
    from .strokes import Strokes

__all__ = ["ComposedTiles", "Underlay", "compose_tiles", "filled"]


def _rgb01(rgb) -> np.ndarray:
    return np.asarray(rgb, dtype=np.float64) / 255.0


def filled(height: int, width: int, rgb) -> np.ndarray:
    """``(height, width, 3) uint8`` of one colour (one row built, then copied row by row:
    numpy broadcasts a 3-vector over a big array ~15x slower)."""
    row = np.tile(np.asarray(rgb, dtype=np.uint8), (max(width, 0), 1))
    out = np.empty((height, width, 3), dtype=np.uint8)
    out[:] = row[None]
    return out


@dataclass(frozen=True, eq=False)
class ComposedTiles:
    """Finished tile pictures: floor and figure over the tile background.

    Attributes
    ----------
    rgb : (Ha, Wa, 3) uint8
        The atlas of :class:`RenderedTiles`, composed.
    origins : (T, 2) int64
        ``(x, y)`` of each tile's top-left pixel in ``rgb``.
    figure_boxes : tuple
        Per tile, the figure's pixel box ``(x0, y0, x1, y1)`` inside the tile, or None.
    tile_size : tuple[int, int]
        ``(w, h)`` of every tile.
    """

    rgb: np.ndarray
    origins: np.ndarray
    figure_boxes: tuple
    tile_size: tuple

    def tile(self, t: int) -> np.ndarray:
        """``(h, w, 3) uint8`` view of tile ``t``."""
        (ox, oy), (w, h) = self.origins[t].tolist(), self.tile_size
        return self.rgb[oy:oy + h, ox:ox + w]


@dataclass(frozen=True, eq=False)
class Underlay:
    """What lies between the floor and the figures, in the atlas's pixels.

    Attributes
    ----------
    ghosts : (Ha, Wa, 4) uint8 or None
        Premultiplied RGBA (:func:`kaihara_kf.render.ghosts.render_ghosts`), laid at ``ghost_alpha``.
    ghost_alpha : float
    strokes : kaihara_kf.render.strokes.Strokes or None
        The cue lines, laid over the ghosts.
    """

    ghosts: np.ndarray | None = None
    ghost_alpha: float = 1.0
    strokes: Strokes | None = None


def _touched_by(under: Underlay, touched: np.ndarray) -> np.ndarray:
    if under.ghosts is not None:
        touched = touched | (under.ghosts[..., 3] > 0)
    if under.strokes is not None:
        if not touched.flags.owndata:  # a view of the atlas's alpha test: do not write through it
            touched = touched.copy()
        touched.reshape(-1)[under.strokes.index] = True
    return touched


def _lay_under(under: Underlay, idx: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``base`` ``(n, 3)`` float32 0..1 at atlas pixels ``idx`` (sorted) with the underlay laid over it."""
    if under.ghosts is not None:
        g = under.ghosts.reshape(-1, 4)[idx].astype(np.float32) * np.float32(under.ghost_alpha / 255.0)
        base = g[:, :3] + base * (np.float32(1.0) - g[:, 3:4])
    s = under.strokes
    if s is not None and len(s.index):
        at = np.searchsorted(idx, s.index)  # every stroke pixel is in idx
        base[at] = s.rgb + base[at] * (np.float32(1.0) - s.alpha)[:, None]
    return base


def compose_tiles(plan: TilePlan, rendered: RenderedTiles, scene: Scene, *,
                  under: Underlay | None = None) -> ComposedTiles:
    """Floor under, figure over (premultiplied "over"), with numpy on the whole atlas.

    Only the pixels that a figure, a floor or the ``under`` layers touch are computed
    (gathered, blended in float32, scattered back); every other pixel is the tile
    background.
    """
    atlas = rendered.atlas
    Ha, Wa = atlas.shape[:2]
    h, w = plan.camera.height, plan.camera.width
    rgb = filled(Ha, Wa, scene.tile.background)
    # Figure boxes of all tiles at once from the atlas grid. (alpha > 0, read as the top byte
    # of each pixel's little-endian uint32: one contiguous pass instead of a strided one.)
    R, C = Ha // h, Wa // w
    solid = (atlas.view("<u4")[..., 0] >= np.uint32(1 << 24)).reshape(R, h, C, w)
    rows_any = np.any(solid, axis=3).transpose(0, 2, 1).reshape(R * C, h)
    cols_any = solid.any(axis=1).reshape(R * C, w)
    boxes = []
    for ox, oy in rendered.origins.tolist():  # per tile
        k = (oy // h) * C + ox // w
        ys, xs = np.nonzero(rows_any[k])[0], np.nonzero(cols_any[k])[0]
        boxes.append((int(xs[0]), int(ys[0]), int(xs[-1]) + 1, int(ys[-1]) + 1) if len(xs) else None)
    # The floor of every tile in one atlas-sized mask (each figure's shadow placed by slicing).
    floor = floor_layers(plan, scene)
    touched = solid.reshape(Ha, Wa)
    mask = None
    if floor is not None:
        fm, fo = floor
        mask = np.zeros((Ha, Wa), np.float32)
        for i, t in enumerate(plan.figure_tile.tolist()):  # per figure: one slice
            ox, oy = rendered.origins[t].tolist()
            x0, y0 = int(fo[i, 0]), int(fo[i, 1])
            sx0, sy0 = max(0, x0), max(0, y0)
            sx1, sy1 = min(w, x0 + fm.shape[2]), min(h, y0 + fm.shape[1])
            if sx1 > sx0 and sy1 > sy0:
                dst = mask[oy + sy0:oy + sy1, ox + sx0:ox + sx1]
                # Overlay: several figures in one tile, the darkest shadow wins.
                np.maximum(dst, fm[i, sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0], out=dst)
        # A shadow fainter than half a level leaves the background byte as it is: skip it.
        spread = float(np.abs(np.asarray(scene.floor.colour, float) - np.asarray(scene.tile.background, float)).max())
        faint = 0.45 / max(spread * float(scene.floor.opacity), 1e-9)
        touched = touched | (mask > faint)
    if under is not None:
        touched = _touched_by(under, touched)
    idx = np.flatnonzero(touched)
    bg = _rgb01(scene.tile.background).astype(np.float32)
    if mask is None:
        base = np.broadcast_to(bg, (len(idx), 3))
    else:
        a = (np.float32(scene.floor.opacity) * mask.reshape(-1)[idx])[:, None]
        base = bg + a * (_rgb01(scene.floor.colour).astype(np.float32) - bg)
    if under is not None:
        base = _lay_under(under, idx, base if base.flags.writeable else np.array(base, dtype=np.float32))
    src = atlas.reshape(-1, 4)[idx]
    keep = np.float32(255.0) - src[:, 3:4].astype(np.float32)  # 255 × (1 − alpha)
    # In place (premultiplied colour <= alpha and base >= 0: nothing below 0.5 to clip).
    out = np.multiply(base, keep, dtype=np.float32)
    out += src[:, :3]
    out += np.float32(0.5)
    np.minimum(out, np.float32(255.0), out=out)
    rgb.reshape(-1, 3)[idx] = out.astype(np.uint8)
    return ComposedTiles(rgb=rgb, origins=rendered.origins, figure_boxes=tuple(boxes), tile_size=(w, h))

