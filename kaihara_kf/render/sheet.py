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
    The keyframes in one row of at most :data:`STRIP_COLUMNS` tiles, or two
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
    For gallery cards (``scenes/card.toml``): at most :data:`CARD_POSES` key poses,
    the most important by pick order, shown in time order in rows of three, a
    one-line header, no plot.

Stages
------
:func:`plan_sheet` (no GL, no pixels: which frames, figures, camera and
tessellation) → :func:`render_tiles` (every tile of a sheet drawn in one
renderer call: each figure is moved to its tile's place in one large
orthographic view, which the shared scale makes exact) → :func:`compose_tiles`
(numpy on the whole atlas: floor shadows, tile backgrounds, premultiplied
"over") → :func:`layout_page` (where header, sections, tiles, captions and plot
go) → :func:`draw_page` (tile placement with numpy, text and the score plot with
Pillow, PNG). :func:`render_sheet` runs them in order.

Every tile of a sheet shares one orthographic scale and one floor line
(:mod:`kaihara_kf.render.camera`); the tessellation follows from that scale
(:func:`kaihara_kf.render.figures.choose_detail`). The floor is drawn in 2-D under the
rendered figure: ``shadow`` is the figure projected straight down onto the
ground, blurred, and darker where a body part is close to the ground, so
contact reads at a glance; ``grid`` is a world-fixed 0.5 m grid (it slides under
a travelling figure). The floor under each pose is :func:`local_ground`, so
capture noise in the floor height neither lifts standing poses off their shadow
nor hides a jump's flight.

