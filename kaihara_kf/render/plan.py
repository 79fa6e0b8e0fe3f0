"""Which frames a sheet shows and how each tile is framed: a :class:`TilePlan`, before any pixel.

The first stage of :func:`kaihara_kf.render.sheet.render_sheet`. For one clip it
builds the drawn body (:mod:`~kaihara_kf.render.figures`), chooses the view
(:func:`kaihara_kf.render.camera.choose_view`), picks the frames of the layout,
poses a figure per frame, frames every tile with one shared scale (figure and floor
shadow inside the margin, :func:`kaihara_kf.render.camera.frame_tiles`) and picks
the tessellation that scale needs (:func:`kaihara_kf.render.figures.choose_detail`).

Frames per layout: ``grid`` all keyframes, then the evenly spaced frames;
``strip`` at most two rows of :data:`STRIP_COLUMNS`; ``card`` at most
:data:`CARD_POSES`; ``overlay`` every keyframe in one tile, spread along the path
of travel (:func:`display_offsets`). Strips and cards that cannot show every
keyframe show the most important ones (:func:`important_keyframes`).

Where the scene asks for it (``tile.min_figure_height``), the tiles grow, at most
:data:`MAX_TILE_GROWTH` times, until the tallest figure is that many pixels tall:
one shared scale means a lying or crouching pose shrinks every figure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .camera import Camera, View, choose_view, frame_tiles
from .figures import Body, Detail, build_body, build_figures, choose_detail
from .floor import local_ground, shadow_extent

if TYPE_CHECKING:
    from .scenes import Scene
    from .sheet import SheetInput

__all__ = ["TilePlan", "plan_sheet", "plan_tiles", "display_offsets", "overlay_fades", "important_keyframes",
           "STRIP_COLUMNS", "CARD_POSES", "CARD_COLUMNS", "MAX_TILE_GROWTH", "TOLERANCE_PX"]

#: Tiles per strip row; a strip has at most two rows.
STRIP_COLUMNS = 12
#: Key poses on a gallery card, in rows of :data:`CARD_COLUMNS`.
CARD_POSES = 6
CARD_COLUMNS = 3
#: Most a tile may grow to give its figure ``tile.min_figure_height`` (so a crawl stays a card).
MAX_TILE_GROWTH = 2.5
#: Pixels to spare over ``tile.min_figure_height``: the framing measures bounding spheres,
#: the drawn silhouette (polygonal spheres, antialiased edges) is up to a pixel shorter at each end.
_FIGURE_SLACK_PX = 2
#: Silhouette tolerance of the tessellation, pixels (4x multisampled edges hide 0.3 px:
#: see the README's comparison with the fixed full detail).
TOLERANCE_PX = 0.3


@dataclass(frozen=True, eq=False)
class TilePlan:
    """What a sheet draws, before any pixel: frames, figures, camera, tessellation.

    Attributes
    ----------
    layout : str
    body : kaihara_kf.render.figures.Body
    view : kaihara_kf.render.camera.View
    camera : kaihara_kf.render.camera.Camera
        One target per tile, one scale for all; ``camera.width × camera.height`` is
        the tile size (the scene's, or larger for ``tile.min_figure_height``).
    detail : kaihara_kf.render.figures.Detail
        Tessellation chosen from ``camera.metres_per_pixel``.
    frames : (T,) int64
        The frame each tile shows (overlay: its first keyframe).
    rows : tuple[str, ...], (T,)
        'keyframes' | 'uniform' | 'overlay'.
    figures : tuple[kaihara_kf.render.figures.Figure, ...], (N,)
        Posed figures (overlay: N = K figures in one tile).
    figure_tile : (N,) int64
        The tile each figure stands in.
    grounds : (N,) float64, metres
        Floor height under each figure.
    keyframes : (K,) int64
        The keyframes shown (strip and card may show the most important few).
    label_x : (K,) float64
        Overlay: pixel column of each pose's label; empty otherwise.
    spans : tuple
        Overlay: each pose's horizontal pixel extent ``(x0, x1)``.
    offsets : (N, 3) float64 or None
        Overlay: each figure's display offset from its real place (metres); None: none.
    """

    layout: str
    body: Body
    view: View
    camera: Camera
    detail: Detail
    frames: np.ndarray
    rows: tuple
    figures: tuple
    figure_tile: np.ndarray
    grounds: np.ndarray
    keyframes: np.ndarray
    label_x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    spans: tuple = ()
    offsets: np.ndarray | None = None

    def describe(self) -> dict:
        """The camera and tessellation as the sidecar records them (JSON-able)."""
        out = self.camera.to_dict()
        d = self.detail
        out["tessellation"] = {"limb_sides": d.limb_sides, "joint": [d.joint_rows, d.joint_cols],
                               "head": [d.head_rows, d.head_cols]}
        return out


def plan_sheet(inp: SheetInput, scene: Scene, layout: str, view="auto") -> TilePlan:
    """Which tiles a sheet of ``layout`` shows and how they are framed (no GL, no drawing)."""
    keyframes = np.asarray(inp.keyframes, dtype=np.int64)
    clip = _clip(inp, scene, view)
    if layout == "overlay":
        return _plan_overlay(inp, scene, clip, keyframes)
    if layout == "card":
        keyframes = important_keyframes(inp, CARD_POSES)
    elif layout == "strip":
        keyframes = important_keyframes(inp, 2 * STRIP_COLUMNS)
    frames, rows = [keyframes], ["keyframes"] * len(keyframes)
    if layout == "grid" and scene.sheet.uniform_row:
        uniform = np.asarray(inp.uniform, dtype=np.int64)
        frames.append(uniform)
        rows += ["uniform"] * len(uniform)
    return _plan_tiles(inp, scene, clip, layout, np.concatenate(frames), rows, keyframes)


def plan_tiles(inp: SheetInput, scene: Scene, frames, view="auto") -> TilePlan:
    """A :class:`TilePlan` of tiles showing ``frames`` as a grid would frame them.

    For the animated preview (one tile per preview frame) and for tests and
    benchmarks that check framing or render the same tiles another way.
    """
    frames = np.asarray(frames, dtype=np.int64)
    return _plan_tiles(inp, scene, _clip(inp, scene, view), "grid", frames, ["keyframes"] * len(frames),
                       np.asarray(inp.keyframes, dtype=np.int64))


def important_keyframes(inp: SheetInput, n: int) -> np.ndarray:
    """The ``n`` most important keyframes (earliest in the pick order), in time order."""
    keyframes = np.asarray(inp.keyframes, dtype=np.int64)
    if n >= len(keyframes):
        return keyframes
    order = keyframes if inp.pick_order is None else np.asarray(inp.pick_order, dtype=np.int64)
    return np.sort(order[:n])


def overlay_fades(n: int) -> np.ndarray:
    """``(n,)`` how far each of the overlay's poses (time order) is faded towards the background."""
    return 0.62 * (1.0 - np.arange(n) / max(n - 1, 1))


def display_offsets(lo, hi, *, gap: float, max_gap: float) -> np.ndarray:
    """Shifts along the image's horizontal axis for poses spanning ``[lo[i], hi[i]]`` (time order).

    Each pose keeps its real place unless it would come closer than ``gap`` to its
    predecessor (then it is pushed just clear) or leave more than ``max_gap`` of empty
    space (then it is pulled in): consecutive poses end up between ``gap`` and
    ``max_gap`` apart, in time order, and where the real spacing is within that range
    it is kept (the pose moves by the same offset as its predecessor).
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    off = np.zeros(len(lo))
    for i in range(1, len(lo)):  # K poses, greedy left to right
        prev_hi = hi[i - 1] + off[i - 1]
        off[i] = min(max(off[i - 1], prev_hi + gap - lo[i]), prev_hi + max_gap - lo[i])
    return off


# --- what every layout starts from ---------------------------------------------------

@dataclass(frozen=True, eq=False)
class _Clip:
    """The body, view, colours and floor of one clip (one per sheet)."""

    body: Body
    view: View
    colours: np.ndarray
    floor_at: np.ndarray
    root: int


def _rgb01(rgb) -> np.ndarray:
    return np.asarray(rgb, dtype=np.float64) / 255.0


def _clip(inp: SheetInput, scene: Scene, view) -> _Clip:
    fs = scene.figure
    body = build_body(inp.names, inp.parents, inp.positions, landmarks=inp.landmarks, radius=fs.radius,
                      joint_scale=fs.joint_scale, head_scale=fs.head_scale, drawn=inp.body)
    root = int(inp.landmarks.get("root", 0)) if inp.landmarks else 0
    v = choose_view(inp.positions, root=root, landmarks=inp.landmarks, sides=body.sides, size=body.size,
                    view=view, elevation=scene.camera.elevation)
    colours = np.stack([_rgb01(fs.centre), _rgb01(fs.left), _rgb01(fs.right)])
    floor_at = local_ground(inp.positions, float(inp.ground), inp.fps, drawn=body.drawn)
    return _Clip(body=body, view=v, colours=colours, floor_at=floor_at, root=root)


def _anchor(points: np.ndarray, ground) -> np.ndarray:
    """Floor point under the centroid of ``points`` ``(..., P, 3)``; ``ground`` broadcasts."""
    a = points.mean(axis=-2)
    a[..., 1] = ground
    return a


def _extents(figs, grounds, floor: bool):
    """Per figure ``(centres, radii)`` of the spheres a tile must hold (with the floor shadow)."""
    out = []
    for f, ground in zip(figs, np.broadcast_to(np.asarray(grounds, dtype=np.float64), (len(figs),))):
        c, r = f.extent_points()
        if floor:
            sc, sr = shadow_extent(f, ground)
            c, r = np.concatenate([c, sc]), np.concatenate([r, sr])
        out.append((c, r))
    return out


def _framed(frame, figs, view: View, width: int, height: int, min_figure: int) -> Camera:
    """``frame(width, height)``, on tiles grown until the tallest of ``figs`` is ``min_figure`` px.

    Both sides grow by one factor (at most :data:`MAX_TILE_GROWTH`), rounded up: the
    scale follows the limiting side, so the figure grows by at least that factor.
    """
    cam = frame(width, height)
    if min_figure <= 0:
        return cam
    up = view.up
    tallest = 0.0
    for f in figs:  # per figure: its bounding spheres' vertical extent
        c, r = f.extent_points()
        v = c @ up
        tallest = max(tallest, float((v + r).max() - (v - r).min()))
    tallest_px = tallest / cam.metres_per_pixel
    want = min_figure + _FIGURE_SLACK_PX
    if not 0 < tallest_px < want:
        return cam
    grow = min(want / tallest_px, MAX_TILE_GROWTH)
    return frame(int(math.ceil(width * grow)), int(math.ceil(height * grow)))


# --- the layouts ------------------------------------------------------------------------

def _plan_tiles(inp: SheetInput, scene: Scene, clip: _Clip, layout: str, frames, rows, keyframes) -> TilePlan:
    """One figure per tile, each tile centred on its pose (grid, strip, card, preview)."""
    frames = np.asarray(frames, dtype=np.int64)
    drawn = clip.body.drawn
    figs = build_figures(clip.body, inp.positions[frames], clip.colours)
    grounds = clip.floor_at[frames]
    extents = _extents(figs, grounds, scene.floor.kind != "none")
    anchors = _anchor(inp.positions[frames][:, drawn], grounds)
    tile = scene.tile
    cam = _framed(lambda w, h: frame_tiles(clip.view, extents, anchors, w, h, tile.margin),
                  figs, clip.view, tile.width, tile.height, tile.min_figure_height)
    return TilePlan(layout=layout, body=clip.body, view=clip.view, camera=cam,
                    detail=choose_detail(clip.body, cam.metres_per_pixel, TOLERANCE_PX), frames=frames,
                    rows=tuple(rows), figures=tuple(figs), figure_tile=np.arange(len(frames), dtype=np.int64),
                    grounds=grounds, keyframes=np.asarray(keyframes, dtype=np.int64))


def _plan_overlay(inp: SheetInput, scene: Scene, clip: _Clip, keyframes) -> TilePlan:
    """Every keyframe in one wide tile, spread along the path of travel, early poses faded."""
    body, v = clip.body, clip.view
    frames = np.asarray(keyframes, dtype=np.int64)
    K = len(frames)
    pos = inp.positions[frames].copy()
    right = v.right
    probe = _extents(build_figures(body, pos, clip.colours), 0.0, False)
    lo = np.array([float(((c @ right) - r).min()) for c, r in probe])
    hi = np.array([float(((c @ right) + r).max()) for c, r in probe])
    travel = float((inp.positions[-1, clip.root] - inp.positions[0, clip.root]) @ right)
    # Time runs left to right unless the body clearly travels right to left.
    sgn = -1.0 if travel < -0.25 * body.size else 1.0
    lo, hi = (lo, hi) if sgn > 0 else (-hi, -lo)
    off = display_offsets(lo, hi, gap=0.04 * body.size, max_gap=0.5 * body.size)
    shifts = (sgn * off)[:, None] * right[None, :]
    pos += shifts[:, None, :]
    fades = overlay_fades(K)
    figs = build_figures(body, pos, clip.colours, fades=fades, fade_to=_rgb01(scene.tile.background))
    grounds = clip.floor_at[frames]
    ext = _extents(figs, grounds, scene.floor.kind != "none")
    c_all = np.concatenate([c for c, _ in ext])
    r_all = np.concatenate([r for _, r in ext])
    anchor = _anchor(pos[:, body.drawn].reshape(-1, 3), float(grounds.mean()))[None]
    tile = scene.tile
    cam = _framed(lambda w, h: frame_tiles(v, [(c_all, r_all)], anchor, w, h, tile.margin, fit_aspect=True,
                                           max_aspect=9.0),
                  figs, v, tile.width, int(round(tile.height * 1.25)), tile.min_figure_height)
    label_x = np.array([float(cam.project(_anchor(f.points[body.drawn], g), 0)[0]) for f, g in zip(figs, grounds)])
    spans = []
    for f in figs:  # K poses
        c, r = f.extent_points()
        u = cam.project(c, 0)[:, 0]
        rp = r / cam.metres_per_pixel
        spans.append((float((u - rp).min()), float((u + rp).max())))
    return TilePlan(layout="overlay", body=body, view=v, camera=cam,
                    detail=choose_detail(body, cam.metres_per_pixel, TOLERANCE_PX), frames=frames[:1],
                    rows=("overlay",), figures=tuple(figs), figure_tile=np.zeros(K, dtype=np.int64),
                    grounds=grounds, keyframes=frames, label_x=label_x, spans=tuple(spans), offsets=shifts)
