"""Per-clip gallery assets: a card image that reads at a glance and an animated preview.

:func:`clip_extras` returns ``{"card.png": ..., "preview.webp": ...}`` for one
analysed clip. The archive writes them beside the clip's sheet as
``<stem>.card.png`` and ``<stem>.preview.webp`` and lists them in the
manifest record's ``outputs`` as ``card`` and ``preview``
(:data:`EXTRA_OUTPUTS`); :mod:`kaihara_kf.archive.gallery` shows them.

``card.png``
    At most :data:`CARD_POSES` keyframes — the first ones the greedy selection
    picked (``Selection.pick_order``, i.e. the most important), shown in time
    order — in the ``strip`` layout, without header or score plot. The tile
    height is chosen so that the tallest figure is at least
    :data:`MIN_FIGURE_PX` pixels tall: the gallery shows the card at its own
    size, so a walk reads as a walk.
``preview.webp``
    An animated WebP loop (about :data:`PREVIEW_FPS` frames per second of clip
    time, at most :data:`PREVIEW_MAX_FRAMES` frames of 100 ms, so at most 4 s;
    a longer clip plays faster), :data:`PREVIEW_HEIGHT` px tall. Same view
    (:func:`kaihara_kf.render.camera.choose_view` over the whole clip), one scale for
    all frames, the scene's colours and lights; the camera follows the body
    sideways (smoothed) over a fixed floor line, so a jump rises and a walk
    walks on the spot of the image.

Pillow is imported inside the functions; importing this module costs numpy only.
"""

from __future__ import annotations

import dataclasses
import io
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..model import Selection
    from ..pipeline import Analysis
    from .backend import Renderer
    from .scenes import Scene

__all__ = ["clip_extras", "card_png", "preview_webp", "card_selection", "preview_frames",
           "EXTRA_OUTPUTS", "CARD_POSES", "MIN_FIGURE_PX", "PREVIEW_FPS", "PREVIEW_MAX_FRAMES",
           "PREVIEW_HEIGHT"]

#: name in ``clip_extras`` → key in the manifest record's ``outputs``; file ``<stem>.<name>``.
EXTRA_OUTPUTS = {"card.png": "card", "preview.webp": "preview"}
CARD_POSES = 6
MIN_FIGURE_PX = 100
PREVIEW_FPS = 10.0
PREVIEW_MAX_FRAMES = 40
PREVIEW_FRAME_MS = 100
PREVIEW_HEIGHT = 168
PREVIEW_WIDTH = 224

# Card tiles before any enlargement (wider when a label needs it, see _card_tile_width).
_CARD_TILE = (96, 150)
_CARD_LABEL = 10


def clip_extras(analysis: Analysis, *, renderer: Renderer, scene: Scene | str | None = None) -> dict[str, bytes]:
    """``{"card.png": PNG bytes, "preview.webp": animated WebP bytes}`` for one clip.

    Parameters
    ----------
    analysis : kaihara_kf.pipeline.Analysis
    renderer : kaihara_kf.render.backend.Renderer
        The one the sheet was drawn with (a worker's cached renderer).
    scene : kaihara_kf.render.scenes.Scene, preset name, path or None
        The sheet's scene: its colours, lights, floor and label colour carry over
        (sizes do not). None: ``default``.
    """
    from .scenes import resolve_scene

    sc = resolve_scene(scene)
    return {"card.png": card_png(analysis, renderer=renderer, scene=sc),
            "preview.webp": preview_webp(analysis, renderer=renderer, scene=sc)}


# --- card ----------------------------------------------------------------------------

