"""The picture of a diff: NEW over OLD's ghost where the change is largest, the deviation below.

A sheet in the usual style (:mod:`kaihara_kf.render`): a header (what was compared,
the verdict, a colour key), a row of tiles, a plot. The tiles are the moments where
the pose changed most — each changed range's peak — then NEW's logical keyframes
inside the changed ranges (at most :data:`MAX_TILES`; a clip that did not change
shows its keyframes). Each tile is one camera (the project's automatic view of NEW —
turned about the vertical when another side shows the changed limbs' movement clearly
better — one scale for the sheet, framed to hold both versions) and three layers:

1. a glow in :data:`MARK_RGB` around NEW's limbs of every body part whose deviation
   at that moment is over the tolerance — the changed limbs marked — over the tile and
   NEW's floor shadow;
2. OLD, rendered by the same renderer as its own figure set in :data:`GHOST_RGB`,
   composed at :data:`GHOST_ALPHA` — the ghost;
3. NEW in its own colours, opaque, on top; over it, OLD's bones in the changed parts as
   dashed lines, so a ghost limb hidden behind NEW still shows where it was.

When the pose changed and the placement change is one turn and shift of the whole clip
(the rigid fit leaves less than the tolerance), OLD is drawn turned and shifted onto NEW
so the ghost shows the pose change; otherwise both stand where their files put them (a
moved capture shows its move). Two renderer
calls (OLD, NEW), numpy for the layers, Pillow for text: the bytes are the same on
every run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .match import body_parts
from .model import MotionDiff

__all__ = ["DiffTile", "DiffPicture", "render_diff", "choose_moments", "GHOST_RGB", "GHOST_ALPHA", "MARK_RGB",
           "MAX_TILES"]

#: OLD's figure colour before it is made translucent, and how opaque the ghost is.
GHOST_RGB = (120, 120, 128)
GHOST_ALPHA = 0.45
#: The glow around changed limbs, and its opacity at the limb.
MARK_RGB = (214, 30, 110)
MARK_ALPHA = 0.55
#: Most tiles a diff sheet shows; columns per row.
MAX_TILES = 12
_COLUMNS = 6


@dataclass(frozen=True, eq=False)
class DiffTile:
    """One tile of a diff sheet.

    Attributes
    ----------
    frame : int — NEW's frame
    row : int — the compared moment (index into the diff's per-frame arrays)
    kind : {'largest', 'keyframe'}
    box : tuple[int, int, int, int] — ``(x0, y0, x1, y1)`` on the sheet
    deviation_m : float — the pose's largest joint deviation at this moment
    parts : tuple[str, ...] — body parts marked (over the tolerance here)
    new_px, old_px : (M, 2) float64 — the matched points of NEW and of the ghost, sheet pixels
    """

    frame: int
    row: int
    kind: str
    box: tuple
    deviation_m: float
    parts: tuple
    new_px: np.ndarray
    old_px: np.ndarray


@dataclass(frozen=True, eq=False)
class DiffPicture:
    """A finished diff sheet: ``png`` bytes, ``size`` (w, h), its tiles, the camera (JSON-able),
    how the ghost was placed, and seconds per step."""

    png: bytes
    size: tuple
    tiles: tuple
    camera: dict
    ghost: str
    timings: dict


def choose_moments(result: MotionDiff, keyframes=(), max_tiles: int = MAX_TILES) -> list[tuple[int, str]]:
    """``[(row, kind)]`` in time order: each pose range's peak (largest first), then NEW's
    keyframes inside the ranges by their deviation; the same for the placement's ranges
    when only the placement changed; the keyframes (evenly thinned) when nothing did."""
    frames = result.timeline.frames
    per = result.pose_per_frame
    if not len(frames):
        return []
    row_of = {int(f): i for i, f in enumerate(frames.tolist())}

    def nearest(frame):
        return row_of.get(int(frame), int(np.abs(frames - frame).argmin()))

    picked: dict[int, str] = {}
    ranges = sorted(result.ranges, key=lambda r: -r.peak_m) or sorted(result.placement.ranges, key=lambda r: -r.peak_m)
    for r in ranges[:max_tiles]:
        picked[nearest(r.peak_frame)] = "largest"
    spans = result.ranges or result.placement.ranges
    inside = [nearest(k) for k in keyframes if any(r.start <= k <= r.end for r in spans)]
    near = max(2, int(round(0.05 * result.timeline.rate)))  # a keyframe this close to a peak adds nothing
    score = per if result.ranges else result.placement_deviation
    for row in sorted(inside, key=lambda r: -score[r]):
        if len(picked) >= max_tiles:
            break
        if all(abs(row - p) > near for p in picked):
            picked[row] = "keyframe"
    if not picked:
        rows = sorted({nearest(k) for k in keyframes}) or [int(per.argmax())]
        take = np.unique(np.linspace(0, len(rows) - 1, min(len(rows), _COLUMNS)).round().astype(int))
        picked = {rows[i]: "keyframe" for i in take}
    return sorted(picked.items())


def _rigid(result: MotionDiff):
    """OLD → NEW placement when one turn and shift explains it and the pose changed too (else None):
    then the ghost shows the pose change; a move alone is shown as it is."""
    fit, tol = result.placement.fit, result.tolerance_m
    if result.placement.max_m <= tol or fit.residual_m > tol or not result.ranges:
        return None
    from .align import turn

    phi = np.radians(fit.yaw_deg)
    shift = np.asarray(fit.translation_m)
    return lambda pos: turn(pos, np.full(pos.shape[0], phi)) + shift


def _facing_the_change(result: MotionDiff, rows, new_pos: np.ndarray, old_pos: np.ndarray, v):
    """The automatic view, turned about the vertical (by 90°, 180° or 270°) when that shows the change
    clearly better: a change toward or away from the camera, or behind the body, shows nothing.

    Score of a view: how far the changed points move across the image (their displacement less
    its part along the view), at 70 % for points on the body's far side; the automatic view
    keeps its place unless another scores a quarter more.
    """
    from ..render.camera import View

    dev = result.pose_deviation
    if not dev.size or not len(rows):
        return v
    over = dev[rows] > result.tolerance_m  # (T, M)
    if not over.any():
        return v
    root = new_pos[:, [int(result.new.poses.landmarks["root"])]]
    moved = (new_pos[:, result.match.new] - old_pos[:, result.match.old])[over]
    where = (new_pos[:, result.match.new] - root)[over]

    def score(view):
        depth = moved @ view.back
        across = np.sqrt(np.maximum((moved * moved).sum(-1) - depth * depth, 0.0))
        return float((across * np.where(where @ view.back >= 0, 1.0, 0.7)).sum())

    turned = [View(v.mode, (v.azimuth + a) % 360.0, v.elevation, v.reason + f"; turned {a:g}° to face the change")
              for a in (180.0, 90.0, 270.0)]
    best = max(turned, key=score)
    return best if score(best) > 1.25 * score(v) else v


def _bodies(result: MotionDiff, scene):
    from ..render.figures import build_body

    fs = scene.figure
    out = []
    for v in (result.new, result.old):
        p = v.poses
        out.append(build_body(p.names, p.parents, p.positions, landmarks=p.landmarks, radius=fs.radius,
                              joint_scale=fs.joint_scale, head_scale=fs.head_scale, drawn=p.body))
    return out


def _plans(result: MotionDiff, rows, scene, view):
    """Two :class:`~kaihara_kf.render.plan.TilePlan` s sharing one camera: NEW's figures and OLD's ghosts."""
    from ..features import estimate_ground
    from ..render.camera import choose_view, frame_tiles
    from ..render.figures import build_figures, choose_detail
    from ..render.floor import local_ground, shadow_extent
    from ..render.plan import TOLERANCE_PX, TilePlan
    from .align import resample

    tl = result.timeline
    new_body, old_body = _bodies(result, scene)
    new_pos = resample(result.new.poses.positions, tl.new_frames[rows])
    old_pos = resample(result.old.poses.positions, tl.old_frames[rows])
    place = _rigid(result)
    if place is not None:
        old_pos = place(old_pos)
    fs = scene.figure
    colours = np.stack([np.asarray(c, dtype=np.float64) / 255.0 for c in (fs.centre, fs.left, fs.right)])
    ghost = np.tile(np.asarray(GHOST_RGB, dtype=np.float64) / 255.0, (3, 1))
    new_figs = build_figures(new_body, new_pos, colours)
    old_figs = build_figures(old_body, old_pos, ghost)
    np_ = result.new.poses
    grounds = local_ground(np_.positions, estimate_ground(np_), result.new.fps, drawn=new_body.drawn)
    grounds = grounds[np.clip(tl.frames[rows], 0, len(grounds) - 1)]
    v = choose_view(np_.positions, root=int(np_.landmarks["root"]), landmarks=np_.landmarks, sides=new_body.sides,
                    size=new_body.size, view=view, elevation=scene.camera.elevation)
    if v.mode == "auto":
        v = _facing_the_change(result, rows, new_pos, old_pos, v)
    extents = []
    for nf, of, g in zip(new_figs, old_figs, grounds):  # per tile: both figures and NEW's shadow inside
        (cn, rn), (co, ro) = nf.extent_points(), of.extent_points()
        sc, sr = shadow_extent(nf, g)
        extents.append((np.concatenate([cn, co, sc]), np.concatenate([rn, ro, sr])))
    anchors = new_pos[:, new_body.drawn].mean(axis=1)
    anchors[:, 1] = grounds
    cam = frame_tiles(v, extents, anchors, scene.tile.width, scene.tile.height, scene.tile.margin)
    detail = choose_detail(new_body, cam.metres_per_pixel, TOLERANCE_PX)
    frames = tl.frames[rows]
    common = dict(layout="grid", view=v, camera=cam, detail=detail, frames=frames, rows=("diff",) * len(rows),
                  figure_tile=np.arange(len(rows), dtype=np.int64), grounds=grounds, keyframes=frames)
    return (TilePlan(body=new_body, figures=tuple(new_figs), **common),
            TilePlan(body=old_body, figures=tuple(old_figs), **common), place is not None)


def _glow(plan, segments_per_tile, origins, shape, radius_px: float) -> np.ndarray:
    """(Ha, Wa) float32 in 0..1: soft capsules around each tile's changed limbs (NEW's pixels)."""
    cam = plan.camera
    h, w = cam.height, cam.width
    out = np.zeros(shape, np.float32)
    ys = (np.arange(h, dtype=np.float32) + 0.5)[:, None]
    xs = (np.arange(w, dtype=np.float32) + 0.5)[None, :]
    soft = 2.0
    for t, segs in enumerate(segments_per_tile):  # per tile: its changed bones, a dozen at most
        if not len(segs):
            continue
        pts = cam.project(plan.figures[t].points, t).astype(np.float32)
        p0, p1 = pts[segs[:, 0]], pts[segs[:, 1]]
        d = p1 - p0
        inv = 1.0 / np.maximum((d * d).sum(-1), 1e-6)
        best = np.full((h, w), np.inf, np.float32)
        for a, dd, k in zip(p0, d, inv):
            tt = np.clip(((xs - a[0]) * dd[0] + (ys - a[1]) * dd[1]) * k, 0.0, 1.0)
            ex, ey = xs - a[0] - tt * dd[0], ys - a[1] - tt * dd[1]
            np.minimum(best, ex * ex + ey * ey, out=best)
        mask = np.clip((radius_px + soft - np.sqrt(best)) / soft, 0.0, 1.0)
        ox, oy = origins[t].tolist()
        out[oy:oy + h, ox:ox + w] = mask
    return out


def _changed_parts(result: MotionDiff, rows) -> list[tuple]:
    """Per tile: the body parts over the tolerance there, most moved first."""
    dev = result.pose_deviation
    out = []
    for r in rows:  # per tile
        peak: dict = {}
        if dev.size:
            for part, d in zip(result.match.part, dev[r].tolist()):
                if d > result.tolerance_m:
                    peak[part] = max(peak.get(part, 0.0), d)
        out.append(tuple(sorted(peak, key=lambda p: -peak[p])))
    return out


def _segments_in(version, plan, parts_per_tile) -> list[np.ndarray]:
    """Per tile: the drawn bones of ``version`` (``plan.body.segments``) in that tile's changed parts."""
    p = version.poses
    part_of = body_parts(p.parents, p.landmarks, len(p.names))
    seg = plan.body.segments
    seg_part = [part_of[int(c)] for c in seg[:, 1]] if len(seg) else []
    return [seg[np.array([q in parts for q in seg_part], dtype=bool)] if len(seg) else seg for parts in parts_per_tile]


