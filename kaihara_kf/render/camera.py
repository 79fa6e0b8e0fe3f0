"""Automatic viewpoint and framing (the paper's future work), numpy only.

Viewpoint rule (``view="auto"``)
--------------------------------
Let *up* be +y, *f̄* the mean horizontal facing direction of the body (the
lateral vector left shoulder/hip − right shoulder/hip, crossed with up, averaged
over all frames), and *size* the skeleton's size.

1. **Main axis a.** If the root travels (the horizontal extent of its path
   along its principal axis is at least ``0.25 × size``), *a* is that principal
   axis, oriented from the start of the clip to its end. Otherwise the motion is
   in place, and *a* is the horizontal direction that shows the most joint
   motion relative to the body: the principal axis of the root-relative joint
   positions' variance over the clip (each point about its own mean), so the
   knees and hips of a squat or a knee bend move across the image and it is seen
   from the side. Where the joints hardly move horizontally (a jump in place, a
   static pose) or move about equally in every direction, *a* is the principal
   axis of the horizontal spread of every point over every frame instead (a
   cartwheel's plane, a T-pose's arms).
2. **Look across it.** The camera looks horizontally along ±n, n = up × a, so
   the main direction of travel or spread runs across the image.
3. **Which side.** Of the two, take the one that sees the body's front more
   (camera direction · f̄ > 0) when that preference is clear (|n · f̄| ≥ 0.25);
   otherwise (e.g. a walk, where the body faces along a) the one that makes the
   travel run left to right, the way a sheet is read, or, for a motion in place,
   the one in which the body faces right.
4. **Slightly from above**: elevation = the scene's ``camera.elevation``
   (14° by default), so the feet and the floor shadow read.

``front`` puts the camera in front of the mean facing direction, ``side`` on
the body's right so it faces screen-right, ``top`` looks straight down with the
front up, and ``AZ,EL`` is absolute (degrees; azimuth about +y, 0 = camera on
+z looking toward −z, 90 = camera on +x).

Framing
-------
The camera is orthographic, so every tile of a sheet shares one scale. Each tile
is centred horizontally on its pose; vertically all tiles share one placement of
the floor, so a jump's flight phase shows as height above the shared ground
line. The scale is the smallest at which every tile's figure (joint spheres,
head, floor shadow) fits with the scene's margin on every side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..options import parse_view  # the one view grammar; the service checks views with it too

__all__ = ["View", "Camera", "parse_view", "facing_directions", "choose_view", "frame_tiles"]

UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class View:
    """A viewing direction: camera at azimuth/elevation (degrees) around the target."""

    mode: str
    azimuth: float
    elevation: float
    reason: str = ""

    @cached_property
    def back(self) -> np.ndarray:
        """Unit vector from the target toward the camera."""
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        return np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])

    @cached_property
    def right(self) -> np.ndarray:
        az = math.radians(self.azimuth)
        return np.array([math.cos(az), 0.0, -math.sin(az)])

    @cached_property
    def up(self) -> np.ndarray:
        return np.cross(self.back, self.right)

    def to_dict(self) -> dict:
        return {"mode": self.mode, "azimuth_deg": round(self.azimuth, 4),
                "elevation_deg": round(self.elevation, 4), "reason": self.reason}


def _azimuth_of(direction) -> float:
    return math.degrees(math.atan2(float(direction[0]), float(direction[2])))


def facing_directions(positions: np.ndarray, landmarks=None, sides=None) -> np.ndarray:
    """``(F, 3)`` unit horizontal facing per frame (zeros where undefined).

    Lateral = (lclavicle − rclavicle) + (lhipjoint − rhipjoint) when the landmarks
    exist, else the mean of left points − mean of right points; facing = lateral × up.
    """
    pos = np.asarray(positions, dtype=np.float64)
    lm = dict(landmarks or {})
    lat = np.zeros(pos.shape[::2])
    pairs = [("lclavicle", "rclavicle"), ("lhipjoint", "rhipjoint")]
    used = False
    for a, b in pairs:
        if a in lm and b in lm:
            lat = lat + pos[:, lm[a]] - pos[:, lm[b]]
            used = True
    if not used and sides is not None:
        sides = np.asarray(sides)
        if (sides == 1).any() and (sides == 2).any():
            lat = pos[:, sides == 1].mean(axis=1) - pos[:, sides == 2].mean(axis=1)
    face = np.cross(lat, UP)
    face[:, 1] = 0.0
    n = np.linalg.norm(face, axis=1, keepdims=True)
    return np.where(n > 1e-9, face / np.maximum(n, 1e-12), 0.0)


def _principal_axis(xz: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit principal axis (3,) of horizontal points ``(N, 2)`` and the points' extent along it."""
    c = xz - xz.mean(axis=0)
    cov = c.T @ c / max(len(c), 1)
    w, v = np.linalg.eigh(cov)
    ax = v[:, -1]
    # Deterministic sign before any orientation rule.
    if ax[0] < 0 or (ax[0] == 0 and ax[1] < 0):
        ax = -ax
    proj = c @ ax
    extent = float(proj.max() - proj.min()) if len(proj) else 0.0
    return np.array([ax[0], 0.0, ax[1]]), extent