Output is deterministic: fixed fonts (DejaVu Sans, else Pillow's bundled font)
with the basic layout engine, a fixed draw order, and a PNG written here with no
metadata (filter "up", zlib level :data:`PNG_LEVEL`: see the README's
measurements).
"""

from __future__ import annotations

import math
import struct
import time
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .camera import Camera, choose_view, frame_tiles
from ..errors import UsageError
from .figures import Body, Detail, build_body, build_figures, choose_detail
from ..options import LAYOUTS
from .backend import RenderRequest
from .scenes import Scene

__all__ = ["SheetInput", "SheetResult", "TileInfo", "TilePlan", "RenderedTiles", "ComposedTiles", "PageLayout",
           "plan_sheet", "plan_tiles", "render_tiles", "compose_tiles", "layout_page", "draw_page", "render_sheet",
           "display_offsets", "local_ground", "important_keyframes", "encode_png", "FONT_CANDIDATES",
           "load_font", "STRIP_COLUMNS", "CARD_POSES", "PNG_LEVEL"]

FONT_CANDIDATES = (
    "/usr/share/fonts/truetype/dejavu/DejaVuSans{}.ttf",  # Debian/Ubuntu fonts-dejavu-core
    "/usr/share/fonts/dejavu/DejaVuSans{}.ttf",  # Fedora
    "/usr/share/fonts/TTF/DejaVuSans{}.ttf",  # Arch
    "/Library/Fonts/DejaVuSans{}.ttf",
)

#: Tiles per strip row; a strip has at most two rows.
STRIP_COLUMNS = 12
#: Key poses on a gallery card.
CARD_POSES = 6
CARD_COLUMNS = 3
#: zlib level of the PNG writer (filter "up"): on a 135_06 sheet level 3 is ~8 % larger
#: than Pillow's level 4 at about half the time; see the README's table.
PNG_LEVEL = 3
#: Silhouette tolerance of the tessellation, pixels (4x multisampled edges hide 0.3 px:
#: see the README's comparison with the fixed full detail).
TOLERANCE_PX = 0.3
#: Pixels one render pass may hold (4x multisampled: ~32 bytes a pixel on llvmpipe, so
#: ~32 MB; 2 M pixels a pass measured no faster).
PASS_PIXELS = 1 << 20
_ATLAS_MAX_SIDE = 4096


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

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class TileInfo:
    """One tile as placed on the sheet.

    Attributes
    ----------
    frame : int
    row : str
        'keyframes' | 'uniform' | 'overlay'
    box : tuple[int, int, int, int]
        ``(x0, y0, x1, y1)`` of the tile in the sheet, pixels.
    figure_box : tuple[int, int, int, int] or None
        Bounding box of the figure's pixels inside the tile, or None if empty.
    """

    frame: int
    row: str
    box: tuple
    figure_box: tuple | None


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
        :meth:`kaihara_kf.render.camera.Camera.to_dict` plus the tessellation.
    tiles : tuple[TileInfo, ...]
    timings : dict
        Seconds per stage: plan, render, compose, layout, draw, png (and the
        sums camera = plan, compose_total = compose + layout + draw + png).
    spans : tuple
        Overlay: each pose's horizontal pixel extent ``(x0, x1)`` in the overlay image.
    """

    png: bytes
    size: tuple
    layout: str
    camera: dict
    tiles: tuple
    timings: dict
    spans: tuple = ()


# --- fonts and small drawing helpers ------------------------------------------------

@lru_cache(maxsize=16)
def load_font(size: int, bold: bool = False):
    """DejaVu Sans at ``size`` px from the first existing candidate, else Pillow's bundled font."""
    from PIL import ImageFont

    for pattern in FONT_CANDIDATES:
        path = pattern.format("-Bold" if bold else "")
        if Path(path).is_file():
            return ImageFont.truetype(path, size, layout_engine=ImageFont.Layout.BASIC)
    try:
        return ImageFont.load_default(size)
    except TypeError:  # Pillow < 10.1: fixed-size bitmap font
        return ImageFont.load_default()


def _text_w(font, text: str) -> int:
    return int(math.ceil(font.getlength(text)))


def _fit(font, text: str, width: int) -> str:
    if _text_w(font, text) <= width:
        return text
    while text and _text_w(font, text + "…") > width:
        text = text[:-1]
    return text + "…"


def _wrap(font, parts, width: int, sep: str = " · ") -> list[str]:
    """Greedy line filling of ``parts`` joined by ``sep``; over-long parts are cut."""
    lines, cur = [], ""
    for part in parts:
        trial = part if not cur else cur + sep + part
        if cur and _text_w(font, trial) > width:
            lines.append(cur)
            cur = part
        else:
            cur = trial
    if cur:
        lines.append(cur)
    return [_fit(font, ln, width) for ln in lines]


def _rgb01(rgb) -> np.ndarray:
    return np.asarray(rgb, dtype=np.float64) / 255.0


def _filled(height: int, width: int, rgb) -> np.ndarray:
    """``(height, width, 3) uint8`` of one colour (one row built, then copied row by row:
    numpy broadcasts a 3-vector over a big array ~15x slower)."""
    row = np.tile(np.asarray(rgb, dtype=np.uint8), (max(width, 0), 1))
    out = np.empty((height, width, 3), dtype=np.uint8)
    out[:] = row[None]
    return out


def _mix(a, b, t: float) -> tuple:
    return tuple(int(round(x * (1 - t) + y * t)) for x, y in zip(a, b))


def _seconds(t: float, digits: int = 2) -> str:
    """A time for a label: ``10.73 s``; huge or odd values stay short (``1e+202 s``)."""
    if not math.isfinite(t):
        return "? s"
    return f"{t:.{digits}f} s" if abs(t) < 1e5 else f"{t:.3g} s"


def _captions(frame: int, fps: float) -> tuple:
    """Caption texts for a tile, longest first; the first that fits is drawn."""
    t = _seconds(frame / fps)
    return (f"f{frame} · {t}", t, f"f{frame}")


def _caption(font, frame: int, fps: float, width: int) -> str:
    options = _captions(frame, fps)
    for text in options:
        if _text_w(font, text) <= width:
            return text
    return min(options, key=lambda s: _text_w(font, s))


# --- floor ----------------------------------------------------------------------------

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


def _shadow_extent(fig, ground):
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


def _shadow_style(plan: "TilePlan") -> _ShadowStyle:
    r_px = plan.body.radius / plan.camera.metres_per_pixel
    sigma = max(1.0, 1.2 * r_px)
    step = max(1, min(3, int(sigma // 1.8)))  # cells a third of σ or finer: the blur hides them
    reach = int(math.ceil(3.0 * sigma / step)) * step + step
    return _ShadowStyle(width=max(1, int(round(2.4 * r_px))), jr=1.3 * r_px, sigma=sigma, step=step, reach=reach)


def _shadow_boxes(plan: "TilePlan", style: _ShadowStyle) -> np.ndarray:
    """``(N, 2)`` int: each figure's shadow origin ``(x0, y0)`` in its tile's pixels (may lie outside)."""
    cam, body = plan.camera, plan.body
    lo = np.stack([cam.project(_floor_points(fig.points[body.drawn], g), int(t)).min(axis=0)
                   for fig, g, t in zip(plan.figures, plan.grounds, plan.figure_tile)])  # per figure
    tight = 0.5 * style.width + style.jr + 1
    return (np.floor(lo - tight).astype(np.int64) // style.step) * style.step - style.reach


def _shadow_masks(plan: "TilePlan", style: _ShadowStyle, origins: np.ndarray) -> np.ndarray:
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


def _grid_mask(plan: "TilePlan", tile: int) -> np.ndarray:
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


# --- plan -----------------------------------------------------------------------------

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


def important_keyframes(inp: SheetInput, n: int) -> np.ndarray:
    """The ``n`` most important keyframes (earliest in the pick order), in time order."""
    keyframes = np.asarray(inp.keyframes, dtype=np.int64)
    if n >= len(keyframes):
        return keyframes
    order = keyframes if inp.pick_order is None else np.asarray(inp.pick_order, dtype=np.int64)
    return np.sort(order[:n])


def _anchor(points: np.ndarray, ground) -> np.ndarray:
    """Floor point under the centroid of ``points`` ``(..., P, 3)``; ``ground`` broadcasts."""
    a = points.mean(axis=-2)
    a[..., 1] = ground
    return a


def _extents(figs, grounds, floor: bool):
    out = []
    for f, ground in zip(figs, np.broadcast_to(np.asarray(grounds, dtype=np.float64), (len(figs),))):
        c, r = f.extent_points()
        if floor:
            sc, sr = _shadow_extent(f, ground)
            c, r = np.concatenate([c, sc]), np.concatenate([r, sr])
        out.append((c, r))
    return out


@dataclass(frozen=True, eq=False)
class TilePlan:
    """What a sheet draws, before any pixel: frames, figures, camera, tessellation.

    Attributes
    ----------
    layout : str
    body : kaihara_kf.render.figures.Body
    view : kaihara_kf.render.camera.View
    camera : kaihara_kf.render.camera.Camera
        One target per tile, one scale for all.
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
    """

    layout: str
    body: Body
    view: object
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

    def __iter__(self):
        # Older callers unpack ``body, view, figures, grounds, camera = plan_tiles(...)``.
        return iter((self.body, self.view, self.figures, self.grounds, self.camera))


@dataclass(frozen=True, eq=False)
class _Clip:
    """What every layout's plan starts from (one per sheet)."""

    body: Body
    view: object
    colours: np.ndarray
    floor_at: np.ndarray
    root: int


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


def _plan_tiles(inp: SheetInput, scene: Scene, clip: _Clip, layout: str, frames, rows, keyframes) -> TilePlan:
    frames = np.asarray(frames, dtype=np.int64)
    drawn = clip.body.drawn
    figs = build_figures(clip.body, inp.positions[frames], clip.colours)
    grounds = clip.floor_at[frames]
    cam = frame_tiles(clip.view, _extents(figs, grounds, scene.floor.kind != "none"),
                      _anchor(inp.positions[frames][:, drawn], grounds),
                      scene.tile.width, scene.tile.height, scene.tile.margin)
    return TilePlan(layout=layout, body=clip.body, view=clip.view, camera=cam,
                    detail=choose_detail(clip.body, cam.metres_per_pixel, TOLERANCE_PX), frames=frames,
                    rows=tuple(rows), figures=tuple(figs), figure_tile=np.arange(len(frames), dtype=np.int64),
                    grounds=grounds, keyframes=np.asarray(keyframes, dtype=np.int64))


def _plan_overlay(inp: SheetInput, scene: Scene, clip: _Clip, keyframes) -> TilePlan:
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
    pos += (sgn * off)[:, None, None] * right[None, None, :]
    fades = 0.62 * (1.0 - np.arange(K) / max(K - 1, 1))
    figs = build_figures(body, pos, clip.colours, fades=fades, fade_to=_rgb01(scene.tile.background))
    grounds = clip.floor_at[frames]
    ext = _extents(figs, grounds, scene.floor.kind != "none")
    c_all = np.concatenate([c for c, _ in ext])
    r_all = np.concatenate([r for _, r in ext])
    height = int(round(scene.tile.height * 1.25))
    cam = frame_tiles(v, [(c_all, r_all)], _anchor(pos[:, body.drawn].reshape(-1, 3), float(grounds.mean()))[None],
                      scene.tile.width, height, scene.tile.margin, fit_aspect=True, max_aspect=9.0)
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
                    grounds=grounds, keyframes=frames, label_x=label_x, spans=tuple(spans))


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

    For tests and benchmarks that check framing or render the same tiles another
    way; it unpacks as ``body, view, figures, grounds, camera`` for older callers.
    """
    frames = np.asarray(frames, dtype=np.int64)
    return _plan_tiles(inp, scene, _clip(inp, scene, view), "grid", frames, ["keyframes"] * len(frames),
                       np.asarray(inp.keyframes, dtype=np.int64))


# --- render -----------------------------------------------------------------------------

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


def render_tiles(plan: TilePlan, scene: Scene, renderer) -> RenderedTiles:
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
            figs, pcam = plan.figures, cam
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


# --- compose (numpy) -----------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ComposedTiles:
    """Finished tile pictures: floor and figure over the tile background.

    Attributes
    ----------
    rgb : (Ha, Wa, 3) uint8
        The atlas of :class:`RenderedTiles`, composed.
    origins : (T, 2) int64
    figure_boxes : tuple
        Per tile, the figure's pixel box ``(x0, y0, x1, y1)`` inside the tile, or None.
    """

    rgb: np.ndarray
    origins: np.ndarray
    figure_boxes: tuple


def _floor_layers(plan: TilePlan, scene: Scene) -> tuple[np.ndarray, np.ndarray] | None:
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


def compose_tiles(plan: TilePlan, rendered: RenderedTiles, scene: Scene) -> ComposedTiles:
    """Floor under, figure over (premultiplied "over"), with numpy on the whole atlas.

    Only the pixels that a figure or a floor touches are computed (gathered, blended
    in float32, scattered back); every other pixel is the tile background.
    """
    atlas = rendered.atlas
    Ha, Wa = atlas.shape[:2]
    h, w = plan.camera.height, plan.camera.width
    rgb = _filled(Ha, Wa, scene.tile.background)
    alpha = atlas[..., 3]
    # Figure boxes of all tiles at once from the atlas grid.
    R, C = Ha // h, Wa // w
    solid = (alpha > 0).reshape(R, h, C, w)
    rows_any = solid.any(axis=3).transpose(0, 2, 1).reshape(R * C, h)
    cols_any = solid.any(axis=1).reshape(R * C, w)
    boxes = []
    for ox, oy in rendered.origins.tolist():  # per tile
        k = (oy // h) * C + ox // w
        ys, xs = np.nonzero(rows_any[k])[0], np.nonzero(cols_any[k])[0]
        boxes.append((int(xs[0]), int(ys[0]), int(xs[-1]) + 1, int(ys[-1]) + 1) if len(xs) else None)
    # The floor of every tile in one atlas-sized mask (each figure's shadow placed by slicing).
    floor = _floor_layers(plan, scene)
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
    idx = np.flatnonzero(touched)
    bg = _rgb01(scene.tile.background).astype(np.float32)
    if mask is None:
        base = np.broadcast_to(bg, (len(idx), 3))
    else:
        a = (np.float32(scene.floor.opacity) * mask.reshape(-1)[idx])[:, None]
        base = bg + a * (_rgb01(scene.floor.colour).astype(np.float32) - bg)
    src = atlas.reshape(-1, 4)[idx]
    keep = np.float32(255.0) - src[:, 3:4].astype(np.float32)  # 255 × (1 − alpha)
    out = src[:, :3].astype(np.float32) + base * keep
    rgb.reshape(-1, 3)[idx] = np.clip(out + np.float32(0.5), 0, 255).astype(np.uint8)
    return ComposedTiles(rgb=rgb, origins=rendered.origins, figure_boxes=tuple(boxes))


# --- lay out ------------------------------------------------------------------------------

@dataclass(frozen=True)
class TextItem:
    """One string: ``(x, y)`` top-left, ``font`` 'label' | 'title', ``colour`` RGB."""

    x: float
    y: float
    text: str
    font: str
    colour: tuple


@dataclass(frozen=True)
class BoxItem:
    """A filled rectangle ``(x0, y0, x1, y1)`` (number badges, the colour key)."""

    box: tuple
    colour: tuple


@dataclass(frozen=True)
class TilePlacement:
    """Tile ``tile`` of the plan at ``(x, y)`` on the page."""

    tile: int
    x: int
    y: int


@dataclass(frozen=True, eq=False)
class PageLayout:
    """Where everything goes on the page; :func:`draw_page` only paints it.

    Attributes
    ----------
    size : tuple[int, int]
    placements : tuple[TilePlacement, ...]
    texts : tuple[TextItem, ...]
    boxes : tuple[BoxItem, ...]
    plot : tuple[int, int, int, int] or None
        The score plot's box.
    """

    size: tuple
    placements: tuple
    texts: tuple
    boxes: tuple
    plot: tuple | None


def _columns(layout: str, scene: Scene, n: int) -> int:
    if layout == "strip":
        return n if n <= STRIP_COLUMNS else -(-n // 2)
    if layout == "card":
        return n if n <= CARD_COLUMNS else -(-n // 2)
    if layout == "overlay":
        return 1
    return n if scene.sheet.columns == 0 else min(scene.sheet.columns, n)


def _header_parts(inp: SheetInput, plan: TilePlan) -> list:
    p = inp.params
    n_all = len(inp.keyframes)
    dur = inp.n_frames / inp.fps
    shown = len(plan.keyframes)
    count = (f"{shown} of {n_all} keyframes (most important)" if shown < n_all else f"{n_all} keyframes")
    if p.get("auto_count"):
        count += " (adaptive)"
    if plan.layout == "card":  # one short line: what the card shows first
        return [f"{shown} of {n_all} key poses" if shown < n_all else f"{n_all} key poses", _seconds(dur),
                f"{inp.n_frames} frames"]
    parts = [f"{inp.n_frames} frames", _seconds(dur), f"{inp.fps:g} fps", count]
    if p.get("method"):
        parts.append(f"method {p['method']}")
    # δ and γ mean something only to the paper's method; elsewhere they would mislead.
    if p.get("delta_frames") is not None and p.get("method", "kaihara") == "kaihara":
        parts.append(f"δ {p['delta_frames']:g}, γ {p.get('gamma_frames', 0):g} frames")
    v = plan.view
    parts.append(f"view {v.mode} (az {v.azimuth:.0f}°, el {v.elevation:.0f}°)")
    return parts


def layout_page(inp: SheetInput, plan: TilePlan, scene: Scene) -> PageLayout:
    """Header, section titles, tiles with captions and the plot, top to bottom."""
    st, fs = scene.sheet, scene.figure
    layout = plan.layout
    font = load_font(scene.labels.size)
    bold = load_font(int(round(scene.labels.size * 1.5)), bold=True)
    pad = st.padding
    lab = scene.labels.colour
    dim = _mix(lab, st.background, 0.25)
    accent = fs.left if fs.left != fs.right else lab
    tw, th = plan.camera.width, plan.camera.height
    cap_h = font.size + 6
    K = len(plan.keyframes)
    cols = _columns(layout, scene, K)
    label_rows = 2 if layout == "overlay" else 1
    content_w = cols * tw + (cols - 1) * pad
    min_w = {"strip": 0 if not st.plot else 360, "card": 3 * scene.tile.width + 2 * pad}.get(layout, 360)
    W = max(content_w, min_w) + 2 * pad
    texts, boxes, placements = [], [], []

    y = pad
    if st.header:
        key_w = 2 * (font.size + 14) + _text_w(font, "left") + _text_w(font, "right")
        texts.append(TextItem(pad, y, _fit(bold, inp.name, W - 2 * pad - key_w), "title", lab))
        kx = W - pad
        for label, rgb in (("right", fs.right), ("left", fs.left)):  # the colour key, right-aligned
            kx -= _text_w(font, label)
            texts.append(TextItem(kx, y + bold.size - font.size, label, "label", lab))
            kx -= font.size + 4
            boxes.append(BoxItem((kx, y + bold.size - font.size + 2, kx + font.size - 2, y + bold.size), rgb))
            kx -= 10
        parts = _header_parts(inp, plan)
        lines = _wrap(font, parts, W - 2 * pad)
        if layout == "card":
            lines = lines[:1]
        for i, line in enumerate(lines):
            texts.append(TextItem(pad, y + bold.size + 4 + i * (font.size + 3), line, "label",
                                  _mix(lab, st.background, 0.2)))
        y += bold.size + 4 + (font.size + 3) * len(lines) + 5

    if layout == "overlay":
        sections = [("overlay", "Logical keyframes along the path of travel, early (faded) to late")]
    else:
        sections = [("keyframes", f"Logical keyframes ({K}, in time order)")]
        if "uniform" in plan.rows:
            sections.append(("uniform", f"Evenly spaced frames ({plan.rows.count('uniform')}, for comparison)"))
    show_titles = layout in ("grid", "overlay")
    kf_number = {int(k): i + 1 for i, k in enumerate(plan.keyframes)}
    for name, title in sections:
        if show_titles:
            texts.append(TextItem(pad, y, title, "label", lab))
            y += font.size + 6
        group = [t for t, r in enumerate(plan.rows) if r == name]
        for r0 in range(0, len(group), cols):  # rows of tiles
            for c, t in enumerate(group[r0:r0 + cols]):
                x = pad + c * (tw + pad)
                placements.append(TilePlacement(t, x, y))
                frame = int(plan.frames[t])
                if name == "keyframes":
                    num = str(kf_number[frame])
                    nw = _text_w(font, num) + 6
                    boxes.append(BoxItem((x, y + th + 2, x + nw, y + th + cap_h), accent))
                    texts.append(TextItem(x + 3, y + th + 3, num, "label", scene.tile.background))
                    texts.append(TextItem(x + nw + 4, y + th + 3, _caption(font, frame, inp.fps, tw - nw - 4),
                                          "label", lab))
                elif name == "uniform":
                    texts.append(TextItem(x, y + th + 3, _caption(font, frame, inp.fps, tw), "label", dim))
                else:
                    texts.extend(_overlay_labels(inp, plan, font, x, y, cap_h, lab))
            y += th + cap_h * label_rows + pad
    plot = None
    if st.plot and layout != "card":
        plot = (pad, y, W - pad, y + st.plot_height)
        y += st.plot_height + pad
    return PageLayout(size=(int(W), int(y)), placements=tuple(placements), texts=tuple(texts), boxes=tuple(boxes),
                      plot=plot)


def _overlay_labels(inp: SheetInput, plan: TilePlan, font, x: int, y: int, cap_h: int, colour) -> list:
    """Each pose's label under it, on the second line where it would touch its left neighbour."""
    w, h = plan.camera.width, plan.camera.height
    out = []
    prev_end = [-1e9, -1e9]
    for i, (k, lx) in enumerate(zip(plan.keyframes.tolist(), plan.label_x.tolist())):  # K labels
        text = f"{i + 1}: f{k} {_seconds(k / inp.fps).replace(' ', '')}"
        wtxt = _text_w(font, text)
        tx = min(max(x + lx - wtxt / 2, x), x + w - wtxt)
        line = 0 if tx > prev_end[0] + 4 else 1
        prev_end[line] = tx + wtxt
        out.append(TextItem(tx, y + h + 3 + line * cap_h, text, "label", colour))
    return out


# --- score plot -----------------------------------------------------------------------

def _nice_step(span: float, max_ticks: int = 10) -> float:
    """A 1-2-2.5-5 × 10^n step giving at most ``max_ticks`` intervals over ``span`` (any span)."""
    if not (math.isfinite(span) and span > 0):
        return 1.0
    raw = span / max_ticks
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * mag >= raw * (1 - 1e-12):
            return m * mag
    return 10.0 * mag


def _score_title(inp: SheetInput) -> str:
    """What the plotted score is: ``params["score_label"]`` (+ ``score_unit``), else the
    method's entry in ``selection.SCORE_LABELS``, else "selection score (METHOD)"."""
    from .. import selection

    p = inp.params
    method = p.get("method")
    label = p.get("score_label") or getattr(selection, "SCORE_LABELS", {}).get(method or "kaihara")
    if not label:
        label = f"selection score ({method})" if method else "selection score"
    unit = p.get("score_unit")
    return f"{label} ({unit})" if unit else str(label)


def _draw_plot(draw, box, inp: SheetInput, scene: Scene, accent, font, keyframes, numbered=True):
    """The score over time with the keyframes marked; frames without a finite score are shown, not hidden."""
    x0, y0, x1, y1 = box
    lab = scene.labels.colour
    grey = _mix(lab, scene.sheet.background, 0.6)
    warn = (0xC0, 0x20, 0x20)
    F = inp.n_frames
    raw = np.asarray(inp.score, dtype=np.float64).reshape(-1)
    finite = np.isfinite(raw)
    n_bad = int((~finite).sum()) if len(raw) else 0
    title = _score_title(inp)
    if n_bad:
        title += f" · {n_bad} frames without a finite score (red)"
    draw.text((x0, y0), _fit(font, title, x1 - x0), font=font, fill=lab)
    th = font.size + 4
    px0, px1 = x0 + 44, x1 - 8
    py0, py1 = y0 + th + 2 * (font.size + 3), y1 - font.size - 8  # two rows of numbers above, time axis below
    s = np.where(finite, raw, 0.0)
    smax = float(s.max()) if len(s) and float(s.max()) > 0 else 1.0
    smin = min(float(s.min()) if len(s) else 0.0, 0.0)
    span = smax - smin if smax > smin else 1.0
    fx = lambda f: px0 + (px1 - px0) * (f / max(F - 1, 1))  # noqa: E731
    fy = lambda v: py1 - (py1 - py0) * ((v - smin) / span)  # noqa: E731
    draw.rectangle([px0, py0, px1, py1], outline=grey)
    n_cols = max(2, min(F, int(px1 - px0)))
    cols = np.linspace(0, max(F - 1, 0), n_cols)
    idx = np.clip(np.round(cols).astype(np.int64), 0, max(len(raw) - 1, 0))
    vals = np.interp(cols, np.arange(len(s)), s) if len(s) > 1 else np.zeros_like(cols)
    ok = finite[idx] if len(raw) else np.ones(n_cols, dtype=bool)
    xs = [fx(c) for c in cols.tolist()]
    fill = _mix(accent, scene.sheet.background, 0.82)
    line = _mix(accent, lab, 0.5)
    # The curve in runs of finite values; each gap is a red band, not a zero.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    for a, b in zip(edges[::2].tolist(), edges[1::2].tolist()):  # runs of finite columns
        pts = [(xs[i], fy(float(vals[i]))) for i in range(a, b)]
        if len(pts) > 1:
            draw.polygon([(pts[0][0], py1)] + pts + [(pts[-1][0], py1)], fill=fill)
            draw.line(pts, fill=line, width=1)
        else:
            draw.line([(pts[0][0], py1), pts[0]], fill=line, width=1)
    bad = np.flatnonzero(np.diff(np.concatenate([[0], (~ok).astype(np.int8), [0]])))
    for a, b in zip(bad[::2].tolist(), bad[1::2].tolist()):  # runs of non-finite columns
        draw.rectangle([xs[a], py0 + 1, max(xs[b - 1], xs[a] + 1), py1 - 1], fill=_mix(warn, scene.sheet.background, 0.7))
    draw.text((x0, py0 - 2), f"{smax:.3g}", font=font, fill=lab)
    draw.text((x0, py1 - font.size), f"{smin:.3g}" if smin < 0 else "0", font=font, fill=lab)
    # Time axis: at most ~10 ticks at a 1-2-5 step whatever the duration (fps may be extreme).
    dur = (F - 1) / inp.fps if F > 1 and inp.fps > 0 else 0.0
    if math.isfinite(dur) and dur > 0:
        step = _nice_step(dur)
        for t in (np.arange(int(math.floor(dur / step + 1e-9)) + 1) * step).tolist():  # ≤ 11 ticks
            x = fx(t * inp.fps)
            draw.line([(x, py1), (x, py1 + 3)], fill=grey)
            label = f"{t:g} s"
            draw.text((min(max(x - _text_w(font, label) / 2, px0), px1 - _text_w(font, label)), py1 + 4),
                      label, font=font, fill=lab)
    for u in inp.uniform:
        x = fx(int(u))
        draw.line([(x, py1 - 6), (x, py1)], fill=_mix(lab, scene.sheet.background, 0.3), width=2)
    ends = [-1e9, -1e9]  # right end of the last number in each of two label rows
    for i, k in enumerate(keyframes):
        k = int(k)
        x = fx(k)
        y = fy(float(s[k])) if 0 <= k < len(s) else py1
        label = str(i + 1)
        lw = _text_w(font, label)
        row = 0 if x - lw / 2 > ends[0] + 2 else 1
        ends[row] = x + lw / 2
        top = py0 - (font.size + 3) * (row + 1)
        draw.line([(x, top + font.size + 2), (x, py1)], fill=accent, width=1)
        draw.ellipse([x - 3, y - 3, x + 3, y + 3], fill=accent)
        if numbered:
            draw.text((x - lw / 2, top), label, font=font, fill=accent)


# --- draw -----------------------------------------------------------------------------

def encode_png(rgb: np.ndarray, level: int = PNG_LEVEL) -> bytes:
    """``(H, W, 3) uint8`` → PNG bytes: filter "up" on every row, zlib ``level``, no metadata.

    Deterministic for a given zlib; ~2× faster than Pillow's adaptive filtering at
    level 4 for ~8 % more bytes on a sheet (README, Rendering).
    """
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    H, W = rgb.shape[:2]
    rows = rgb.reshape(H, W * 3)
    raw = np.empty((H, W * 3 + 1), dtype=np.uint8)
    raw[:, 0] = 2  # "up": each byte minus the one above (flat sheets compress well)
    raw[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=raw[1:, 1:])

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", W, H, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw.tobytes(), level))
            + chunk(b"IEND", b""))


def draw_page(inp: SheetInput, plan: TilePlan, composed: ComposedTiles, page: PageLayout, scene: Scene,
              timings: dict | None = None) -> tuple[bytes, tuple]:
    """Paint ``page``: tiles copied in with numpy, then text, badges and plot with Pillow.

    Returns ``(png, tiles)`` with a :class:`TileInfo` per placed tile.
    """
    from PIL import Image, ImageDraw

    t0 = time.perf_counter()
    W, H = page.size
    sheet = _filled(H, W, scene.sheet.background)
    tw, th = plan.camera.width, plan.camera.height
    tiles = []
    for pl in page.placements:  # per tile: one slice copy
        ox, oy = composed.origins[pl.tile].tolist()
        sheet[pl.y:pl.y + th, pl.x:pl.x + tw] = composed.rgb[oy:oy + th, ox:ox + tw]
        tiles.append(TileInfo(frame=int(plan.frames[pl.tile]), row=plan.rows[pl.tile],
                              box=(pl.x, pl.y, pl.x + tw, pl.y + th), figure_box=composed.figure_boxes[pl.tile]))
    img = Image.fromarray(sheet, "RGB")
    draw = ImageDraw.Draw(img)
    fonts = {"label": load_font(scene.labels.size), "title": load_font(int(round(scene.labels.size * 1.5)), bold=True)}
    for b in page.boxes:
        draw.rectangle(list(b.box), fill=b.colour)
    for t in page.texts:
        draw.text((t.x, t.y), t.text, font=fonts[t.font], fill=t.colour)
    if page.plot is not None:
        fs = scene.figure
        accent = fs.left if fs.left != fs.right else scene.labels.colour
        _draw_plot(draw, page.plot, inp, scene, accent, fonts["label"], plan.keyframes)
    t1 = time.perf_counter()
    png = encode_png(np.asarray(img))
    if timings is not None:
        timings["draw"] = t1 - t0
        timings["png"] = time.perf_counter() - t1
    return png, tuple(tiles)


# --- the sheet ------------------------------------------------------------------------

def render_sheet(inp: SheetInput, scene: Scene, *, layout=None, view="auto", renderer=None) -> SheetResult:
    """Plan, render, compose, lay out and draw one sheet; ``renderer`` is a :class:`~kaihara_kf.render.backend.Renderer`."""
    if renderer is None:
        from .backend import get_renderer

        renderer = get_renderer()
    layout = layout or scene.sheet.layout
    if layout not in LAYOUTS:
        raise UsageError(f"unknown layout '{layout}'; choose one of {', '.join(LAYOUTS)}")
    if len(inp.keyframes) == 0:
        raise UsageError(f"{inp.name}: no keyframes to draw")
    timings: dict = {}
    t0 = time.perf_counter()
    plan = plan_sheet(inp, scene, layout, view)
    t1 = time.perf_counter()
    rendered = render_tiles(plan, scene, renderer)
    t2 = time.perf_counter()
    composed = compose_tiles(plan, rendered, scene)
    t3 = time.perf_counter()
    page = layout_page(inp, plan, scene)
    t4 = time.perf_counter()
    png, tiles = draw_page(inp, plan, composed, page, scene, timings)
    t5 = time.perf_counter()
    timings.update(plan=t1 - t0, render=t2 - t1, compose=t3 - t2, layout=t4 - t3, camera=t1 - t0,
                   compose_total=t5 - t2, passes=rendered.passes)
    camera = plan.camera.to_dict()
    d = plan.detail
    camera["tessellation"] = {"limb_sides": d.limb_sides, "joint": [d.joint_rows, d.joint_cols],
                              "head": [d.head_rows, d.head_cols]}
    return SheetResult(png=png, size=page.size, layout=layout, camera=camera, tiles=tiles, timings=timings,
                       spans=plan.spans)