def _ghost_lines(rgb: np.ndarray, plan, segments, origins) -> np.ndarray:
    """OLD's changed bones as dashed lines over everything: where the ghost is hidden behind NEW,
    its changed limbs still show."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(rgb, "RGB")
    draw = ImageDraw.Draw(img)
    cam = plan.camera
    colour = tuple(int(c * 0.62) for c in GHOST_RGB)
    for t, segs in enumerate(segments):  # per tile: a dozen bones at most
        if not len(segs):
            continue
        ox, oy = origins[t].tolist()
        pts = cam.project(plan.figures[t].points, t) + np.array([ox, oy])
        for a, b in segs.tolist():
            (x0, y0), (x1, y1) = pts[a], pts[b]
            n = max(1, int(np.hypot(x1 - x0, y1 - y0) // 7))
            for k in range(n):  # 4 px on, 3 px off
                u0, u1 = k / n, min((k + 4 / 7) / n, 1.0)
                draw.line([(x0 + (x1 - x0) * u0, y0 + (y1 - y0) * u0), (x0 + (x1 - x0) * u1, y0 + (y1 - y0) * u1)],
                          fill=colour, width=2)
    return np.asarray(img)


def _layers(result: MotionDiff, new_plan, old_plan, rows, scene, renderer):
    """Render both figure sets; stack the glow, the ghost and NEW over the tile and NEW's floor,
    then OLD's changed bones dashed on top."""
    from ..render.atlas import RenderedTiles, render_tiles
    from ..render.compose import compose_tiles

    new_r = render_tiles(new_plan, scene, renderer)
    old_r = render_tiles(old_plan, scene, renderer)
    empty = RenderedTiles(atlas=np.zeros_like(new_r.atlas), origins=new_r.origins, passes=0)
    rgb = compose_tiles(new_plan, empty, scene).rgb.astype(np.float32)  # tile and NEW's floor
    parts = _changed_parts(result, rows)
    radius_px = 2.6 * new_plan.body.radius / new_plan.camera.metres_per_pixel + 1.5
    glow = _glow(new_plan, _segments_in(result.new, new_plan, parts), new_r.origins, new_r.atlas.shape[:2],
                 radius_px) * np.float32(MARK_ALPHA)
    rgb += glow[..., None] * (np.asarray(MARK_RGB, np.float32) - rgb)
    one = np.float32(1.0 / 255.0)
    for atlas, weight in ((old_r.atlas, np.float32(GHOST_ALPHA)), (new_r.atlas, np.float32(1.0))):
        src = atlas.astype(np.float32) * weight  # premultiplied "over"
        rgb = src[..., :3] + rgb * (1.0 - src[..., 3:4] * one)
    rgb = np.clip(rgb + np.float32(0.5), 0, 255).astype(np.uint8)
    rgb = _ghost_lines(rgb, old_plan, _segments_in(result.old, old_plan, parts), old_r.origins)
    return rgb, new_r.origins, parts