def _motion_axis(pos: np.ndarray, root: int, size: float):
    """Horizontal axis (3,) of most root-relative joint motion and its extent (m), or None.

    None when the motion is small (std below 3 % of ``size``) or not clearly
    along one axis (eigenvalue ratio below 1.5): the spread rule is steadier then.
    """
    rel = pos[:, :, [0, 2]] - pos[:, root : root + 1, [0, 2]]  # (F, P, 2)
    resid = (rel - rel.mean(axis=0, keepdims=True)).reshape(-1, 2)
    cov = resid.T @ resid / max(len(resid), 1)
    w, v = np.linalg.eigh(cov)
    if w[-1] <= (0.03 * size) ** 2 or w[-1] < 1.5 * max(w[0], 1e-12):
        return None
    ax = v[:, -1]
    if ax[0] < 0 or (ax[0] == 0 and ax[1] < 0):
        ax = -ax
    proj = resid @ ax
    return np.array([ax[0], 0.0, ax[1]]), float(np.percentile(proj, 95) - np.percentile(proj, 5))


def choose_view(positions: np.ndarray, *, root: int = 0, landmarks=None, sides=None, size: float = 1.7,
                view="auto", elevation: float = 14.0) -> View:
    """Apply the viewpoint rule of the module docstring to a whole clip ``(F, P, 3)``."""
    mode, az, el = parse_view(view) if isinstance(view, str) else ("fixed", *view)
    if mode == "fixed":
        return View("fixed", float(az), float(el), "given azimuth and elevation")
    pos = np.asarray(positions, dtype=np.float64)
    face = facing_directions(pos, landmarks, sides)
    fbar = face.mean(axis=0)
    fnorm = float(np.linalg.norm(fbar))
    fdir = fbar / fnorm if fnorm > 1e-6 else np.array([0.0, 0.0, 1.0])
    if mode == "front":
        return View("front", _azimuth_of(fdir), elevation, "camera in front of the mean facing direction")
    if mode == "side":
        right_of_body = np.cross(fdir, UP)
        return View("side", _azimuth_of(right_of_body), elevation, "camera on the body's right")
    if mode == "top":
        # Looking straight down with the body's front toward the top of the image.
        return View("top", _azimuth_of(-fdir), 90.0, "looking straight down, front toward the top")

    root_xz = pos[:, root][:, [0, 2]]
    axis, travel_extent = _principal_axis(root_xz)
    if travel_extent >= 0.25 * size:
        disp = pos[-1, root] - pos[0, root]
        disp[1] = 0.0
        if float(disp @ axis) < 0:
            axis = -axis
        why = f"across the direction of travel ({travel_extent:.2f} m)"
        travels = True
    else:
        motion = _motion_axis(pos, root, size)
        if motion is not None:
            axis, amount = motion
            why = f"across the largest joint motion relative to the body ({amount:.2f} m, in place)"
        else:
            axis, spread = _principal_axis(pos[:, :, [0, 2]].reshape(-1, 2))
            why = f"across the largest horizontal spread ({spread:.2f} m, in place)"
        travels = False
    n = np.cross(UP, axis)
    n /= max(float(np.linalg.norm(n)), 1e-12)
    pref = float(n @ fbar)
    if abs(pref) >= 0.25:
        cam = n if pref > 0 else -n
        why += ", from the side the body faces"
    elif travels:
        # Travel left to right: screen-right of a camera at c is up × c.
        cam = n if float(np.cross(UP, n) @ axis) > 0 else -n
        why += ", travel running left to right"
    else:
        # In place and seen from the side: the body faces screen-right.
        cam = n if float(np.cross(UP, n) @ fdir) >= 0 else -n
        why += ", body facing right"
    return View("auto", _azimuth_of(cam), elevation, why)