def card_selection(selection: Selection, count: int = CARD_POSES) -> Selection:
    """The ``count`` most important keyframes of ``selection`` (by pick order), in time order.

    Returns a :class:`kaihara_kf.model.Selection` of those frames (``uniform``:
    as many evenly spaced frames over the clip).
    """
    picked = np.asarray(selection.pick_order, dtype=np.int64)[:count]
    if len(picked) == 0:
        picked = np.asarray(selection.keyframes, dtype=np.int64)[:count]
    keys = np.sort(picked)
    F = len(selection.score)
    uniform = np.unique(np.round(np.linspace(0, max(F - 1, 0), len(keys))).astype(np.int64))
    return dataclasses.replace(selection, keyframes=keys, pick_order=picked, uniform=uniform)


def _card_scene(scene: Scene, tile_w: int, tile_h: int) -> Scene:
    return dataclasses.replace(
        scene, name=f"{scene.name}-card",
        sheet=dataclasses.replace(scene.sheet, layout="strip", header=False, plot=False,
                                  uniform_row=False, padding=4, columns=0),
        tile=dataclasses.replace(scene.tile, width=int(tile_w), height=int(tile_h), margin=0.05),
        labels=dataclasses.replace(scene.labels, size=_CARD_LABEL))


def _card_tile_width(keyframes, fps: float) -> int:
    """Tile width at which every label ("6", then "f1287 · 10.73 s") fits unabridged."""
    from .sheet import load_font

    font = load_font(_CARD_LABEL)
    need = 0.0
    for i, k in enumerate(keyframes):
        # As sheet.py lays out a strip label: number box (text + 6), 4 px, then the text.
        need = max(need, font.getlength(str(i + 1)) + 6 + 4 + font.getlength(f"f{int(k)} · {int(k) / fps:.2f} s"))
    return max(_CARD_TILE[0], int(np.ceil(need)) + 2)


def card_png(analysis: Analysis, *, renderer: Renderer, scene: Scene) -> bytes:
    """The card image (see the module docstring); PNG bytes."""
    from ..pipeline import Analysis, sheet_input
    from .sheet import render_sheet

    sub = Analysis(clip=analysis.clip, poses=analysis.poses, features=analysis.features,
                   selection=card_selection(analysis.selection))
    inp = sheet_input(sub)
    tw, th = _card_tile_width(sub.selection.keyframes, inp.fps), _CARD_TILE[1]
    result = render_sheet(inp, _card_scene(scene, tw, th), layout="strip", renderer=renderer)
    tallest = max((t.figure_box[3] - t.figure_box[1] for t in result.tiles if t.figure_box), default=0)
    if 0 < tallest < MIN_FIGURE_PX:
        # One shared scale: a lying or crouching pose shrinks every figure. Enlarge the
        # tiles (at most 2.5x, so a crawl stays a card) until the tallest one is 100 px.
        f = min(MIN_FIGURE_PX / tallest * 1.03, 2.5)
        result = render_sheet(inp, _card_scene(scene, round(tw * f), round(th * f)), layout="strip",
                              renderer=renderer)
    return result.png


# --- preview -------------------------------------------------------------------------

def preview_frames(n_frames: int, fps: float) -> np.ndarray:
    """Frame indices the preview shows: ~``PREVIEW_FPS`` per clip second, at most 40, at least 2."""
    duration = n_frames / float(fps)
    n = int(min(PREVIEW_MAX_FRAMES, max(2, round(duration * PREVIEW_FPS))))
    n = min(n, max(n_frames, 1))
    return np.unique(np.round(np.linspace(0, max(n_frames - 1, 0), n)).astype(np.int64))


def _smooth(u: np.ndarray, half: int) -> np.ndarray:
    """Moving average over ±``half`` samples (edges: shorter windows)."""
    if half <= 0 or len(u) < 3:
        return u
    c = np.concatenate([[0.0], np.cumsum(u)])
    i = np.arange(len(u))
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, len(u))
    return (c[hi] - c[lo]) / (hi - lo)


