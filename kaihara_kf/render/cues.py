"""Motion cues: how the body got from one keyframe to the next, as geometry (no pixels).

A contact sheet shows poses; the cues show the movement between them (Assa et al.
2005, Bouvier-Zappa et al. 2007):

**Trails.** In each tile, the path of a hand or foot over the time since the previous
frame of its row (the previous keyframe for keyframe tiles and the overlay, the
previous evenly spaced frame below them; the clip's start before the first), drawn
in the limb's side colour and fading towards the past. Only an end effector whose
path leaves its final place by at least :data:`TRAIL_MIN_MOVE_M` gets one (a planted
foot or a resting hand does not). In the overlay, where every pose stands at its
display place, the path's display offset moves linearly in time from the previous
pose's to this one's, so a trail joins the two poses' hands or feet.

**Root path.** The pelvis's ground projection over the whole clip (on the local
floor, :func:`kaihara_kf.render.floor.local_ground`), with the shown keyframes
marked, in the overlay (display offsets interpolated the same way) and in every tile
of a tile layout with a floor — where the body travels: a path whose extent on the
floor is under :data:`ROOT_PATH_MIN_SPAN` of the body's size (a jump, a kick or a
dance in place) would only be a knot of marks under the feet, and is left out.

**Ghosts** are figures: :mod:`kaihara_kf.render.ghosts` chooses and draws them; the
frames between which they fall are :attr:`SheetCues.starts`.

Which cues a sheet gets is :func:`resolve_cues`: the scene's ``[motion]`` table
(``trails = "auto"`` is on in :data:`AUTO_TRAIL_LAYOUTS`), overridden by the
``trails``/``ghosts`` options. :mod:`kaihara_kf.render.strokes` projects the
geometry with each tile's camera and draws it under the figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .figures import CENTRE, LEFT, RIGHT
from .floor import local_ground
from .plan import overlay_fades

if TYPE_CHECKING:
    from .plan import TilePlan
    from .scenes import Scene
    from .sheet import SheetInput

__all__ = ["TRAIL_MIN_MOVE_M", "ROOT_PATH_MIN_SPAN", "TRAIL_EFFECTORS", "AUTO_TRAIL_LAYOUTS", "AUTO_PATH_LAYOUTS", "CueSettings", "Trail", "RootPath",
           "SheetCues", "resolve_cues", "plan_cues", "previous_frames", "offsets_at"]

#: How far (metres) an end effector's path must leave its final place to get a trail:
#: above capture jitter and a planted foot's roll, below a hand's swing in a walk.
TRAIL_MIN_MOVE_M = 0.10
#: Least extent of the root's floor path (its bounding box's diagonal), as a fraction of
#: the skeleton's size (:func:`kaihara_kf.render.figures.skeleton_size`, ~1.4 × height),
#: for it to be drawn.
ROOT_PATH_MIN_SPAN = 0.4
#: The end effectors that may get a trail: per limb, the first of these landmarks the rig has.
TRAIL_EFFECTORS = (("lhand",), ("rhand",), ("ltoes", "lfoot"), ("rtoes", "rfoot"))
#: Layouts in which ``trails = "auto"`` draws trails: there the movement between poses is
#: what the picture lacks (the overlay's poses stand apart, a card's six are far apart in
#: time); a grid's tiles are many and small, so they stay plain unless asked.
AUTO_TRAIL_LAYOUTS = ("overlay", "card")
#: Layouts in which ``root_path = "auto"`` draws the root path with the trails (tile
#: layouts only with a floor): not on cards, whose small tiles would show a whole clip's
#: path as a knot under the feet.
AUTO_PATH_LAYOUTS = ("overlay", "grid", "strip")
_SIDE_NAMES = {CENTRE: "centre", LEFT: "left", RIGHT: "right"}


@dataclass(frozen=True)
class CueSettings:
    """Which cues one sheet draws: trails (with the root path where it fits) and ghosts per gap."""

    trails: bool = False
    root_path: bool = False
    ghosts: int = 0

    @property
    def any(self) -> bool:
        return self.trails or self.root_path or self.ghosts > 0


def resolve_cues(scene: Scene, layout: str, trails: bool | None = None, ghosts: int | None = None) -> CueSettings:
    """The cues of a ``layout`` sheet in ``scene``; ``trails``/``ghosts`` (None: the scene's) override it.

    The root path goes with the trails where the scene's ``motion.root_path`` says
    (``auto``: in :data:`AUTO_PATH_LAYOUTS`), in the overlay and in tile layouts with a floor.
    """
    m = scene.motion
    on = (m.trails == "on" or (m.trails == "auto" and layout in AUTO_TRAIL_LAYOUTS)) if trails is None else bool(trails)
    path = on and (m.root_path == "on" or (m.root_path == "auto" and layout in AUTO_PATH_LAYOUTS))
    path = path and (layout == "overlay" or scene.floor.kind != "none")
    return CueSettings(trails=on, root_path=path, ghosts=int(m.ghosts if ghosts is None else ghosts))


@dataclass(frozen=True, eq=False)
class Trail:
    """The path of one end effector into one figure's pose.

    Attributes
    ----------
    figure, tile : int
        The figure of the plan it leads to, and its tile.
    frame, start : int
        The figure's frame and the first frame of the path (the previous frame of its row).
    point : int
        Point index; ``name`` its landmark (``lhand``, ``rtoes``...); ``side`` LEFT/RIGHT/CENTRE.
    points : (n, 3) float64, metres
        Frames ``start..frame`` in the plan's coordinates (display offsets applied).
    length_m : float
        Length of the path travelled (without display offsets).
    opacity : float
        0..1: the overlay's faded early poses get fainter trails.
    """

    figure: int
    tile: int
    frame: int
    start: int
    point: int
    name: str
    side: int
    points: np.ndarray
    length_m: float
    opacity: float = 1.0

    def to_dict(self) -> dict:
        return {"frame": self.frame, "from_frame": self.start, "point": self.name,
                "side": _SIDE_NAMES[self.side], "length_m": round(self.length_m, 4)}


@dataclass(frozen=True, eq=False)
class RootPath:
    """The pelvis's path on the floor over the whole clip.

    Attributes
    ----------
    points : (F, 3) float64, metres
        Every frame's pelvis projected onto its local floor (display offsets applied).
    marks : (M, 3) float64
        The shown keyframes' places on it.
    tiles : (T,) int64
        The tiles it is drawn in (every tile; the overlay's one).
    length_m : float
        Its length on the floor (without display offsets).
    """

    points: np.ndarray
    marks: np.ndarray
    tiles: np.ndarray
    length_m: float


@dataclass(frozen=True, eq=False)
class SheetCues:
    """The motion cues of one sheet, before any pixel.

    Attributes
    ----------
    settings : CueSettings
    starts : (N,) int64
        Per figure of the plan, the previous frame of its row (where its trail and its
        ghosts begin).
    trails : tuple[Trail, ...]
    root_path : RootPath or None
    """

    settings: CueSettings
    starts: np.ndarray
    trails: tuple = ()
    root_path: RootPath | None = None

    def tile_trails(self, tile: int) -> list:
        """The trails drawn in ``tile``, as the sidecar lists them."""
        return [t.to_dict() for t in self.trails if t.tile == tile]

    def describe(self) -> dict:
        """What the sidecar says about the cues (JSON-able)."""
        s = self.settings
        out = {"trails": s.trails, "root_path": self.root_path is not None, "ghosts": s.ghosts,
               "trail_min_move_m": TRAIL_MIN_MOVE_M}
        if self.root_path is not None:
            out["root_path_m"] = round(self.root_path.length_m, 4)
        return out


def _figure_frames(plan: TilePlan) -> np.ndarray:
    return plan.keyframes if plan.layout == "overlay" else plan.frames


def previous_frames(inp: SheetInput, plan: TilePlan) -> np.ndarray:
    """``(N,)`` per figure: the frame before it in its row's sequence (0 before the first).

    Keyframe tiles and overlay poses follow the selection's keyframes (all of them, also
    where a strip or a card shows a few), evenly spaced tiles the evenly spaced frames.
    """
    frames = _figure_frames(plan)
    rows = plan.rows if plan.layout != "overlay" else ("overlay",) * len(frames)
    out = np.zeros(len(frames), dtype=np.int64)
    for row in set(rows):  # one or two rows
        seq = np.sort(np.asarray(inp.uniform if row == "uniform" else inp.keyframes, dtype=np.int64))
        sel = np.array([r == row for r in rows])
        f = frames[sel]
        i = np.searchsorted(seq, f, side="left") - 1
        out[sel] = np.where(i >= 0, seq[np.maximum(i, 0)], 0)
    return np.minimum(out, frames)


def offsets_at(frames, key_frames, key_offsets) -> np.ndarray:
    """``(n, 3)`` display offsets at ``frames``: linear in time between the keyframes' offsets.

    ``key_frames`` ``(K,)`` increasing, ``key_offsets`` ``(K, 3)``; constant before the
    first and after the last.
    """
    f = np.asarray(frames, dtype=np.float64)
    kf = np.asarray(key_frames, dtype=np.float64)
    ko = np.asarray(key_offsets, dtype=np.float64)
    return np.stack([np.interp(f, kf, ko[:, c]) for c in range(3)], axis=-1)


def _effectors(inp: SheetInput, plan: TilePlan) -> list:
    """``[(point, landmark name)]`` of the end effectors this rig has and draws."""
    lm, drawn = inp.landmarks or {}, plan.body.drawn
    out = []
    for names in TRAIL_EFFECTORS:
        for name in names:
            if name in lm and drawn[int(lm[name])]:
                out.append((int(lm[name]), name))
                break
    return out


def _trails(inp: SheetInput, plan: TilePlan, starts: np.ndarray, offsets: np.ndarray) -> tuple:
    frames = _figure_frames(plan)
    effectors = _effectors(inp, plan)
    if not effectors:
        return ()
    points = np.array([p for p, _ in effectors])
    pos = inp.positions
    overlay = plan.layout == "overlay"
    fades = overlay_fades(len(frames)) if overlay else np.zeros(len(frames))
    out = []
    for i, (s, f) in enumerate(zip(starts.tolist(), frames.tolist())):  # per figure, a few dozen
        if f - s < 1:
            continue
        path = pos[s:f + 1][:, points]  # (n, E, 3)
        moved = np.linalg.norm(path - path[-1:], axis=-1).max(axis=0)
        steps = np.linalg.norm(np.diff(path, axis=0), axis=-1).sum(axis=0)
        shift = offsets_at(np.arange(s, f + 1), plan.keyframes, offsets) if overlay else 0.0
        for e, (p, name) in enumerate(effectors):
            if moved[e] >= TRAIL_MIN_MOVE_M:
                out.append(Trail(figure=i, tile=int(plan.figure_tile[i]), frame=f, start=s, point=p, name=name,
                                 side=int(plan.body.sides[p]), points=path[:, e] + shift, length_m=float(steps[e]),
                                 opacity=float(1.0 - fades[i])))
    return tuple(out)


def _root_path(inp: SheetInput, plan: TilePlan, offsets: np.ndarray) -> RootPath | None:
    root = int(inp.landmarks.get("root", 0)) if inp.landmarks else 0
    pts = inp.positions[:, root].copy()
    if float(np.linalg.norm(np.ptp(pts[:, [0, 2]], axis=0))) < ROOT_PATH_MIN_SPAN * plan.body.size:
        return None
    pts[:, 1] = local_ground(inp.positions, float(inp.ground), inp.fps, drawn=plan.body.drawn)
    length = float(np.linalg.norm(np.diff(pts[:, [0, 2]], axis=0), axis=-1).sum())
    if plan.layout == "overlay":
        pts = pts + offsets_at(np.arange(len(pts)), plan.keyframes, offsets)
    return RootPath(points=pts, marks=pts[plan.keyframes], tiles=np.arange(len(plan.frames), dtype=np.int64),
                    length_m=length)


def plan_cues(inp: SheetInput, plan: TilePlan, settings: CueSettings) -> SheetCues:
    """The trails and the root path of ``plan`` that ``settings`` ask for (numpy, no pixels)."""
    starts = previous_frames(inp, plan)
    offsets = plan.offsets if plan.offsets is not None else np.zeros((len(plan.figures), 3))
    trails = _trails(inp, plan, starts, offsets) if settings.trails else ()
    path = _root_path(inp, plan, offsets) if settings.root_path else None
    return SheetCues(settings=settings, starts=starts, trails=trails, root_path=path)
