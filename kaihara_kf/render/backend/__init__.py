"""Offscreen rendering behind one small protocol.

A :class:`Renderer` turns a :class:`RenderRequest` (posed figures, one tile's
camera, lights) into a premultiplied RGBA image ``(H, W, 4) uint8`` whose
background is transparent (alpha 0), so the sheet composes tiles, floors and
labels itself. Backends:

- ``osmesa`` (default) and ``egl``: :mod:`kaihara_kf.render.backend.pyrender_backend`,
  the only module that touches OpenGL;
- ``fake``: :class:`FakeRenderer`, projected stick figures drawn with
  Pillow, no GL, for tests of everything around the renderer.

:func:`get_renderer` keeps one renderer per backend per process (an OpenGL
context is expensive to make) and releases them at exit.
"""

from __future__ import annotations

import atexit
import os
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from ...errors import UsageError
from ...options import BACKENDS  # the one list of backends (the CLI offers the GL ones)

if TYPE_CHECKING:
    from ..camera import Camera
    from ..figures import Detail, Figure

__all__ = ["BACKENDS", "RenderRequest", "Renderer", "FakeRenderer", "get_renderer", "release_renderers"]


@dataclass(frozen=True, eq=False)
class RenderRequest:
    """One tile to draw.

    Attributes
    ----------
    figures : tuple[kaihara_kf.render.figures.Figure, ...]
        Drawn together into one image (a sheet draws all its tiles at once, each
        figure moved to its tile's place: see :mod:`kaihara_kf.render.atlas`).
    camera : kaihara_kf.render.camera.Camera
    tile : int
        Which of ``camera.targets`` to look at.
    ambient, key, fill : float
        Light intensities (see :class:`kaihara_kf.render.scenes.LightStyle`).
    detail : kaihara_kf.render.figures.Detail or None
        Tessellation (:func:`kaihara_kf.render.figures.choose_detail`); None: the full
        fixed detail.
    flat : bool
        Unlit: every surface its base colour (ghosts: a faint silhouette needs no
        shading, and it costs a fraction of the lit shader per pixel).
    """

    figures: tuple[Figure, ...]
    camera: Camera
    tile: int = 0
    ambient: float = 0.45
    key: float = 3.2
    fill: float = 1.4
    detail: Detail | None = None
    flat: bool = False


@runtime_checkable
class Renderer(Protocol):
    name: str

    def render(self, request: RenderRequest) -> np.ndarray:
        """``(camera.height, camera.width, 4) uint8``, premultiplied, background alpha 0."""
        ...

    def close(self) -> None:
        ...


class FakeRenderer:
    """Stick figures projected with the real camera and drawn with Pillow (no GL).

    Bones are thick round-capped lines ordered back to front, so the output has
    the figure's true silhouette scale and placement; tests of framing, sheets
    and the shells run without OpenGL.
    """

    name = "fake"

    def __init__(self):
        self.calls = 0

    def render(self, request: RenderRequest) -> np.ndarray:
        from PIL import Image, ImageDraw

        self.calls += 1
        cam = request.camera
        img = Image.new("RGBA", (cam.width, cam.height), (0, 0, 0, 0))
        draw = ImageDraw.Draw(img)
        px_per_m = 1.0 / cam.metres_per_pixel
        for fig in request.figures:
            b = fig.body
            pts = cam.project(fig.points, request.tile)
            depth = cam.depth(fig.points, request.tile)
            cols = [tuple(int(round(c * 255)) for c in rgb) + (255,) for rgb in fig.colours]
            seg = b.segments
            order = np.argsort(-(depth[seg[:, 0]] + depth[seg[:, 1]]), kind="stable")
            w = max(1, int(round(2 * b.radius * px_per_m)))
            jr = max(1.0, b.joint_radius * px_per_m)
            for k in order:  # a few dozen bones per tile
                i, j = int(seg[k, 0]), int(seg[k, 1])
                col = cols[int(b.sides[j])]
                (x0, y0), (x1, y1) = pts[i], pts[j]
                draw.line([(float(x0), float(y0)), (float(x1), float(y1))], fill=col, width=w)
                for x, y in ((x0, y0), (x1, y1)):
                    draw.ellipse([x - jr, y - jr, x + jr, y + jr], fill=col)
            if fig.head_transform is not None:
                (hx, hy), hr = cam.project(fig.head_centre, request.tile), b.head_radius * px_per_m
                draw.ellipse([hx - hr, hy - hr, hx + hr, hy + hr], fill=cols[0])
        return np.asarray(img, dtype=np.uint8).copy()

    def close(self) -> None:
        pass


_LOCK = threading.Lock()
_CACHE: dict = {}
_ATEXIT = False
_PID = os.getpid()


def get_renderer(backend: str | None = None) -> Renderer:
    """The process-wide renderer for ``backend`` (``osmesa`` by default), made on first use."""
    global _ATEXIT, _PID
    if backend is not None and backend not in BACKENDS:
        raise UsageError(f"backend '{backend}': unknown render backend; choose one of {', '.join(BACKENDS)}",
                         option="backend")
    with _LOCK:
        if os.getpid() != _PID:
            # A forked child (e.g. a worker pool) must not share its parent's GL
            # context: forget the inherited renderers without touching them.
            _CACHE.clear()
            _PID = os.getpid()
        if backend == "fake":
            key = "fake"
        else:
            from . import pyrender_backend

            key = pyrender_backend.resolve_platform(backend)
        r = _CACHE.get(key)
        if r is None:
            r = FakeRenderer() if key == "fake" else pyrender_backend.PyrenderRenderer(key)
            _CACHE[key] = r
            if not _ATEXIT:
                atexit.register(release_renderers)
                _ATEXIT = True
        return r


def release_renderers() -> None:
    """Close every cached renderer (registered with atexit; safe to call twice)."""
    with _LOCK:
        items = list(_CACHE.items())
        _CACHE.clear()
    for _, r in items:
        try:
            r.close()
        except Exception:  # at exit nothing useful can be done about a failed release
            pass
