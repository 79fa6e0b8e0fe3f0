"""Every tile of a sheet drawn by the renderer in as few calls as possible: one atlas.

All tiles of a plan share the view direction and the scale, so tile t's picture is
the same orthographic view of its figure moved by (its cell's centre − its target):
a sheet's tiles are one image of figures standing in a grid. One
:class:`~kaihara_kf.render.backend.RenderRequest` draws a pass of up to
:data:`PASS_PIXELS` pixels with one instanced mesh per colour and tessellation; the
backend (OSMesa, EGL or the fake) is behind :mod:`kaihara_kf.render.backend`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .backend import RenderRequest
from .camera import Camera

if TYPE_CHECKING:
    from .backend import Renderer
    from .plan import TilePlan
    from .scenes import Scene

__all__ = ["RenderedTiles", "render_tiles", "render_figures", "PASS_PIXELS"]

#: Pixels one render pass may hold (4x multisampled: ~32 bytes a pixel on llvmpipe, so
#: ~32 MB; 2 M pixels a pass measured no faster).
PASS_PIXELS = 1 << 20
_ATLAS_MAX_SIDE = 4096


@dataclass(frozen=True, eq=False)
class RenderedTiles:
    """Every tile of a sheet as drawn by the renderer, packed into one atlas.

    Attributes
    ----------
    atlas : (Ha, Wa, 4) uint8
        Premultiplied RGBA, background alpha 0; tiles in a regular grid of
        ``camera.width × camera.height`` cells.
    origins : (T, 2) int64
        ``(x, y)`` of each tile's top-left pixel in the atlas.
    passes : int
        Renderer calls made.
    """

    atlas: np.ndarray
    origins: np.ndarray
    passes: int


def _atlas_shape(n_tiles: int, w: int, h: int) -> tuple[int, int, int]:
    """``(columns, rows per pass, passes)`` of the atlas for ``n_tiles`` cells of ``w × h``.

    About square (fewest empty cells at the end), at most ``_ATLAS_MAX_SIDE`` wide.
    """
    cols = int(math.ceil(math.sqrt(n_tiles * h / max(w, 1))))
    cols = max(1, min(n_tiles, cols, _ATLAS_MAX_SIDE // max(w, 1)))
    rows = -(-n_tiles // cols)
    cols = -(-n_tiles // rows)  # the same rows with the fewest columns
    per_pass = max(1, min(rows, PASS_PIXELS // max(cols * w * h, 1), _ATLAS_MAX_SIDE // max(h, 1)))
    return cols, per_pass, -(-rows // per_pass)


def render_tiles(plan: TilePlan, scene: Scene, renderer: Renderer) -> RenderedTiles:
    """Draw all tiles of ``plan`` with as few renderer calls as the pass size allows.

    All tiles share the view direction and scale, so tile t's picture is the same
    orthographic view of its figure moved by (its cell's centre − its target): a
    sheet's tiles are one image of figures standing in a grid. One call draws
    a pass of up to :data:`PASS_PIXELS` pixels with one instanced mesh per
    colour and tessellation.
    """
    return render_figures(plan, plan.figures, plan.figure_tile, scene, renderer, plan.detail)


def render_figures(plan: TilePlan, figures, figure_tile, scene: Scene, renderer: Renderer, detail, *,
                   pad: int = 0, distance: float | None = None, flat: bool = False) -> RenderedTiles:
    """Draw ``figures`` (each standing in tile ``figure_tile[i]`` of ``plan``) into an atlas of the plan's layout.

    The atlas has :func:`render_tiles`' shape and origins whatever is drawn (the sheet's
    figures, or ghosts: :mod:`kaihara_kf.render.ghosts`). ``pad`` > 0 draws every cell
    ``pad`` pixels larger on each side and crops it, so a figure reaching up to ``2 pad``
    pixels out of its tile does not show in the neighbour's; ``distance`` (metres, at
    least the plan's) keeps figures deeper than the plan's in front of the far plane;
    ``flat`` draws them unlit (:class:`kaihara_kf.render.backend.RenderRequest`).
    """
    cam = plan.camera
    T = len(plan.frames)
    w, h = cam.width, cam.height
    cols, per_pass, passes = _atlas_shape(T, w, h)
    slot = np.arange(T)
    origins = np.stack([(slot % cols) * w, (slot // cols) * h], axis=1).astype(np.int64)
    if T == 1 or pad <= 0:
        pad = 0
    if pad or (distance is not None and distance > cam.distance):
        cam = Camera(view=cam.view, targets=cam.targets, half_width=cam.half_width * (w + 2 * pad) / w,
                     half_height=cam.half_height * (h + 2 * pad) / h, width=w + 2 * pad, height=h + 2 * pad,
                     distance=max(cam.distance, distance or 0.0))
    if not pad:
        atlas, n = _draw(cam, figures, figure_tile, T, (cols, per_pass, passes), scene, renderer, detail, flat)
        return RenderedTiles(atlas=atlas, origins=origins, passes=n)
    big_shape = _atlas_shape(T, cam.width, cam.height)
    big, n = _draw(cam, figures, figure_tile, T, big_shape, scene, renderer, detail, flat)
    atlas = np.zeros((passes * per_pass * h, cols * w, 4), dtype=np.uint8)
    for t in range(T):  # per tile: one slice copy of the cell's middle
        bx, by = (t % big_shape[0]) * cam.width + pad, (t // big_shape[0]) * cam.height + pad
        ox, oy = origins[t].tolist()
        atlas[oy:oy + h, ox:ox + w] = big[by:by + h, bx:bx + w]
    return RenderedTiles(atlas=atlas, origins=origins, passes=n)


def _draw(cam: Camera, figures, figure_tile, T: int, shape, scene: Scene, renderer: Renderer, detail,
          flat: bool = False):
    """``(atlas, renderer calls)``: ``figures`` in a grid of ``shape = (columns, rows per pass, passes)`` cells."""
    cols, per_pass, passes = shape
    w, h = cam.width, cam.height
    atlas = np.zeros((passes * per_pass * h, cols * w, 4), dtype=np.uint8)
    lights = scene.lights
    right, up = cam.view.right, cam.view.up
    base = cam.targets[0]
    for p in range(passes):  # usually one
        first, last = p * cols * per_pass, min(T, (p + 1) * cols * per_pass)
        if T == 1:
            figs, pcam = list(figures), cam
        else:
            figs = []
            for fig, t in zip(figures, np.asarray(figure_tile).tolist()):  # per tile: one translation
                if not first <= t < last:
                    continue
                c, r = (t - first) % cols, (t - first) // cols
                off = (base - cam.targets[t] + ((2 * c + 1 - cols) * cam.half_width) * right
                       + ((per_pass - 2 * r - 1) * cam.half_height) * up)
                figs.append(fig.moved(off))
            pcam = Camera(view=cam.view, targets=base[None], half_width=cols * cam.half_width,
                          half_height=per_pass * cam.half_height, width=cols * w, height=per_pass * h,
                          distance=cam.distance)
        rgba = renderer.render(RenderRequest(figures=tuple(figs), camera=pcam, tile=0, ambient=lights.ambient,
                                             key=lights.key, fill=lights.fill, detail=detail, flat=flat))
        atlas[p * per_pass * h:(p + 1) * per_pass * h] = rgba
    return atlas, passes
