"""Ghosts: faded figures behind a sheet's figures — in-between poses, or any poses a caller gives.

A ghost is an ordinary posed figure (:func:`kaihara_kf.render.figures.build_figures`)
at a coarser tessellation (:data:`GHOST_TOLERANCE_PX`: outlines within a pixel of
round, about a third of the triangles), its colours mixed towards the tile background,
drawn unlit (a faint silhouette needs no shading) by the same renderer into an atlas of
its own with the sheet's layout
(:func:`kaihara_kf.render.atlas.render_figures`, one instanced mesh per colour and
mesh) and laid by the compositor between the floor and the sheet's figures at
:data:`GHOST_ALPHA`. Ghosts are never framed: one reaching out of its tile is cut at
the tile's edge.

The API, in the order a caller uses it:

:func:`inbetween_ghosts`
    The sheet's ``--ghosts N``: up to N poses per figure, evenly spaced in time between
    its row's previous frame and its own (:func:`ghost_frames`).
:func:`make_ghosts`
    Ghosts of any poses ``(G, P, 3)`` standing in given tiles of a plan (for example an
    older version of the same clip, drawn behind the newer one).
:func:`render_ghosts`
    Their premultiplied RGBA atlas, ready for
    :func:`kaihara_kf.render.compose.compose_tiles` (``under=Underlay(ghosts=...)``).

Or, for a whole sheet, ``render_sheet(inp, scene, ghost_poses=f)`` with ``f(plan) ->
Ghosts`` (:func:`kaihara_kf.render.sheet.render_sheet`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .atlas import render_figures
from .cues import offsets_at
from .figures import build_figures, choose_detail

if TYPE_CHECKING:
    from .backend import Renderer
    from .figures import Detail
    from .plan import TilePlan
    from .scenes import Scene
    from .sheet import SheetInput

__all__ = ["Ghosts", "GHOST_ALPHA", "GHOST_TOLERANCE_PX", "ghost_frames", "inbetween_ghosts", "make_ghosts",
           "render_ghosts"]

#: Opacity of the ghost layer over the floor (the sheet's figures are drawn over it).
GHOST_ALPHA = 0.5
#: Silhouette tolerance of a ghost's tessellation, pixels (the sheet's figures: 0.3).
GHOST_TOLERANCE_PX = 1.0
#: Colour fade towards the tile background of the oldest and the newest ghost of a gap.
_FADE_OLD, _FADE_NEW = 0.55, 0.25


@dataclass(frozen=True, eq=False)
class Ghosts:
    """Faded figures standing in a plan's tiles, drawn behind its figures.

    Attributes
    ----------
    figures : tuple[kaihara_kf.render.figures.Figure, ...], (G,)
    figure_tile : (G,) int64
        The tile each stands in.
    frames : (G,) int64
        The frame each shows (-1 where it is not a frame of the sheet's clip).
    detail : kaihara_kf.render.figures.Detail
    alpha : float
        Opacity of the whole ghost layer.
    """

    figures: tuple
    figure_tile: np.ndarray
    frames: np.ndarray
    detail: Detail
    alpha: float = GHOST_ALPHA

    def tile_frames(self, tile: int) -> list:
        """The frames of the ghosts in ``tile`` (for the sidecar)."""
        return [int(f) for f, t in zip(self.frames.tolist(), self.figure_tile.tolist()) if t == tile]


def ghost_frames(start: int, end: int, n: int) -> np.ndarray:
    """Up to ``n`` frames evenly spaced in time strictly between ``start`` and ``end`` ``(m,) int64``."""
    if n <= 0 or end - start < 2:
        return np.zeros(0, dtype=np.int64)
    f = np.round(start + (end - start) * np.arange(1, n + 1) / (n + 1)).astype(np.int64)
    return np.unique(f[(f > start) & (f < end)])


def _colours(scene: Scene) -> np.ndarray:
    fs = scene.figure
    return np.stack([np.asarray(c, dtype=np.float64) / 255.0 for c in (fs.centre, fs.left, fs.right)])


def make_ghosts(plan: TilePlan, positions, figure_tile, scene: Scene, *, frames=None, fades=None,
                alpha: float = GHOST_ALPHA, colours=None) -> Ghosts:
    """Ghosts of ``positions`` ``(G, P, 3)`` (metres, the plan's coordinates) in tiles ``figure_tile`` ``(G,)``.

    ``fades`` ``(G,)`` 0..1 mixes each ghost's colours towards the tile background
    (default: :data:`_FADE_NEW`); ``frames`` ``(G,)`` is what the sidecar reports (default
    -1); ``alpha`` the layer's opacity; ``colours`` ``(3, 3)`` sRGB 0..1 for the centre,
    left and right (default: the scene's figure colours). A ghost wholly outside its
    tile is left out. In the overlay, add the plan's display ``offsets`` to the poses.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, *plan.figures[0].points.shape)
    G = len(pos)
    tiles = np.asarray(figure_tile, dtype=np.int64).reshape(G)
    fades = np.full(G, _FADE_NEW) if fades is None else np.asarray(fades, dtype=np.float64)
    frames = np.full(G, -1, dtype=np.int64) if frames is None else np.asarray(frames, dtype=np.int64)
    bg = np.asarray(scene.tile.background, dtype=np.float64) / 255.0
    rgb = _colours(scene) if colours is None else np.asarray(colours, dtype=np.float64).reshape(3, 3)
    figs = build_figures(plan.body, pos, rgb, fades=fades, fade_to=bg) if G else []
    seen = np.array([_overflow(plan, f, t) < np.inf for f, t in zip(figs, tiles.tolist())], dtype=bool).reshape(G)
    return Ghosts(figures=tuple(f for f, s in zip(figs, seen) if s), figure_tile=tiles[seen], frames=frames[seen],
                  detail=choose_detail(plan.body, plan.camera.metres_per_pixel, GHOST_TOLERANCE_PX),
                  alpha=float(alpha))


def inbetween_ghosts(inp: SheetInput, plan: TilePlan, scene: Scene, n: int, starts) -> Ghosts:
    """Up to ``n`` in-between poses per figure of ``plan``, between ``starts[i]`` and its frame.

    ``starts`` ``(N,)``: :attr:`kaihara_kf.render.cues.SheetCues.starts`. Older ghosts
    are fainter. In the overlay each ghost stands at its display place, interpolated in
    time between its two poses' (:func:`kaihara_kf.render.cues.offsets_at`).
    """
    frames = plan.keyframes if plan.layout == "overlay" else plan.frames
    picked, tiles, fades = [], [], []
    for i, (s, f) in enumerate(zip(np.asarray(starts).tolist(), frames.tolist())):  # per figure
        if plan.layout == "overlay" and i == 0:
            continue  # the overlay's ghosts fill the gaps between its poses
        g = ghost_frames(s, f, n)
        picked.append(g)
        tiles.append(np.full(len(g), int(plan.figure_tile[i])))
        s_ = (np.arange(len(g)) + 1) / (len(g) + 1)
        fades.append(_FADE_OLD + (_FADE_NEW - _FADE_OLD) * s_)
    g = np.concatenate(picked) if picked else np.zeros(0, dtype=np.int64)
    pos = inp.positions[g]
    if plan.layout == "overlay" and plan.offsets is not None and len(g):
        pos = pos + offsets_at(g, plan.keyframes, plan.offsets)[:, None, :]
    return make_ghosts(plan, pos, np.concatenate(tiles) if tiles else np.zeros(0, np.int64), scene, frames=g,
                       fades=np.concatenate(fades) if fades else np.zeros(0))


def _overflow(plan: TilePlan, fig, tile: int) -> float:
    """Pixels by which ``fig``'s bounding spheres reach out of ``tile`` (0 inside; inf: wholly outside)."""
    cam = plan.camera
    c, r = fig.extent_points()
    px = cam.project(c, tile)
    rp = (r / cam.metres_per_pixel)[:, None]
    lo, hi = (px - rp).min(axis=0), (px + rp).max(axis=0)
    size = np.array([cam.width, cam.height], dtype=np.float64)
    if (hi <= 0).any() or (lo >= size).any():
        return math.inf
    return float(max(0.0, *(-lo), *(hi - size)))


def _reach(plan: TilePlan, ghosts: Ghosts) -> tuple[int, float]:
    """``(pad, distance)``: the cell padding (px) and camera distance that hold every ghost.

    A ghost reaching ``over`` px out of its tile stays out of the neighbour's tile when
    the cells are padded by more than half of that (:func:`kaihara_kf.render.atlas.render_figures`).
    """
    cam = plan.camera
    over, depth = 0.0, 0.0
    for fig, t in zip(ghosts.figures, ghosts.figure_tile.tolist()):  # per ghost
        over = max(over, _overflow(plan, fig, t))
        c, r = fig.extent_points()
        depth = max(depth, float(np.abs((c - cam.targets[t]) @ cam.view.back).max() + r.max()))
    return (int(math.ceil(over / 2.0)) + 1 if over > 0 else 0), 2.0 * depth + 1.0


def render_ghosts(plan: TilePlan, ghosts: Ghosts, scene: Scene, renderer: Renderer) -> np.ndarray:
    """``(Ha, Wa, 4) uint8`` premultiplied: the ghosts in the atlas layout of the plan's figures.

    One renderer call per pass, cells padded so that no ghost shows in a neighbour's tile.
    """
    pad, distance = _reach(plan, ghosts)
    return render_figures(plan, ghosts.figures, ghosts.figure_tile, scene, renderer, ghosts.detail, pad=pad,
                          distance=distance, flat=True).atlas