@dataclass(frozen=True, eq=False)
class Camera:
    """An orthographic camera per tile, all tiles one scale.

    Attributes
    ----------
    view : View
    targets : (T, 3) float64
        World point at the centre of each tile.
    half_width, half_height : float
        Half the tile's extent in metres (orthographic ``xmag``/``ymag``).
    width, height : int
        Tile size in pixels.
    distance : float
        Camera distance from the target (metres); the near/far planes enclose it.
    """

    view: View
    targets: np.ndarray
    half_width: float
    half_height: float
    width: int
    height: int
    distance: float

    @property
    def metres_per_pixel(self) -> float:
        return 2.0 * self.half_height / self.height

    def pose(self, tile: int = 0) -> np.ndarray:
        """``(4, 4)`` camera-to-world matrix (OpenGL: the camera looks down its −z)."""
        m = np.eye(4)
        m[:3, 0] = self.view.right
        m[:3, 1] = self.view.up
        m[:3, 2] = self.view.back
        m[:3, 3] = self.targets[tile] + self.view.back * self.distance
        return m

    def project(self, points, tile: int = 0) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` (x right, y down, origin top-left) of world points."""
        d = np.asarray(points, dtype=np.float64) - self.targets[tile]
        x = (d @ self.view.right) / self.half_width
        y = (d @ self.view.up) / self.half_height
        return np.stack([(x + 1) * 0.5 * self.width, (1 - y) * 0.5 * self.height], axis=-1)

    def depth(self, points, tile: int = 0) -> np.ndarray:
        """Distance in front of the camera (larger = farther)."""
        d = np.asarray(points, dtype=np.float64) - self.targets[tile]
        return self.distance - d @ self.view.back

    def to_dict(self) -> dict:
        return {**self.view.to_dict(), "projection": "orthographic",
                "metres_per_pixel": round(self.metres_per_pixel, 6),
                "tile_px": [self.width, self.height]}


def frame_tiles(view: View, extents, anchors, width: int, height: int, margin: float = 0.07,
                fit_aspect: bool = False, max_aspect: float = 8.0) -> Camera:
    """Frame each tile's content with one shared scale.

    ``extents``: per tile ``(centres (N, 3), radii (N,))`` of spheres that must be
    inside; ``anchors`` ``(T, 3)``: a floor point under each pose (shared vertical
    placement). ``fit_aspect`` (overlay) widens the tile to the content instead of
    keeping ``width``; the result has at most ``max_aspect``.
    """
    right, up = view.right, view.up
    anchors = np.asarray(anchors, dtype=np.float64)
    T = len(anchors)
    lo_u, hi_u, lo_v, hi_v = np.zeros(T), np.zeros(T), np.zeros(T), np.zeros(T)
    reach = 0.0
    for t, (c, r) in enumerate(extents):  # per tile, a handful
        d = np.asarray(c, dtype=np.float64) - anchors[t]
        r = np.asarray(r, dtype=np.float64)
        u, v = d @ right, d @ up
        lo_u[t], hi_u[t] = float((u - r).min()), float((u + r).max())
        lo_v[t], hi_v[t] = float((v - r).min()), float((v + r).max())
        reach = max(reach, float(np.abs(d @ view.back).max() + r.max()))
    centre_u = (lo_u + hi_u) / 2
    half_u = float(((hi_u - lo_u) / 2).max())
    v0, v1 = float(lo_v.min()), float(hi_v.max())
    half_v = (v1 - v0) / 2
    targets = anchors + centre_u[:, None] * right[None] + ((v0 + v1) / 2) * up[None]
    usable = max(1.0 - 2.0 * margin, 0.05)
    if fit_aspect:
        # The margin is a fraction of the height on all four sides, so a wide image
        # gets the same clear border left and right as above and below.
        pad = half_v / usable - half_v
        aspect = min(max((half_u + pad) / max(half_v + pad, 1e-9), 0.5), max_aspect)
        width = int(round(height * aspect))
        half_h = max(half_v + pad, (half_u + pad) / aspect, 1e-6)
    else:
        aspect = width / height
        half_h = max(half_v, half_u / aspect, 1e-6) / usable
    aspect = width / height
    return Camera(view=view, targets=targets, half_width=half_h * aspect, half_height=half_h,
                  width=int(width), height=int(height), distance=max(reach * 2.0 + 1.0, 2.0))
