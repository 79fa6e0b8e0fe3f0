"""Small BVH files written for tests: a 25-joint humanoid in Kinect v2's joint layout.

Nothing here is copied from a public file: the bones are round numbers (centimetres by
default), the motion a few sine waves (a walk in place: hips, knees and arms swing).
Knobs reproduce what exporters in the wild write: the first node as ``JOINT``, vendor
lines after each ``OFFSET`` (Kinect v2's ``ROT x y z w``), another length unit, a body
that never stands upright, a T-pose lead-in.
"""

from __future__ import annotations

import math

import numpy as np

# name, parent, offset (cm). SpineBase is the root; End Sites are added after the leaves.
JOINTS = (
    ("SpineBase", None, (0.0, 95.0, 0.0)),
    ("SpineMid", "SpineBase", (0.0, 26.0, 0.0)),
    ("SpineShoulder", "SpineMid", (0.0, 24.0, 0.0)),
    ("Neck", "SpineShoulder", (0.0, 6.0, 0.0)),
    ("Head", "Neck", (0.0, 12.0, 0.0)),
    ("ShoulderLeft", "SpineShoulder", (17.0, -4.0, 0.0)),
    ("ElbowLeft", "ShoulderLeft", (27.0, 0.0, 0.0)),
    ("WristLeft", "ElbowLeft", (25.0, 0.0, 0.0)),
    ("HandLeft", "WristLeft", (8.0, 0.0, 0.0)),
    ("ShoulderRight", "SpineShoulder", (-17.0, -4.0, 0.0)),
    ("ElbowRight", "ShoulderRight", (-27.0, 0.0, 0.0)),
    ("WristRight", "ElbowRight", (-25.0, 0.0, 0.0)),
    ("HandRight", "WristRight", (-8.0, 0.0, 0.0)),
    ("HipLeft", "SpineBase", (9.0, -6.0, 0.0)),
    ("KneeLeft", "HipLeft", (0.0, -42.0, 0.0)),
    ("AnkleLeft", "KneeLeft", (0.0, -40.0, 0.0)),
    ("FootLeft", "AnkleLeft", (0.0, -6.0, 12.0)),
    ("HipRight", "SpineBase", (-9.0, -6.0, 0.0)),
    ("KneeRight", "HipRight", (0.0, -42.0, 0.0)),
    ("AnkleRight", "KneeRight", (0.0, -40.0, 0.0)),
    ("FootRight", "AnkleRight", (0.0, -6.0, 12.0)),
)
END_SITES = {"Head": (0.0, 10.0, 0.0), "HandLeft": (7.0, 0.0, 0.0), "HandRight": (-7.0, 0.0, 0.0),
             "FootLeft": (0.0, 0.0, 7.0), "FootRight": (0.0, 0.0, 7.0)}
NAMES = tuple(j[0] for j in JOINTS)
#: Columns: root tx ty tz rz rx ry, then rz rx ry for every other joint.
N_CHANNELS = 6 + 3 * (len(JOINTS) - 1)


def walk_values(frames: int = 120, fps: float = 30.0, *, scale: float = 1.0, seed: int = 0) -> np.ndarray:
    """(frames, N_CHANNELS) a walk in place in degrees (and ``scale`` × cm for the root)."""
    t = np.arange(frames) / fps
    phase = 2 * math.pi * 1.0 * t  # one stride a second
    v = np.zeros((frames, N_CHANNELS))
    v[:, 1] = 95.0 * scale + 2.0 * scale * np.cos(2 * phase)  # ty: bob
    v[:, 2] = 40.0 * scale * t  # tz: forwards
    col = {name: 6 + 3 * (i - 1) for i, name in enumerate(NAMES) if i}
    swing = 25.0 * np.sin(phase)
    v[:, col["HipLeft"] + 1] = -swing  # X rotation: legs swing forwards/backwards
    v[:, col["HipRight"] + 1] = swing
    v[:, col["KneeLeft"] + 1] = 30.0 * np.clip(np.sin(phase + 1.2), 0, None)
    v[:, col["KneeRight"] + 1] = 30.0 * np.clip(np.sin(phase + 1.2 + math.pi), 0, None)
    v[:, col["ShoulderLeft"]] = -70.0  # Z rotation: arms down from the T-pose
    v[:, col["ShoulderRight"]] = 70.0
    v[:, col["ShoulderLeft"] + 2] = 20.0 * np.sin(phase)  # Y rotation: arm swing
    v[:, col["ShoulderRight"] + 2] = 20.0 * np.sin(phase)
    v[:, col["ElbowLeft"] + 2] = -15.0 - 10.0 * np.sin(phase)
    v[:, col["ElbowRight"] + 2] = 15.0 - 10.0 * np.sin(phase)
    rng = np.random.default_rng(seed)
    v[:, 6:] += rng.normal(0.0, 0.3, size=(frames, N_CHANNELS - 6))  # sensor noise
    return v


