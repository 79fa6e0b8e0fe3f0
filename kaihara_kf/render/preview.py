"""Per-clip gallery assets: the card (the sheet's ``card`` layout) and an animated preview.

:func:`clip_extras` gives ``{"card.png": ..., "preview.webp": ...}`` for one
analysed clip and the frames on the card. The archive writes the files beside the
clip's sheet as ``<stem>.card.png`` and ``<stem>.preview.webp``, lists them in the
manifest record's ``outputs`` as ``card`` and ``preview`` (:data:`EXTRA_OUTPUTS`)
and records the card's frames in the sidecar; :mod:`kaihara_kf.archive.gallery`
shows them.

``card.png``
    A sheet in the ``card`` layout drawn with ``scenes/card.toml``
    (:func:`card_scene`): the most important key poses in time order, rows of
    three, one header line, tiles grown where needed so that the tallest figure is
    ``tile.min_figure_height`` (100 px) tall — the gallery shows the card at its
    own size, so a walk reads as a walk.
``preview.webp``
    An animated WebP loop (about :data:`PREVIEW_FPS` frames per second of clip
    time, at most :data:`PREVIEW_MAX_FRAMES` frames of 100 ms, so at most 4 s;
    a longer clip plays faster), :data:`PREVIEW_HEIGHT` px tall. Same view
    (:func:`kaihara_kf.render.camera.choose_view` over the whole clip), one scale for
    all frames, the scene's colours, lights and floor, composed like the sheet's
    tiles (:mod:`kaihara_kf.render.compose`); the camera follows the body sideways
    (smoothed) over a fixed floor line, so a jump rises and a walk walks on the
    spot of the image.

Pillow is imported inside the functions; importing this module costs numpy only.
"""

from __future__ import annotations

import dataclasses
import io
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..pipeline import Analysis
    from .backend import Renderer
    from .scenes import Scene
    from .sheet import SheetResult

__all__ = ["ClipExtras", "clip_extras", "card_scene", "card_sheet", "preview_webp", "preview_frames",
           "EXTRA_OUTPUTS", "PREVIEW_FPS", "PREVIEW_MAX_FRAMES", "PREVIEW_HEIGHT"]

#: name in ``ClipExtras.files`` → key in the manifest record's ``outputs``; file ``<stem>.<name>``.
EXTRA_OUTPUTS = {"card.png": "card", "preview.webp": "preview"}
PREVIEW_FPS = 10.0
PREVIEW_MAX_FRAMES = 40
PREVIEW_FRAME_MS = 100
PREVIEW_HEIGHT = 168
PREVIEW_WIDTH = 224
#: libwebp's effort (0 fastest .. 6 smallest) for the preview; see preview_webp.
PREVIEW_WEBP_METHOD = 2


@dataclass(frozen=True)
class ClipExtras:
    """A clip's gallery files and what is on the card.

    Attributes
    ----------
    files : dict[str, bytes]
        ``{"card.png": PNG, "preview.webp": animated WebP}`` (names: :data:`EXTRA_OUTPUTS`).
    card_frames : tuple[int, ...]
        The frames shown on the card, in time order.
    """

    files: dict
    card_frames: tuple


def clip_extras(analysis: Analysis, *, renderer: Renderer, scene: Scene | str | None = None) -> ClipExtras:
    """The card and the animated preview of one clip.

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
    card = card_sheet(analysis, renderer=renderer, scene=sc)
    return ClipExtras(files={"card.png": card.png, "preview.webp": preview_webp(analysis, renderer=renderer, scene=sc)},
                      card_frames=tuple(t.frame for t in card.tiles))


# --- card ----------------------------------------------------------------------------

def card_scene(scene: Scene) -> Scene:
    """``scenes/card.toml`` (layout, sizes, fonts, minimum figure size) in the look of ``scene``.

    Colours, lights, floor, figure proportions, camera elevation and motion cues
    come from ``scene`` so the cards match the archive's sheets; with the default
    scene this is ``card.toml`` itself.
    """
    from .scenes import load_scene

    card = load_scene("card")
    return dataclasses.replace(
        card, sheet=dataclasses.replace(card.sheet, background=scene.sheet.background),
        tile=dataclasses.replace(card.tile, background=scene.tile.background),
        figure=scene.figure, lights=scene.lights, floor=scene.floor, camera=scene.camera, motion=scene.motion,
        labels=dataclasses.replace(card.labels, colour=scene.labels.colour))


def card_sheet(analysis: Analysis, *, renderer: Renderer, scene: Scene) -> SheetResult:
    """The card: the sheet's ``card`` layout in :func:`card_scene`; its tiles say which frames."""
    from ..pipeline import sheet_input
    from .sheet import render_sheet

    return render_sheet(sheet_input(analysis), card_scene(scene), layout="card", renderer=renderer)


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

    from ..pipeline import sheet_input
    from .atlas import render_tiles
    from .camera import Camera
    from .compose import compose_tiles
    from .plan import plan_tiles

    inp = sheet_input(analysis)
    frames = preview_frames(inp.n_frames, inp.fps)
    sc = dataclasses.replace(scene, tile=dataclasses.replace(scene.tile, width=PREVIEW_WIDTH, height=PREVIEW_HEIGHT,
                                                             margin=0.06, min_figure_height=0))
    plan = plan_tiles(inp, sc, frames)
    cam, right = plan.camera, plan.view.right
    # plan_tiles centres every tile on its own pose; a preview that jumps with each arm
    # swing is hard to watch, so the sideways follow is smoothed over ±0.2 s, as far as
    # each pose stays inside its frame.
    u = cam.targets @ right
    extents = [f.extent_points() for f in plan.figures]
    lo = np.array([float(((c @ right) - r).min()) for c, r in extents]) - u
    hi = np.array([float(((c @ right) + r).max()) for c, r in extents]) - u
    shift = np.clip(_smooth(u, 2) - u, hi - cam.half_width, lo + cam.half_width)
    shift = np.where(hi - lo < 2 * cam.half_width, shift, 0.0)
    cam = Camera(view=cam.view, targets=cam.targets + shift[:, None] * right[None], half_width=cam.half_width,
                 half_height=cam.half_height, width=cam.width, height=cam.height, distance=cam.distance)
    plan = dataclasses.replace(plan, camera=cam)
    # The sheet's path: every frame in one atlas pass at the tessellation the scale
    # needs, then the sheet's compositor (floor shadow, premultiplied "over").
    composed = compose_tiles(plan, render_tiles(plan, sc, renderer), sc)
    images = [Image.fromarray(np.ascontiguousarray(composed.tile(t)), "RGB") for t in range(len(frames))]
    buf = io.BytesIO()
    # method 2, not libwebp's default 4: the same frames and quality setting, about half
    # the encoding time for ~4 % more bytes (the encoder was a third of the preview's cost).
    images[0].save(buf, format="WEBP", save_all=True, append_images=images[1:], duration=PREVIEW_FRAME_MS,
                   loop=0, quality=70, method=PREVIEW_WEBP_METHOD, minimize_size=False)
    return buf.getvalue()
