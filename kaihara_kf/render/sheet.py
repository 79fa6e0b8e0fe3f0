"""Contact sheets: plan the tiles, draw them in one pass, compose with numpy, label with Pillow.

Layouts
-------
``grid``
    A header (clip, frames, duration, fps, method, parameters, view, a
    left/right key), the logical keyframes in time order (wrapped at
    ``sheet.columns``), each labelled with its number, frame and time, then the
    same number of evenly spaced frames (as in the paper's figures), then a strip
    plot of the selection score over time with the chosen frames marked by their
    numbers and the evenly spaced ones as gray ticks.
``strip``
    The keyframes in one row of at most :data:`~kaihara_kf.render.plan.STRIP_COLUMNS` tiles, or two
    balanced rows; a clip with more than two rows' worth shows the most important
    ones (earliest in the selection's pick order) in time order, and the header
    says how many of how many. Captions shorten (``f1287 · 10.73 s`` →
    ``10.73 s``) rather than being cut.
``overlay``
    One image in which every keyframe pose stands along the path of travel, early
    poses faded, later ones full colour. Display spacing: each pose keeps its real
    place along the image's horizontal axis unless that would overlap its
    predecessor (then it is pushed just clear) or leave more than half a body of
    empty space (then it is pulled in), so in-place motions spread out in time
    order and travelling ones keep their rhythm.
``card``
    For gallery cards (``scenes/card.toml``): at most :data:`~kaihara_kf.render.plan.CARD_POSES` key poses,
    the most important by pick order, shown in time order in rows of three, a
    one-line header, no plot; the scene's ``tile.min_figure_height`` (100 px in
    ``card.toml``) grows the tiles when the shared scale would draw the tallest
    figure smaller.

Stages
------
One module per stage, each called once, in order:

1. :func:`~kaihara_kf.render.plan.plan_sheet` (``plan.py``): which frames go in
   which tile, the posed figures, the view and framing (``camera.py``) and the
   tessellation (``figures.py``) — no GL, no pixels.
2. :func:`~kaihara_kf.render.atlas.render_tiles` (``atlas.py``): every tile drawn
   in one renderer call (``backend/``): each figure moved to its tile's place in
   one large orthographic view, which the shared scale makes exact.
3. :func:`~kaihara_kf.render.compose.compose_tiles` (``compose.py``): numpy on the
   whole atlas: floor shadows or grid (``floor.py``), tile backgrounds,
   premultiplied "over".
4. :func:`~kaihara_kf.render.page.layout_page` then
   :func:`~kaihara_kf.render.page.draw_page` (``page.py``): where header,
   sections, tiles, captions and plot go, then the tiles placed with numpy and
   the text and badges drawn with Pillow (fonts: ``labels.py``), then the score
   plot (``plot.py``).
5. :func:`~kaihara_kf.render.png.encode_png` (``png.py``): PNG bytes without
   metadata.

Motion cues (``trails``, ``ghosts``; :mod:`kaihara_kf.render.cues`) add, between
steps 1 and 3: the trails and root path as geometry (``cues.py``), the ghosts drawn
in a second atlas (``ghosts.py``, the same renderer and layout) and the lines
projected with each tile's camera (``strokes.py``); the compositor lays them under
the figures. A sheet without cues is drawn exactly as before (the same bytes).

Every tile of a sheet shares one orthographic scale and one floor line. Output is
deterministic: the same input gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from ..errors import UsageError
from ..options import LAYOUTS
from .atlas import render_tiles
from .compose import Underlay, compose_tiles
from .cues import plan_cues, resolve_cues
from .page import draw_page, layout_page
from .plan import plan_sheet
from .png import encode_png

if TYPE_CHECKING:
    from .backend import Renderer
    from .cues import SheetCues
    from .ghosts import Ghosts
    from .plan import TilePlan
    from .scenes import Scene

__all__ = ["SheetInput", "SheetResult", "render_sheet"]


@dataclass(frozen=True, eq=False)
class SheetInput:
    """What a sheet needs from an analysis (see ``pipeline.render_analysis``).

    Attributes
    ----------
    name : str
    fps : float
    positions : (F, P, 3) float64, metres, +y up
    names : tuple[str, ...], (P,)
    parents : (P,) int64
    landmarks : Mapping[str, int]
    keyframes, uniform : (K,) int64, sorted frame indices
    score : (F,) float64
    ground : float, metres
    params : dict
        count, auto_count, method, delta_frames, gamma_frames (shown in the header);
        optional ``score_label`` (what the score plot shows) and ``score_unit``.
    body : (P,) bool or None
        Points drawn as part of the body (None: all).
    pick_order : (K,) int64 or None
        The keyframes in the order the selection chose them (most important
        first); None: time order. Strips and cards that show fewer than all
        keyframes keep the first ones.
    """

    name: str
    fps: float
    positions: np.ndarray
    names: tuple
    parents: np.ndarray
    landmarks: dict
    keyframes: np.ndarray
    uniform: np.ndarray
    score: np.ndarray
    ground: float
    params: dict = field(default_factory=dict)
    body: np.ndarray | None = None
    pick_order: np.ndarray | None = None

    def __repr__(self) -> str:
        return (f"SheetInput({self.name!r}, positions {self.positions.shape}, {self.keyframes.shape[0]} keyframes, "
                f"{self.fps:g} fps)")

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True, eq=False)
class SheetResult:
    """A finished sheet.

    Attributes
    ----------
    png : bytes
    size : tuple[int, int]
        ``(width, height)`` pixels.
    layout : str
    camera : dict
        :meth:`kaihara_kf.render.plan.TilePlan.describe`: the camera and the tessellation.
    tiles : tuple[kaihara_kf.render.page.TileInfo, ...]
        With the trails and ghosts drawn in each (empty without cues).
    timings : dict
        Seconds per stage: plan, cues, render, ghosts, strokes, compose, layout, draw,
        png (ghosts and strokes 0 without cues; the sums camera = plan, compose_total =
        compose + layout + draw + png).
    spans : tuple
        Overlay: each pose's horizontal pixel extent ``(x0, x1)`` in the overlay image.
    motion : dict
        :meth:`kaihara_kf.render.cues.SheetCues.describe`: which cues were drawn.
    rgb : (H, W, 3) uint8
        The pixels the PNG holds (a caller scaling the sheet down need not decode it).
    """

    png: bytes
    size: tuple
    layout: str
    camera: dict
    tiles: tuple
    timings: dict
    spans: tuple = ()
    motion: dict = field(default_factory=dict)
    rgb: np.ndarray | None = field(default=None, repr=False)

    def __repr__(self) -> str:
        width, height = self.size
        return f"SheetResult({self.layout}, {width}x{height} PNG of {len(self.png) / 1024:.0f} KiB, {len(self.tiles)} tiles)"


def render_sheet(inp: SheetInput, scene: Scene, *, layout: str | None = None, view="auto",
                 renderer: Renderer | None = None, trails: bool | None = None, ghosts: int | None = None,
                 ghost_poses: Callable[[TilePlan], Ghosts] | None = None) -> SheetResult:
    """Plan, render, compose, lay out, draw and encode one sheet (default renderer: OSMesa).

    ``trails``, ``ghosts``: the motion cues (None: the scene's ``[motion]``, see
    :func:`kaihara_kf.render.cues.resolve_cues`). ``ghost_poses``: instead of the
    in-between poses, a function of the plan giving the ghosts to draw behind its
    figures (:func:`kaihara_kf.render.ghosts.make_ghosts`).
    """
    if renderer is None:
        from .backend import get_renderer

        renderer = get_renderer()
    layout = layout or scene.sheet.layout
    if layout not in LAYOUTS:
        raise UsageError(f"unknown layout '{layout}'; choose one of {', '.join(LAYOUTS)}")
    if len(inp.keyframes) == 0:
        raise UsageError(f"{inp.name}: no keyframes to draw")
    timings: dict = {}
    clock = [time.perf_counter()]

    def lap(step: str) -> None:
        now = time.perf_counter()
        timings[step] = now - clock[-1]
        clock.append(now)

    plan = plan_sheet(inp, scene, layout, view)
    lap("plan")
    cues = plan_cues(inp, plan, resolve_cues(scene, layout, trails, ghosts))
    ghost_figs = ghost_poses(plan) if ghost_poses is not None else None
    if ghost_figs is None and cues.settings.ghosts > 0:
        from .ghosts import inbetween_ghosts

        ghost_figs = inbetween_ghosts(inp, plan, scene, cues.settings.ghosts, cues.starts)
    lap("cues")
    rendered = render_tiles(plan, scene, renderer)
    lap("render")
    under = None
    if cues.settings.any or ghost_figs is not None:
        from .ghosts import render_ghosts
        from .strokes import draw_strokes

        atlas = render_ghosts(plan, ghost_figs, scene, renderer) if ghost_figs is not None and ghost_figs.figures else None
        lap("ghosts")
        under = Underlay(ghosts=atlas, ghost_alpha=ghost_figs.alpha if ghost_figs is not None else 1.0,
                         strokes=draw_strokes(plan, cues, rendered, scene))
        lap("strokes")
    composed = compose_tiles(plan, rendered, scene, under=under)
    lap("compose")
    page = layout_page(inp, plan, scene)
    lap("layout")
    rgb, tiles = draw_page(inp, plan, composed, page, scene)
    lap("draw")
    png = encode_png(rgb)
    lap("png")
    timings.setdefault("ghosts", 0.0)
    timings.setdefault("strokes", 0.0)
    timings.update(camera=timings["plan"], passes=rendered.passes,
                   compose_total=sum(timings[k] for k in ("compose", "layout", "draw", "png")))
    if under is not None:
        tiles = _with_cues(tiles, page, cues, ghost_figs)
    return SheetResult(png=png, size=page.size, layout=layout, camera=plan.describe(), tiles=tiles,
                       timings=timings, spans=plan.spans, motion=cues.describe(), rgb=rgb)


def _with_cues(tiles: tuple, page, cues: SheetCues, ghosts) -> tuple:
    """Each placed tile (:func:`draw_page` returns them in placement order) with its trails and ghosts."""
    return tuple(dataclasses.replace(info, trails=tuple(cues.tile_trails(pl.tile)),
                                     ghosts=tuple(ghosts.tile_frames(pl.tile)) if ghosts is not None else ())
                 for info, pl in zip(tiles, page.placements))