def preview_webp(analysis: Analysis, *, renderer: Renderer, scene: Scene) -> bytes:
    """The animated preview (see the module docstring); WebP bytes."""
    from PIL import Image

    from .camera import Camera
    from ..pipeline import sheet_input
    from .sheet import plan_tiles, render_tiles

    inp = sheet_input(analysis)
    frames = preview_frames(inp.n_frames, inp.fps)
    sc = dataclasses.replace(scene, tile=dataclasses.replace(scene.tile, width=PREVIEW_WIDTH,
                                                             height=PREVIEW_HEIGHT, margin=0.06))
    plan = plan_tiles(inp, sc, frames)
    body, view, figs, grounds, cam = plan
    # plan_tiles centres every tile on its own pose; a preview that jumps with each arm
    # swing is hard to watch, so the sideways follow is smoothed over ±0.2 s, as far as
    # each pose stays inside its frame.
    right = view.right
    u = cam.targets @ right
    lo = np.array([float(((c @ right) - r).min()) for c, r in (f.extent_points() for f in figs)]) - u
    hi = np.array([float(((c @ right) + r).max()) for c, r in (f.extent_points() for f in figs)]) - u
    shift = np.clip(_smooth(u, 2) - u, hi - cam.half_width, lo + cam.half_width)
    shift = np.where(hi - lo < 2 * cam.half_width, shift, 0.0)
    cam = Camera(view=cam.view, targets=cam.targets + shift[:, None] * right[None], half_width=cam.half_width,
                 half_height=cam.half_height, width=cam.width, height=cam.height, distance=cam.distance)
    # The sheet's renderer path: every frame in one atlas pass, at the tessellation the
    # scale needs (one call per frame at full detail cost twice the whole sheet).
    tiles = render_tiles(dataclasses.replace(plan, camera=cam), sc, renderer)
    w, h = cam.width, cam.height
    rgba = np.stack([tiles.atlas[y:y + h, x:x + w] for x, y in tiles.origins])
    rgb = _compose(rgba, cam, sc, inp, frames, grounds, body)
    images = [Image.fromarray(f, "RGB") for f in rgb]
    buf = io.BytesIO()
    images[0].save(buf, format="WEBP", save_all=True, append_images=images[1:], duration=PREVIEW_FRAME_MS,
                   loop=0, quality=70, method=4, minimize_size=False)
    return buf.getvalue()


def _compose(rgba: np.ndarray, cam, scene, inp, frames, grounds, body) -> np.ndarray:
    """``(T, H, W, 4)`` premultiplied renders over the tile colour and a soft shadow → ``(T, H, W, 3) uint8``."""
    T, H, W = rgba.shape[:3]
    bg = np.asarray(scene.tile.background, dtype=np.float32) / 255.0
    base = np.broadcast_to(bg, (T, H, W, 3)).astype(np.float32)
    if scene.floor.kind != "none":
        # A blurred ellipse on the floor under the body's centre: contact and flight read
        # without the sheet's per-limb shadow (that needs Pillow drawing per frame).
        pos = inp.positions[frames]
        centre = pos.mean(axis=1)
        centre[:, 1] = grounds
        d = centre - cam.targets
        px = ((d @ cam.view.right) / cam.half_width + 1) * 0.5 * W
        py = (1 - (d @ cam.view.up) / cam.half_height) * 0.5 * H
        rx = 0.22 * body.size / cam.metres_per_pixel
        ry = max(2.0, rx * abs(np.sin(np.radians(cam.view.elevation))) + 1.5)
        xs = np.arange(W, dtype=np.float32)[None, None, :]
        ys = np.arange(H, dtype=np.float32)[None, :, None]
        q = ((xs - px[:, None, None]) / rx) ** 2 + ((ys - py[:, None, None]) / ry) ** 2
        m = np.exp(-1.5 * q).astype(np.float32) * np.float32(scene.floor.opacity)
        col = np.asarray(scene.floor.colour, dtype=np.float32) / 255.0
        base = base * (1 - m[..., None]) + col * m[..., None]
    alpha = rgba[..., 3:4].astype(np.float32) * (1.0 / 255.0)
    out = rgba[..., :3].astype(np.float32) + base * (255.0 * (1.0 - alpha))
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
