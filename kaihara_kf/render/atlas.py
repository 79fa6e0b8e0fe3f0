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

__all__ = ["RenderedTiles", "render_tiles", "PASS_PIXELS"]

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
    cam = plan.camera
    T = len(plan.frames)
    w, h = cam.width, cam.height
    cols, per_pass, passes = _atlas_shape(T, w, h)
    slot = np.arange(T)
    origins = np.stack([(slot % cols) * w, (slot // cols) * h], axis=1).astype(np.int64)
    atlas = np.zeros((passes * per_pass * h, cols * w, 4), dtype=np.uint8)
    lights = scene.lights
    right, up = cam.view.right, cam.view.up
    base = cam.targets[0]
    for p in range(passes):  # usually one
        first, last = p * cols * per_pass, min(T, (p + 1) * cols * per_pass)
        if T == 1:
            figs, pcam = list(plan.figures), cam
        else:
            figs = []
            for fig, t in zip(plan.figures, plan.figure_tile.tolist()):  # per tile: one translation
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
                                             key=lights.key, fill=lights.fill, detail=plan.detail))
        atlas[p * per_pass * h:(p + 1) * per_pass * h] = rgba
    return RenderedTiles(atlas=atlas, origins=origins, passes=passes)
