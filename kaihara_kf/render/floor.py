"""The floor under each figure: its height, the soft contact shadow and the world-fixed grid.

Drawn in 2-D under the rendered figure (:mod:`kaihara_kf.render.compose` puts it
there). ``shadow`` is the figure projected straight down onto the ground, blurred,
and darker where a body part is close to the ground, so contact reads at a glance;
``grid`` is a world-fixed 0.5 m grid (it slides under a travelling figure). The
floor under each pose is :func:`local_ground`, so capture noise in the floor
height neither lifts standing poses off their shadow nor hides a jump's flight.
:func:`shadow_extent` is what the framing keeps inside a tile
(:mod:`kaihara_kf.render.plan`); :func:`floor_layers` is what the compositor lays
under the figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .plan import TilePlan
    from .scenes import Scene

__all__ = ["local_ground", "shadow_extent", "floor_layers"]


def _floor_points(points: np.ndarray, ground: float) -> np.ndarray:
    g = np.array(points, dtype=np.float64)
    g[..., 1] = ground
    return g


def local_ground(positions: np.ndarray, ground: float, fps: float, window_s: float = 0.35,
                 drawn=None) -> np.ndarray:
    """``(F,)`` floor height to draw under each frame.

    Captured floors are not flat to the centimetre (CMU 05_06's lowest point while
    standing drifts by ±8 cm), so one clip-wide ground makes some standing poses
    float and others sink. Under frame p the floor is the lowest point reached
    within ±``window_s`` of p, kept between the clip's ``ground`` and the pose's own
    lowest point: a pose touching the floor stands on its shadow, and a jump's
    flight (shorter than twice the window) still floats above the take-off floor.
    ``drawn`` ``(P,) bool``: only these points count (None: all).
    """
    pos = np.asarray(positions, dtype=np.float64)
    if drawn is not None:
        pos = pos[:, np.asarray(drawn, dtype=bool)]
    low = pos[:, :, 1].min(axis=1)
    w = max(1, int(round(window_s * fps))) if math.isfinite(window_s * fps) else 1
    w = min(w, len(low))
    padded = np.pad(low, w, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(padded, 2 * w + 1).min(axis=1)
    return np.minimum(np.maximum(win, ground), low)


def shadow_extent(fig, ground):
    """Spheres bounding the floor shadow (so the framing keeps it inside the tile)."""
    pts = _floor_points(fig.points[fig.body.drawn], ground)
    return pts, np.full(len(pts), 2.5 * fig.body.radius)


def _gaussian_kernel(sigma: float) -> np.ndarray:
    r = max(1, int(math.ceil(3.0 * sigma)))
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return (k / k.sum()).astype(np.float32)


def _blur(stack: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of ``(T, H, W)`` float32 (zero outside)."""
    k = _gaussian_kernel(sigma)
    r = len(k) // 2
    out = np.pad(stack, ((0, 0), (0, 0), (r, r)))
    out = np.lib.stride_tricks.sliding_window_view(out, len(k), axis=2) @ k
    out = np.pad(out, ((0, 0), (r, r), (0, 0)))
    return np.ascontiguousarray(np.lib.stride_tricks.sliding_window_view(out, len(k), axis=1) @ k)


def _shapes_max(p0, p1, seg_val, half_width, centres, radii, ell_val, height: int, width: int) -> np.ndarray:
    """Hard-edged capsules and ellipses, the darkest value wherever they overlap.

    ``p0, p1`` ``(T, B, 2)`` segment ends and ``seg_val`` ``(T, B)``; ``centres``
    ``(T, J, 2)``, ``radii`` ``(rx, ry)`` and ``ell_val`` ``(T, J)``; pixel
    coordinates inside each tile's box of ``height × width``. Returns ``(T, height, width)``.
    """
    ys = (np.arange(height, dtype=np.float32) + 0.5)[None, None, :, None]
    xs = (np.arange(width, dtype=np.float32) + 0.5)[None, None, None, :]
    d = (p1 - p0).astype(np.float32)
    inv = 1.0 / np.maximum((d * d).sum(-1), 1e-12)
    ax = xs - p0[..., 0, None, None]
    ay = ys - p0[..., 1, None, None]
    t = np.clip((ax * d[..., 0, None, None] + ay * d[..., 1, None, None]) * inv[..., None, None], 0.0, 1.0)
    ex = ax - t * d[..., 0, None, None]
    ey = ay - t * d[..., 1, None, None]
    inside = ex * ex + ey * ey <= np.float32(half_width * half_width)
    if p0.shape[1]:
        out = np.where(inside, seg_val[..., None, None], np.float32(0)).max(axis=1)
    else:  # a skeleton without bones: joints only
        out = np.zeros((p0.shape[0], height, width), np.float32)
    rx, ry = radii
    qx = (xs - centres[..., 0, None, None]) * np.float32(1.0 / rx)
    qy = (ys - centres[..., 1, None, None]) * np.float32(1.0 / ry)
    ell = np.where(qx * qx + qy * qy <= 1.0, ell_val[..., None, None], np.float32(0)).max(axis=1)
    return np.maximum(out, ell)


