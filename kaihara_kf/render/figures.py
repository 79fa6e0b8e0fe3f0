"""Capsule-limb figures, instanced.

A figure is drawn from low-poly unit meshes built once per process and
tessellation (:func:`mesh_arrays`): an open unit cylinder (radius 1, axis +z
from 0 to 1) and a unit UV sphere. How finely is a :class:`Detail`, chosen per
sheet from the camera's metres per pixel (:func:`choose_detail`): the fewest
sides for which every outline stays within a fraction of a pixel of round, so a
5-pixel joint gets 80 triangles and a 14-pixel head more. :data:`FULL_DETAIL`
(10-sided limbs, 8 × 12 spheres) is the fixed tessellation used before. Each bone is the cylinder scaled to (r, r, length) and placed between
its two end points; each joint is a sphere of radius ``joint_scale * r``. A
cylinder capped by the spheres at its ends *is* a capsule, but unlike a real
capsule mesh it can be placed by one affine transform, so a whole figure is a
handful of instanced draws (one per colour and mesh) instead of one fresh mesh
per bone. The head is one larger sphere.

Sizes follow the skeleton: :func:`skeleton_size` is the tree diameter (longest
path along bones: fingertip to toe, about 1.4 × body height) from median bone lengths, so a
child's skeleton gets proportionally thinner limbs.

Left and right come from point names (:func:`point_sides`), case-insensitively:
``LeftArm``, ``l_hand``, ``Hand.L``, ``LThumb`` and CMU's ``lfemur`` are left;
CMU's ``lowerback`` and ``root`` are not. Unnamed children (BVH End Sites) take
their parent's side.

Points outside ``Poses.body`` (``build_body(drawn=...)``: a floor-level root node,
face markers, finger tips) get no joint and no limb and do not count for the size.

Everything is batched over tiles with numpy: no per-frame Python loop.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["CENTRE", "LEFT", "RIGHT", "point_sides", "skeleton_size", "Body", "build_body",
           "Figure", "build_figures", "Detail", "FULL_DETAIL", "choose_detail", "ring_count", "unit_mesh",
           "unit_meshes", "mesh_arrays", "figure_trimesh"]

CENTRE, LEFT, RIGHT = 0, 1, 2

# CMU-style bare prefixes ("lfemur") count only before a known body-part word, so
# "lowerback" and "root" stay in the centre.
_PARTS = (
    "hipjoint", "hip", "femur", "upleg", "upperleg", "thigh", "leg", "lowerleg", "tibia", "shin", "knee",
    "calf", "foot", "ankle", "toes", "toe", "toebase", "ball", "heel", "clavicle", "collar", "shoulder",
    "humerus", "arm", "upperarm", "forearm", "lowerarm", "elbow", "radius", "ulna", "wrist", "hand",
    "palm", "fingers", "finger", "fingerbase", "thumb", "index", "middle", "ring", "pinky", "eye", "ear",
    "handindex", "handthumb", "uparm", "lowleg",
)
_END = re.compile(r"(^|[^a-z])(end|site|nub|tip)([^a-z]|$)|end$")
_TOKEN = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def _name_side(name: str) -> int | None:
    base = name.rsplit(":", 1)[-1].rsplit("|", 1)[-1]
    low = base.lower()
    if "left" in low:
        return LEFT
    if "right" in low:
        return RIGHT
    tokens = [t.lower() for t in _TOKEN.findall(base)]
    if len(tokens) > 1:
        # "L_Hand", "LHand", "LThumb", "Hand_L", "hand.r"
        for tok in (tokens[0], tokens[-1]):
            if tok == "l":
                return LEFT
            if tok == "r":
                return RIGHT
    if low[:1] in ("l", "r") and low[1:].strip("_.-0123456789") in _PARTS:
        return LEFT if low[0] == "l" else RIGHT
    return None


def point_sides(names, parents) -> np.ndarray:
    """``(P,) int8``: :data:`CENTRE`, :data:`LEFT` or :data:`RIGHT` for each point."""
    parents = np.asarray(parents)
    sides = np.zeros(len(names), dtype=np.int8)
    for i, name in enumerate(names):  # once per skeleton, not per frame
        s = _name_side(str(name))
        if s is None:
            p = int(parents[i])
            # End sites and nubs ("End Site", "Head_end", "joint12") belong to their parent's side.
            unnamed = _END.search(str(name).lower()) or not re.search(r"[a-z]{3}", str(name).lower())
            s = int(sides[p]) if p >= 0 and unnamed else CENTRE
        sides[i] = s
    return sides


def skeleton_size(positions: np.ndarray, parents, drawn=None) -> float:
    """Tree diameter in metres: the longest path along bones (fingertip to toe, ≈ 1.4 × height).

    ``positions``: ``(F, P, 3)``; bone lengths are medians over frames. ``drawn``
    ``(P,) bool`` (None: all): only bones with both ends drawn count, so a
    floor-level root node or finger tips outside the body do not lengthen it.
    """
    parents = np.asarray(parents, dtype=np.int64)
    pos = np.asarray(positions, dtype=np.float64)
    child = np.nonzero(parents >= 0)[0]
    length = np.zeros(len(parents))
    if len(child):
        length[child] = np.median(np.linalg.norm(pos[:, child] - pos[:, parents[child]], axis=-1), axis=0)
        if drawn is not None:
            drawn = np.asarray(drawn, dtype=bool)
            length[child] *= drawn[child] & drawn[parents[child]]
    # Longest downward path from each point, children before parents (parents[p] < p).
    down = np.zeros(len(parents))
    best = 0.0
    for p in range(len(parents) - 1, -1, -1):  # per skeleton point, not per frame
        kids = child[parents[child] == p]
        if len(kids):
            legs = np.sort(down[kids] + length[kids])[::-1]
            down[p] = legs[0]
            best = max(best, legs[0] + (legs[1] if len(legs) > 1 else 0.0))
    return float(best) if best > 0 else 1.0


@dataclass(frozen=True, eq=False)
class Body:
    """What a clip's figures share.

    Attributes
    ----------
    parents : (P,) int64
    sides : (P,) int8
        Side of each point; a bone has the side of its child point.
    segments : (B, 2) int64
        ``(parent, child)`` of every drawn bone (zero-length bones dropped).
    head : int
        Point index of the head (bone end), or -1 when there is none (or it is not drawn).
    drawn : (P,) bool
        Points that belong to the drawn body: only they get joints, bones between
        two of them get limbs, and only they enter framing and the floor shadow.
    size : float
        :func:`skeleton_size`, metres.
    radius, joint_radius, head_radius : float
        Metres.
    """

    parents: np.ndarray
    sides: np.ndarray
    segments: np.ndarray
    head: int
    drawn: np.ndarray
    size: float
    radius: float
    joint_radius: float
    head_radius: float


def build_body(names, parents, positions, *, landmarks=None, radius=0.02, joint_scale=1.08,
               head_scale=0.058, drawn=None) -> Body:
    """Per-clip figure constants from the whole clip's ``positions`` ``(F, P, 3)``.

    ``drawn``: ``(P,) bool`` points of the body (``Poses.body``; None: all points).
    """
    parents = np.asarray(parents, dtype=np.int64)
    pos = np.asarray(positions, dtype=np.float64)
    P = len(parents)
    drawn = np.ones(P, dtype=bool) if drawn is None else np.asarray(drawn, dtype=bool).reshape(P).copy()
    if not drawn.any():  # nothing marked: draw everything rather than an empty tile
        drawn[:] = True
    size = skeleton_size(pos, parents, drawn)
    child = np.nonzero(parents >= 0)[0]
    lengths = np.median(np.linalg.norm(pos[:, child] - pos[:, parents[child]], axis=-1), axis=0)
    keep = child[(lengths > 1e-6 * size) & drawn[child] & drawn[parents[child]]]
    segments = np.stack([parents[keep], keep], axis=1) if len(keep) else np.zeros((0, 2), np.int64)
    head = -1
    if landmarks and "head" in landmarks:
        head = int(landmarks["head"])
    else:
        for i, n in enumerate(names):
            if str(n).lower() == "head":
                head = i
                break
    if head >= 0 and not drawn[head]:
        head = -1
    r = radius * size
    return Body(parents=parents, sides=point_sides(names, parents), segments=segments, head=head,
                drawn=drawn, size=size, radius=r, joint_radius=r * joint_scale,
                head_radius=head_scale * size if head >= 0 else 0.0)


@dataclass(frozen=True, eq=False)
class Figure:
    """One posed figure, ready for any renderer.

    Attributes
    ----------
    points : (P, 3) float64, metres (after any display offset)
    body : Body
    head_centre : (3,) float64
    colours : (3, 3) float64
        sRGB 0..1 for CENTRE, LEFT, RIGHT (already faded where asked).
    limb_transforms : (B, 4, 4) float64
        Unit cylinder → each bone of ``body.segments``.
    joint_transforms : (P, 4, 4) float64
        Unit sphere → each joint.
    head_transform : (4, 4) float64 or None
    """

    points: np.ndarray
    body: Body
    head_centre: np.ndarray
    colours: np.ndarray
    limb_transforms: np.ndarray
    joint_transforms: np.ndarray
    head_transform: np.ndarray | None

    def parts(self, detail: "Detail | None" = None):
        """``[(mesh, rgb, transforms)]`` grouped by colour and mesh.

        ``mesh`` is a key of :func:`unit_mesh`: ``("cylinder", sides)`` or
        ``("sphere", rows, cols)`` at ``detail`` (default :data:`FULL_DETAIL`).
        """
        d = FULL_DETAIL if detail is None else detail
        body = self.body
        seg_side = body.sides[body.segments[:, 1]]
        limb, joint, head = d.limb_key, d.joint_key, d.head_key
        out = []
        for side in (CENTRE, LEFT, RIGHT):
            rgb = tuple(float(c) for c in self.colours[side])
            limbs = self.limb_transforms[seg_side == side]
            joints = self.joint_transforms[(body.sides == side) & body.drawn]
            heads = None
            if side == CENTRE and self.head_transform is not None:
                if head == joint:
                    joints = np.concatenate([joints, self.head_transform[None]], axis=0)
                else:
                    heads = self.head_transform[None]
            if len(limbs):
                out.append((limb, rgb, limbs))
            if len(joints):
                out.append((joint, rgb, joints))
            if heads is not None:
                out.append((head, rgb, heads))
        return out

    def moved(self, offset) -> "Figure":
        """The same figure translated by ``offset`` ``(3,)`` metres (exactly: rotations untouched)."""
        off = np.asarray(offset, dtype=np.float64)

        def shift(m):
            if m is None:
                return None
            m = m.copy()
            m[..., :3, 3] += off
            return m

        return Figure(points=self.points + off, body=self.body, head_centre=self.head_centre + off,
                      colours=self.colours, limb_transforms=shift(self.limb_transforms),
                      joint_transforms=shift(self.joint_transforms), head_transform=shift(self.head_transform))

    def extent_points(self):
        """``(centres (N, 3), radii (N,))`` of spheres that bound the drawn figure."""
        b = self.body
        centres = self.points[b.drawn]
        radii = np.full(len(centres), b.joint_radius)
        if self.head_transform is not None:
            centres = np.concatenate([centres, self.head_centre[None]], axis=0)
            radii = np.concatenate([radii, [b.head_radius]])
        return centres, radii


def _frames(a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """``(..., 4, 4)`` maps of the unit cylinder onto segments a→b of radius r."""
    d = b - a
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    z = d / np.maximum(length, 1e-12)
    helper = np.where(np.abs(z[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)
    y = np.cross(z, x)
    m = np.zeros(a.shape[:-1] + (4, 4))
    m[..., :3, 0] = x * r
    m[..., :3, 1] = y * r
    m[..., :3, 2] = d
    m[..., :3, 3] = a
    m[..., 3, 3] = 1.0
    return m


def _spheres(c: np.ndarray, r) -> np.ndarray:
    m = np.zeros(c.shape[:-1] + (4, 4))
    idx = np.arange(3)
    m[..., idx, idx] = np.asarray(r, dtype=np.float64)[..., None] if np.ndim(r) else r
    m[..., :3, 3] = c
    m[..., 3, 3] = 1.0
    return m


def build_figures(body: Body, positions: np.ndarray, colours, *, fades=None, fade_to=None) -> list[Figure]:
    """Figures for ``positions`` ``(T, P, 3)``, all transforms computed in one batch.

    ``colours``: ``(3, 3)`` sRGB 0..1 (CENTRE, LEFT, RIGHT). ``fades`` ``(T,)`` in 0..1
    mixes each figure's colours toward ``fade_to`` (an sRGB colour).
    """
    pos = np.asarray(positions, dtype=np.float64)
    T = pos.shape[0]
    colours = np.asarray(colours, dtype=np.float64)
    fades = np.zeros(T) if fades is None else np.asarray(fades, dtype=np.float64)
    fade_to = np.ones(3) if fade_to is None else np.asarray(fade_to, dtype=np.float64)
    seg = body.segments
    limbs = _frames(pos[:, seg[:, 0]], pos[:, seg[:, 1]], body.radius)
    joints = _spheres(pos, body.joint_radius)
    heads = None
    head_c = np.zeros((T, 3))
    if body.head >= 0:
        h = pos[:, body.head]
        neck = pos[:, body.parents[body.head]] if body.parents[body.head] >= 0 else h - [0, 1, 0]
        up = h - neck
        up /= np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-12)
        # CMU's head point is mid-skull: the sphere sits a little above it.
        head_c = h + up * 0.25 * body.head_radius
        heads = _spheres(head_c, body.head_radius)
    cols = (1 - fades)[:, None, None] * colours[None] + fades[:, None, None] * fade_to[None, None]
    return [Figure(points=pos[t], body=body, head_centre=head_c[t], colours=cols[t],
                   limb_transforms=limbs[t], joint_transforms=joints[t],
                   head_transform=None if heads is None else heads[t]) for t in range(T)]


# --- tessellation -------------------------------------------------------------------

@dataclass(frozen=True)
class Detail:
    """How finely one sheet's unit meshes are tessellated.

    Attributes
    ----------
    limb_sides : int
        Sides of the limb cylinder.
    joint_rows, joint_cols : int
        Latitude bands and meridians of the joint sphere.
    head_rows, head_cols : int
        The same for the head sphere.
    """

    limb_sides: int = 10
    joint_rows: int = 8
    joint_cols: int = 12
    head_rows: int = 8
    head_cols: int = 12

    @property
    def limb_key(self) -> tuple:
        return ("cylinder", self.limb_sides)

    @property
    def joint_key(self) -> tuple:
        return ("sphere", self.joint_rows, self.joint_cols)

    @property
    def head_key(self) -> tuple:
        return ("sphere", self.head_rows, self.head_cols)

    def triangles(self, body: Body) -> int:
        """Triangles of one figure of ``body`` at this detail."""
        n_joints = int(body.drawn.sum())
        return (len(body.segments) * 2 * self.limb_sides + n_joints * 2 * self.joint_cols * (self.joint_rows - 1)
                + (2 * self.head_cols * (self.head_rows - 1) if body.head >= 0 else 0))


#: Today's fixed tessellation (10-sided limbs, 8 × 12 spheres), used where no scale is known.
FULL_DETAIL = Detail()


def ring_count(radius_px: float, tolerance_px: float = 0.2, lo: int = 6, hi: int = 48) -> int:
    """Even number of sides of a polygon whose outline stays within ``tolerance_px`` of a circle.

    A regular n-gon inscribed in a circle of radius r is at most r (1 − cos(π / n))
    inside it; that gap, in pixels, is what a faceted silhouette shows.
    """
    r = max(float(radius_px), 1e-9)
    ratio = 1.0 - min(float(tolerance_px) / r, 1.0)
    n = math.pi / max(math.acos(ratio), 1e-9)
    return int(min(max(2 * math.ceil(n / 2), lo), hi))


def choose_detail(body: Body, metres_per_pixel: float, tolerance_px: float = 0.2) -> Detail:
    """Tessellation from the on-screen size: silhouettes within ``tolerance_px`` of round.

    The sheet's camera fixes the scale for all its tiles, so a 5-pixel joint gets
    a few dozen triangles and a large head more; spheres get as many latitude
    bands as half their meridians (the same angular step both ways).
    """
    mpp = max(float(metres_per_pixel), 1e-12)
    limb = ring_count(body.radius / mpp, tolerance_px)
    joint = ring_count(body.joint_radius / mpp, tolerance_px)
    head = ring_count(body.head_radius / mpp, tolerance_px) if body.head >= 0 else joint
    return Detail(limb_sides=limb, joint_rows=max(joint // 2, 3), joint_cols=joint,
                  head_rows=max(head // 2, 3), head_cols=head)


def _cylinder(n: int):
    ang = np.arange(n) * (2 * np.pi / n)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)
    cv = np.concatenate([ring, ring + [0, 0, 1]], axis=0)
    cn = np.concatenate([ring, ring], axis=0)
    i = np.arange(n)
    j = (i + 1) % n
    cf = np.concatenate([np.stack([i, j, n + j], 1), np.stack([i, n + j, n + i], 1)], axis=0)
    return cv, cn, cf


def _sphere(rows: int, cols: int):
    th = np.linspace(0, np.pi, rows + 1)[1:-1]
    ph = np.arange(cols) * (2 * np.pi / cols)
    t, p = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    sv = np.concatenate([[[0, 0, 1.0]], ring, [[0, 0, -1.0]]], axis=0)
    top, bottom = 0, len(sv) - 1
    faces = []
    c = np.arange(cols)
    c1 = (c + 1) % cols
    faces.append(np.stack([np.full(cols, top), 1 + c, 1 + c1], 1))
    for r in range(rows - 2):  # a few latitude bands
        a, b = 1 + r * cols, 1 + (r + 1) * cols
        faces.append(np.stack([a + c, b + c, b + c1], 1))
        faces.append(np.stack([a + c, b + c1, a + c1], 1))
    last = 1 + (rows - 2) * cols
    faces.append(np.stack([last + c, np.full(cols, bottom), last + c1], 1))
    return sv, sv.copy(), np.concatenate(faces)


@lru_cache(maxsize=64)
def mesh_arrays(key: tuple):
    """``(vertices (V, 3) float32, normals (V, 3) float32, faces (N, 3) uint32)`` of a unit mesh.

    ``key``: ``("cylinder", sides)`` (open, radius 1, z from 0 to 1: joint spheres
    close it) or ``("sphere", rows, cols)`` (UV sphere, radius 1). Exact normals.
    """
    if key[0] == "cylinder":
        v, n, f = _cylinder(int(key[1]))
    elif key[0] == "sphere":
        v, n, f = _sphere(int(key[1]), int(key[2]))
    else:
        raise ValueError(f"unknown unit mesh {key!r}")
    out = (np.ascontiguousarray(v, np.float32), np.ascontiguousarray(n, np.float32),
           np.ascontiguousarray(f, np.uint32))
    for a in out:
        a.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def unit_mesh(key: tuple):
    """The :func:`mesh_arrays` of ``key`` as a ``trimesh.Trimesh`` (built once per key)."""
    import trimesh

    v, n, f = mesh_arrays(key)
    return trimesh.Trimesh(vertices=v.astype(np.float64), faces=f.astype(np.int64),
                           vertex_normals=n.astype(np.float64), process=False)


def unit_meshes():
    """``(cylinder, sphere)`` at :data:`FULL_DETAIL`: 10 sides and 8 × 12, built once."""
    return unit_mesh(FULL_DETAIL.limb_key), unit_mesh(FULL_DETAIL.joint_key)


def figure_trimesh(figure: Figure):
    """One concatenated ``trimesh.Trimesh`` of a figure (for export or inspection, not rendering)."""
    import trimesh

    meshes = []
    for key, rgb, transforms in figure.parts():
        unit = unit_mesh(key)
        for m in transforms:  # export only: a figure has a few dozen parts
            part = unit.copy()
            part.apply_transform(m)
            part.visual.face_colors = np.append(np.round(np.asarray(rgb) * 255), 255).astype(np.uint8)
            meshes.append(part)
    return trimesh.util.concatenate(meshes)