def render_diff(result: MotionDiff, *, keyframes=(), scene="default", view="auto", renderer=None,
                name: str | None = None) -> DiffPicture:
    """The diff sheet of ``result``. ``keyframes``: NEW's logical keyframes (frames);
    ``scene``: a preset name, TOML path or :class:`~kaihara_kf.render.scenes.Scene`."""
    from ..render.png import encode_png
    from ..render.scenes import resolve_scene
    from .page import draw_sheet

    clock = [time.perf_counter()]
    sc = resolve_scene(scene)
    if renderer is None:
        from ..render.backend import get_renderer

        renderer = get_renderer()
    moments = choose_moments(result, keyframes)
    rows = np.array([r for r, _ in moments], dtype=np.int64)
    new_plan, old_plan, placed = _plans(result, rows, sc, view)
    clock.append(time.perf_counter())
    atlas, origins, parts = _layers(result, new_plan, old_plan, rows, sc, renderer)
    clock.append(time.perf_counter())
    cam = new_plan.camera
    new_px = [cam.project(new_plan.figures[t].points[result.match.new], t) for t in range(len(rows))]
    old_px = [cam.project(old_plan.figures[t].points[result.match.old], t) for t in range(len(rows))]
    rgb, boxes = draw_sheet(result, new_plan, atlas, origins, moments, parts, sc,
                            name=name or result.new.clip.name or "motion", ghost_placed=placed)
    tiles = tuple(DiffTile(frame=int(result.timeline.frames[r]), row=int(r), kind=k, box=b,
                           deviation_m=float(result.pose_per_frame[r]) if result.pose_deviation.size else 0.0,
                           parts=p, new_px=n + np.array(b[:2]), old_px=o + np.array(b[:2]))
                  for (r, k), b, p, n, o in zip(moments, boxes, parts, new_px, old_px))
    clock.append(time.perf_counter())
    png = encode_png(rgb)
    clock.append(time.perf_counter())
    steps = dict(zip(("plan", "render", "draw", "png"), np.diff(clock).tolist()))
    return DiffPicture(png=png, size=(int(rgb.shape[1]), int(rgb.shape[0])), tiles=tiles, camera=new_plan.describe(),
                       ghost="turned and shifted onto NEW" if placed else "where its file puts it", timings=steps)