def _upsample(stack: np.ndarray, factor: int, height: int, width: int) -> np.ndarray:
    """Bilinear ×``factor`` of ``(T, h, w)`` cell values to ``(T, height, width)`` pixels."""
    if factor == 1:
        return stack[:, :height, :width]

    def axis_weights(n_out, n_in):
        c = (np.arange(n_out, dtype=np.float32) + 0.5) / factor - 0.5
        i0 = np.clip(np.floor(c).astype(np.int64), 0, n_in - 1)
        i1 = np.clip(i0 + 1, 0, n_in - 1)
        f = np.clip(c - np.floor(c), 0, 1).astype(np.float32)
        return i0, i1, f

    y0, y1, fy = axis_weights(height, stack.shape[1])
    x0, x1, fx = axis_weights(width, stack.shape[2])
    rows = stack[:, y0] * (1 - fy)[None, :, None] + stack[:, y1] * fy[None, :, None]
    return rows[:, :, x0] * (1 - fx) + rows[:, :, x1] * fx


@dataclass(frozen=True)
class _ShadowStyle:
    """Shadow sizes in pixels: line width, joint ellipse radius, blur σ, grid step, blur reach."""

    width: int
    jr: float
    sigma: float
    step: int
    reach: int


def _shadow_style(plan: TilePlan) -> _ShadowStyle:
    r_px = plan.body.radius / plan.camera.metres_per_pixel
    sigma = max(1.0, 1.2 * r_px)
    step = max(1, min(3, int(sigma // 1.8)))  # cells a third of σ or finer: the blur hides them
    reach = int(math.ceil(3.0 * sigma / step)) * step + step
    return _ShadowStyle(width=max(1, int(round(2.4 * r_px))), jr=1.3 * r_px, sigma=sigma, step=step, reach=reach)


def _shadow_boxes(plan: TilePlan, style: _ShadowStyle) -> np.ndarray:
    """``(N, 2)`` int: each figure's shadow origin ``(x0, y0)`` in its tile's pixels (may lie outside)."""
    cam, body = plan.camera, plan.body
    lo = np.stack([cam.project(_floor_points(fig.points[body.drawn], g), int(t)).min(axis=0)
                   for fig, g, t in zip(plan.figures, plan.grounds, plan.figure_tile)])  # per figure
    tight = 0.5 * style.width + style.jr + 1
    return (np.floor(lo - tight).astype(np.int64) // style.step) * style.step - style.reach


def _shadow_masks(plan: TilePlan, style: _ShadowStyle, origins: np.ndarray) -> np.ndarray:
    """Floor shadow of every figure → ``(N, h, w)`` float32 in 0..1, each at its ``origins`` ``(N, 2)``.

    The figure projected onto its floor: bones as lines 2.4 r wide, joints as flat
    ellipses, each as dark as the part is close to the ground (exp(−h / 0.35 size)),
    the darkest winning where they meet, then blurred by 1.2 r (r = limb radius in
    pixels). Shapes are evaluated with numpy per grid cell (one to three pixels, finer
    than the blur) of every figure at once, then Gaussian-blurred and upsampled
    bilinearly.
    """
    cam, body = plan.camera, plan.body
    seg = body.segments
    drawn = np.nonzero(body.drawn)[0]
    step = style.step
    pos = np.stack([f.points for f in plan.figures])  # (N, P, 3)
    grounds = np.asarray(plan.grounds, dtype=np.float64)
    floor = pos.copy()
    floor[..., 1] = grounds[:, None]
    px = np.stack([cam.project(floor[i], int(t)) for i, t in enumerate(plan.figure_tile)])  # per figure
    px = ((px - origins[:, None, :]) / step).astype(np.float32)
    weight = np.exp(-np.maximum(pos[..., 1] - grounds[:, None], 0.0) / (0.35 * body.size)).astype(np.float32)
    p0, p1 = px[:, seg[:, 0]], px[:, seg[:, 1]]
    sv = 0.5 * (weight[:, seg[:, 0]] + weight[:, seg[:, 1]])
    ce, ev = px[:, drawn], weight[:, drawn]
    # The tight grid (shapes only) inside the blur's reach on every side.
    inner = style.reach // step
    hi = np.maximum(np.maximum(p0.max(axis=1), p1.max(axis=1)) if len(seg) else -np.inf, ce.max(axis=1))
    hi = hi + (0.5 * style.width + style.jr + 1) / step
    gw, gh = (max(int(math.ceil(v)) - inner, 1) for v in hi.max(axis=0))
    off = np.float32(inner)
    N = len(px)
    chunk = max(1, (1 << 21) // max((len(seg) + len(drawn)) * gh * gw, 1))  # bounds the temporaries
    m = np.concatenate([
        _shapes_max(p0[c:c + chunk] - off, p1[c:c + chunk] - off, sv[c:c + chunk], 0.5 * style.width / step,
                    ce[c:c + chunk] - off, (style.jr / step, 0.5 * style.jr / step), ev[c:c + chunk], gh, gw)
        for c in range(0, N, chunk)])
    m = np.pad(m, ((0, 0), (inner, inner), (inner, inner)))
    m = _blur(m, style.sigma / step)
    return np.clip(_upsample(m, step, m.shape[1] * step, m.shape[2] * step), 0.0, 1.0)


def _grid_mask(plan: TilePlan, tile: int) -> np.ndarray:
    """The world-fixed floor grid of one tile, ``(H, W)`` float32 in 0..1 (Pillow lines, supersampled)."""
    from PIL import Image, ImageDraw

    cam = plan.camera
    W, H = cam.width, cam.height
    ss = 2  # supersampled lines, downsampled: smooth and deterministic
    mask = Image.new("L", (W * ss, H * ss), 0)
    draw = ImageDraw.Draw(mask)
    anchor = cam.targets[tile]
    size = plan.body.size
    ground = float(plan.grounds[np.nonzero(plan.figure_tile == tile)[0][0]])
    step = 0.5 if size > 1.0 else 0.25
    span = 1.6 * size
    c0 = np.floor(anchor[[0, 2]] / step) * step
    ticks = np.arange(-math.ceil(span / step), math.ceil(span / step) + 1) * step
    n = 24
    for axis in (0, 1):  # a few dozen lines
        for t in ticks:
            a = np.zeros((2, 3))
            a[:, 1] = ground
            a[:, 0 if axis == 0 else 2] = c0[axis] + t
            a[:, 2 if axis == 0 else 0] = c0[1 - axis] + np.array([-span, span])
            seg = a[0] + (a[1] - a[0]) * np.linspace(0, 1, n)[:, None]
            dist = np.linalg.norm((seg - anchor)[:, [0, 2]], axis=1)
            fade = np.clip(1 - dist / span, 0, 1)
            px = cam.project(seg, tile) * ss
            for k in range(n - 1):
                v = int(round(255 * fade[k] * fade[k + 1]))
                if v:
                    draw.line([tuple(px[k]), tuple(px[k + 1])], fill=v, width=ss)
    return np.asarray(mask.resize((W, H), Image.Resampling.BOX), dtype=np.float32) * (1.0 / 255.0)


def floor_layers(plan: TilePlan, scene: Scene) -> tuple[np.ndarray, np.ndarray] | None:
    """``(masks (N, h, w) float32, origins (N, 2))``: each figure's floor in its tile's pixels, or None.

    ``grid`` gives one mask per tile; a grid sheet has one figure per tile."""
    kind = scene.floor.kind
    if kind == "none":
        return None
    if kind == "grid":
        T = len(plan.frames)
        return np.stack([_grid_mask(plan, t) for t in range(T)]), np.zeros((T, 2), np.int64)
    style = _shadow_style(plan)
    origins = _shadow_boxes(plan, style)
    return _shadow_masks(plan, style, origins), origins