def humanoid_bvh(values: np.ndarray | None = None, *, first: str = "ROOT", prefix: str = "",
                 after_offset=None, scale: float = 1.0, fps: float = 30.0, along_bones: bool = False) -> bytes:
    """The BVH text of the humanoid with ``values`` (default :func:`walk_values`).

    first : the keyword of the first node ('ROOT', or 'JOINT' as Mixamo's T-pose exports).
    prefix : prepended to every joint name (Mixamo writes ``Beta:Hips``).
    after_offset : callable ``(name) -> line or None``, a line written after each OFFSET
        (Kinect v2's ``ROT x y z w``); End Sites get it too, named ``<joint>_end``.
    scale : file units per centimetre (10 for millimetres).
    along_bones : every OFFSET (but the root's) written along +y, the bone's own axis, its
        length kept: the orientation is left to vendor lines, as a Kinect v2 exporter
        writing joint orientations may do. Read as BVH, no pose stands upright.
    """
    values = walk_values(scale=scale) if values is None else values
    children: dict = {}
    for name, parent, _ in JOINTS:
        children.setdefault(parent, []).append(name)
    offsets = {name: off for name, _, off in JOINTS}
    ends = dict(END_SITES)
    if along_bones:
        offsets = {name: (0.0, math.hypot(*off), 0.0) if parent else off for name, parent, off in JOINTS}
        ends = {name: (0.0, math.hypot(*off), 0.0) for name, off in END_SITES.items()}
    out = ["HIERARCHY"]

    def num(x):
        return f"{x * scale:.4f}"

    def extra(name, depth):
        line = after_offset(name) if after_offset else None
        if line:
            out.append("\t" * depth + line)

    def emit(name, depth):
        tab = "\t" * depth
        out.append(f"{tab}{first if depth == 0 else 'JOINT'} {prefix}{name}")
        out.append(tab + "{")
        out.append(f"{tab}\tOFFSET {' '.join(num(x) for x in offsets[name])}")
        extra(name, depth + 1)
        chans = "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if depth == 0 \
            else "3 Zrotation Xrotation Yrotation"
        out.append(f"{tab}\tCHANNELS {chans}")
        for child in children.get(name, ()):
            emit(child, depth + 1)
        if name in ends:
            out.append(f"{tab}\tEnd Site")
            out.append(f"{tab}\t{{")
            out.append(f"{tab}\t\tOFFSET {' '.join(num(x) for x in ends[name])}")
            extra(f"{name}_end", depth + 2)
            out.append(f"{tab}\t}}")
        out.append(tab + "}")

    emit("SpineBase", 0)
    out += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {1.0 / fps:.6f}"]
    out += [" ".join(f"{x:.4f}" for x in row) for row in values]
    return ("\n".join(out) + "\n").encode()


def rot_line(seed: int = 1):
    """``after_offset`` writing ``ROT x y z w`` with a different unit quaternion per joint."""
    rng = np.random.default_rng(seed)

    def line(name):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        return "ROT " + " ".join(f"{x:.6f}" for x in q)
    return line
