#!/usr/bin/env python3
"""Generate kaihara_kf's built-in sample: our own skeleton and three motions.

    .venv/bin/python tools/make_sample.py [OUTDIR]      (default: assets/)

Writes ``sample.asf`` (a CMU-layout skeleton with our own proportions, ~1.70 m)
and ``sample_01.amc`` (walk), ``sample_02.amc`` (jump), ``sample_03.amc`` (bend
down, both hands on the floor). Nothing here comes from the CMU database: bone
names, hierarchy and dof layout follow CMU so the sample exercises the same
code paths, but every length, direction and angle is made up here.

How the motions are made: the root path, foot/hand contact points and trunk
angles are smooth curves (smoothstep / minimum-jerk / sinusoid / Hermite
blends); legs (and, for the floor clip, arms) are posed with closed-form
two-bone IK so that planted feet and hands really stay planted; every rotation
is turned into the bone's own dof values (``C^T L C`` in the ``axis`` frame).
The output is deterministic (numpy only, no randomness, no iterative solvers).

Run it after changing anything here and commit the regenerated assets/:
tests/test_assets.py checks that the committed files match this script byte for
byte, and that the contacts are physically right.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

FPS = 120.0
UNIT = 0.45  # ASF ":units length", as CMU: metres = value / UNIT * 0.0254
M_PER_UNIT = 0.0254 / UNIT
SOLE = 0.025  # height of the foot/hand end points (joint centres) above the floor when in contact, m
G = 9.81

# ---------------------------------------------------------------------------------------------
# rotations (angles in degrees, arrays broadcast over frames)


def _rot(axis: int, deg) -> np.ndarray:
    a = np.radians(np.asarray(deg, dtype=float))
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rx(d):
    return _rot(0, d)


def ry(d):
    return _rot(1, d)


def rz(d):
    return _rot(2, d)


def rot_about(axis, deg) -> np.ndarray:
    """Rodrigues rotation about unit ``axis`` (..., 3) by ``deg`` (...)."""
    k = np.asarray(axis, dtype=float)
    a = np.radians(np.asarray(deg, dtype=float))
    k, a = np.broadcast_arrays(k, a[..., None])
    a = a[..., 0]
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack([np.stack([zero, -kz, ky], -1), np.stack([kz, zero, -kx], -1), np.stack([-ky, kx, zero], -1)], -2)
    s, c = np.sin(a)[..., None, None], np.cos(a)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def euler_xyz(a, b, c) -> np.ndarray:
    """ASF ``axis a b c XYZ``: Rz(c) @ Ry(b) @ Rx(a)."""
    return rz(c) @ ry(b) @ rx(a)


def decompose_zyx(m: np.ndarray):
    """(rx, ry, rz) in degrees with m = Rz(rz) @ Ry(ry) @ Rx(rx)."""
    b = -np.arcsin(np.clip(m[..., 2, 0], -1.0, 1.0))
    a = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    c = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    return np.degrees(a), np.degrees(b), np.degrees(c)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def T(m):
    return np.swapaxes(m, -1, -2)


def mv(m, v):
    return np.einsum("...ij,...j->...i", m, v)


# ---------------------------------------------------------------------------------------------
# curves


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def minjerk(x):
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x * x)


def ramp(t, t0, t1):
    """0 before t0, 1 after t1, smoothstep between."""
    return smoothstep((t - t0) / (t1 - t0))


def hermite(s, p0, p1, m0, m1):
    """Cubic Hermite on s in [0, 1]; m0, m1 are end tangents per unit s."""
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1


def keys(t, knots):
    """Piecewise-smoothstep curve through ``[(time, value), ...]``, flat outside."""
    t = np.asarray(t, dtype=float)
    out = np.full(t.shape, float(knots[0][1]))
    for (t0, v0), (t1, v1) in zip(knots[:-1], knots[1:]):
        out = out + (v1 - v0) * ramp(t, t0, t1)
    return out


# ---------------------------------------------------------------------------------------------
# the skeleton: CMU names, hierarchy and dof layout; our own proportions (metres, degrees)

_SPLAY = 8.0  # legs splay outwards in the rest pose, like CMU's (which uses 20)


def _lz(v, deg):
    return mv(rz(deg), np.asarray(v, dtype=float))


# name: (direction, length m, axis (a, b, c) XYZ, dofs, limits); left side and spine only,
# right side is the mirror image (x -> -x, axis b, c -> -b, -c, limits mirrored). Limits are
# ours (they hold every value the motions below use), not CMU's: our axes differ from theirs.
_LEFT_AND_SPINE = {
    "lhipjoint": (unit([0.6, -0.76, 0.25]), 0.135, (0, 0, 0), (), ()),
    "lfemur": (_lz([0, -1, 0], _SPLAY), 0.41, (0, 0, _SPLAY), ("rx", "ry", "rz"), ((-160, 30), (-70, 70), (-60, 70))),
    "ltibia": (_lz([0, -1, 0], _SPLAY), 0.41, (0, 0, _SPLAY), ("rx",), ((-10, 170),)),
    "lfoot": (_lz(unit([0, -0.45, 0.89]), _SPLAY), 0.14, (-90, 0, _SPLAY), ("rx", "rz"), ((-60, 90), (-70, 20))),
    "ltoes": (_lz([0, 0, 1], _SPLAY), 0.06, (-90, 0, _SPLAY), ("rx",), ((-90, 20),)),
    "lowerback": (unit([0, 1, -0.04]), 0.11, (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    "upperback": (unit([0, 1, 0.02]), 0.125, (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    "thorax": (unit([0, 1, 0.03]), 0.125, (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    "lowerneck": (unit([0, 1, 0.12]), 0.09, (0, 0, 0), ("rx", "ry", "rz"), ((-30, 45), (-30, 30), (-30, 30))),
    "upperneck": (unit([0, 1, -0.05]), 0.09, (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    "head": (unit([0, 1, -0.02]), 0.11, (0, 0, 0), ("rx", "ry", "rz"), ((-20, 45), (-30, 30), (-30, 30))),
    "lclavicle": (unit([0.96, 0.2, -0.08]), 0.17, (0, 0, 0), ("ry", "rz"), ((-20, 20), (0, 20))),
    "lhumerus": (np.array([1.0, 0, 0]), 0.31, (0, 0, -90), ("rx", "ry", "rz"), ((-90, 180), (-90, 90), (-120, 120))),
    "lradius": (np.array([1.0, 0, 0]), 0.175, (0, 0, -90), ("rx",), ((-10, 170),)),
    "lwrist": (np.array([1.0, 0, 0]), 0.075, (0, 0, -90), ("ry",), ((-90, 90),)),
    "lhand": (np.array([1.0, 0, 0]), 0.05, (0, 0, -90), ("rx", "rz"), ((-90, 90), (-45, 45))),
    "lfingers": (np.array([1.0, 0, 0]), 0.045, (0, 0, -90), ("rx",), ((0, 90),)),
    "lthumb": (unit([1, 0, 1]), 0.045, (0, 0, -90), ("rx", "rz"), ((-45, 45), (-45, 45))),
}

# CMU ASF bone order (ids 1..30)
BONE_ORDER = (
    "lhipjoint lfemur ltibia lfoot ltoes rhipjoint rfemur rtibia rfoot rtoes "
    "lowerback upperback thorax lowerneck upperneck head "
    "lclavicle lhumerus lradius lwrist lhand lfingers lthumb "
    "rclavicle rhumerus rradius rwrist rhand rfingers rthumb"
).split()

HIERARCHY = (
    ("root", ("lhipjoint", "rhipjoint", "lowerback")),
    ("lhipjoint", ("lfemur",)),
    ("lfemur", ("ltibia",)),
    ("ltibia", ("lfoot",)),
    ("lfoot", ("ltoes",)),
    ("rhipjoint", ("rfemur",)),
    ("rfemur", ("rtibia",)),
    ("rtibia", ("rfoot",)),
    ("rfoot", ("rtoes",)),
    ("lowerback", ("upperback",)),
    ("upperback", ("thorax",)),
    ("thorax", ("lowerneck", "lclavicle", "rclavicle")),
    ("lowerneck", ("upperneck",)),
    ("upperneck", ("head",)),
    ("lclavicle", ("lhumerus",)),
    ("lhumerus", ("lradius",)),
    ("lradius", ("lwrist",)),
    ("lwrist", ("lhand", "lthumb")),
    ("lhand", ("lfingers",)),
    ("rclavicle", ("rhumerus",)),
    ("rhumerus", ("rradius",)),
    ("rradius", ("rwrist",)),
    ("rwrist", ("rhand", "rthumb")),
    ("rhand", ("rfingers",)),
)

# CMU AMC line order (root first, no-dof bones absent)
AMC_ORDER = (
    "root lowerback upperback thorax lowerneck upperneck head "
    "rclavicle rhumerus rradius rwrist rhand rfingers rthumb "
    "lclavicle lhumerus lradius lwrist lhand lfingers lthumb "
    "rfemur rtibia rfoot rtoes lfemur ltibia lfoot ltoes"
).split()


def _mirror(name, spec):
    d, length, (a, b, c), dofs, limits = spec
    mirrored = []
    for dof, (lo, hi) in zip(dofs, limits):
        mirrored.append((lo, hi) if dof == "rx" else (-hi, -lo))
    return "r" + name[1:], (d * np.array([-1.0, 1, 1]), length, (a, -b, -c), dofs, tuple(mirrored))


def _bones():
    bones = {}
    for name, spec in _LEFT_AND_SPINE.items():
        bones[name] = spec
        if name.startswith("l") and name not in ("lowerback", "lowerneck"):
            rname, rspec = _mirror(name, spec)
            bones[rname] = rspec
    return bones


BONES = _bones()
PARENT = {child: parent for parent, children in HIERARCHY for child in children}
TOPO = ["root", *PARENT]  # hierarchy lines list parents before children
DOFS = {name: spec[3] for name, spec in BONES.items()}
DOFS["root"] = ("tx", "ty", "tz", "rx", "ry", "rz")
AXIS = {name: euler_xyz(*spec[2]) for name, spec in BONES.items()}
VEC = {name: spec[0] * spec[1] for name, spec in BONES.items()}  # bone vector, metres, rest frame
HINGE = {name: AXIS[name][:, 0] for name in BONES}  # rest-frame axis of each bone's rx dof


# ---------------------------------------------------------------------------------------------
# forward kinematics (CMU semantics), the generator's own: R_b = R_parent C M C^T


def local_rotation(name: str, values: np.ndarray) -> np.ndarray:
    """Rotation in the parent's frame from a bone's (F, k) dof values (degrees)."""
    F = values.shape[0]
    m = np.broadcast_to(np.eye(3), (F, 3, 3))
    for dof, col in zip(DOFS[name], values.T):
        r = {"rx": rx, "ry": ry, "rz": rz}[dof](col)
        m = r @ m  # the first listed dof is applied first
    c = AXIS[name]
    return c @ m @ c.T


def fk(motion: dict) -> tuple[dict, dict]:
    """World positions (F, 3) m of root and every bone's end, and world rotations."""
    root = motion["root"]
    pos = {"root": root[:, :3] * M_PER_UNIT}
    rot = {"root": rz(root[:, 5]) @ ry(root[:, 4]) @ rx(root[:, 3])}
    F = root.shape[0]
    for name in TOPO[1:]:
        vals = motion.get(name, np.zeros((F, 0)))
        rot[name] = rot[PARENT[name]] @ local_rotation(name, vals)
        pos[name] = pos[PARENT[name]] + mv(rot[name], VEC[name])
    return pos, rot


def dofs_from_local(name: str, L: np.ndarray) -> np.ndarray:
    """The bone's dof values (F, k) that best realise local rotation ``L`` (exact for 3 dofs)."""
    c = AXIS[name]
    a, b, g = decompose_zyx(c.T @ L @ c)
    table = {"rx": a, "ry": b, "rz": g}
    return np.stack([table[d] for d in DOFS[name]], axis=-1)


# ---------------------------------------------------------------------------------------------
# closed-form two-bone IK


def two_bone(start, target, R_parent, upper, lower_bones, hinge_world, name_upper, reach=0.999):
    """Pose a hinge chain so its end reaches ``target``.

    ``upper`` is the 3-dof bone starting at ``start``; ``lower_bones`` are the
    bones after the hinge (the first carries the rx hinge, the rest are rigid in
    line). ``hinge_world`` (F, 3) is where the hinge axis should point. Returns
    (upper dofs (F, 3), hinge angle (F,), upper world rotation, (F,) out-of-reach mask).
    """
    l1 = np.linalg.norm(VEC[upper])
    d_up = VEC[upper] / l1
    lower = sum(VEC[b] for b in lower_bones)
    l2 = np.linalg.norm(lower)
    d_lo = lower / l2
    v = target - start
    D = np.linalg.norm(v, axis=-1)
    clamped = D > reach * (l1 + l2)
    D = np.minimum(D, reach * (l1 + l2))
    cosk = (D * D - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    k = np.degrees(np.arccos(np.clip(cosk, -1, 1)))
    h = HINGE[lower_bones[0]]
    v0 = d_up * l1 + mv(rot_about(h, k), d_lo * l2)
    a0 = unit(v0)
    b0 = np.broadcast_to(h, a0.shape)
    a1 = unit(v)
    hw = hinge_world - np.sum(hinge_world * a1, -1, keepdims=True) * a1
    b1 = unit(hw)
    F0 = np.stack([a0, b0, np.cross(a0, b0)], -1)
    F1 = np.stack([a1, b1, np.cross(a1, b1)], -1)
    Rg = F1 @ T(F0)
    L = T(R_parent) @ Rg
    return dofs_from_local(name_upper, L), k, Rg, clamped


def foot_target(side: str, pitch, yaw=0.0):
    """World rotation of a foot pointing straight ahead, toes up by ``pitch`` degrees."""
    s = 1.0 if side == "l" else -1.0
    return ry(yaw) @ rx(-np.asarray(pitch, dtype=float)) @ rz(-s * _SPLAY)


def foot_offsets(side: str, pitch):
    """Ball (foot end) and heel positions relative to the ankle, world, for a foot pitch."""
    R = foot_target(side, pitch)
    ball = mv(R, VEC[side + "foot"])
    flat_drop = -mv(foot_target(side, 0.0), VEC[side + "foot"])[1]
    heel = mv(rx(-np.asarray(pitch, dtype=float)), np.array([0.0, -flat_drop, -0.05]))
    return ball, heel


def ankle_from_pivot(side, pitch, ball_at=None, heel_at=None):
    ball, heel = foot_offsets(side, pitch)
    return ball_at - ball if ball_at is not None else heel_at - heel


def solve_leg(motion, side, ankle, pitch, toes):
    """IK one leg into ``motion``: ankle target (F, 3) m, foot pitch and toes angle (deg)."""
    pos, rot = fk(motion)
    R_root = rot["root"]
    hip = pos[side + "hipjoint"]
    Rf = foot_target(side, pitch)
    hinge = mv(Rf, HINGE[side + "foot"])
    fem, k, Rg, clamped = two_bone(hip, ankle, R_root, side + "femur", [side + "tibia"], hinge, side + "femur")
    motion[side + "femur"] = fem
    motion[side + "tibia"] = k[:, None]
    R_tib = Rg @ rot_about(HINGE[side + "tibia"], k)
    motion[side + "foot"] = dofs_from_local(side + "foot", T(R_tib) @ Rf)
    motion[side + "toes"] = np.asarray(toes, dtype=float)[:, None] * np.ones((len(k), 1))
    return int(clamped.sum())


def solve_arm(motion, side, wrist_target, hinge_world, hand_dir, weight):
    """IK one arm so the wrist end reaches ``wrist_target`` and the hand points along
    ``hand_dir``; blended with the arm's current dofs by ``weight`` (F,) in [0, 1]."""
    pos, rot = fk(motion)
    w = weight[:, None]
    hum, k, Rg, clamped = two_bone(
        pos[side + "clavicle"], wrist_target, rot[side + "clavicle"], side + "humerus",
        [side + "radius", side + "wrist"], hinge_world, side + "humerus",
    )
    R_rad = Rg @ rot_about(HINGE[side + "radius"], k)
    n = mv(R_rad, HINGE[side + "hand"])
    u = unit(mv(R_rad, VEC[side + "hand"]))
    dd = unit(hand_dir - np.sum(hand_dir * n, -1, keepdims=True) * n)
    ang = np.degrees(np.arctan2(np.sum(n * np.cross(u, dd), -1), np.sum(u * dd, -1)))
    old = {b: motion[side + b].copy() for b in ("humerus", "radius", "wrist", "hand")}
    motion[side + "humerus"] = (1 - w) * old["humerus"] + w * hum
    motion[side + "radius"] = (1 - w) * old["radius"] + w * k[:, None]
    motion[side + "wrist"] = (1 - w) * old["wrist"]  # no forearm twist while the hand is planted
    hand = old["hand"].copy()
    hand[:, 0] = (1 - weight) * hand[:, 0] + weight * ang
    hand[:, 1] = (1 - weight) * hand[:, 1]
    motion[side + "hand"] = hand
    return int(np.sum(clamped & (weight > 0.999)))  # only planted frames must reach


# ---------------------------------------------------------------------------------------------
# shared pose pieces


def blank(F: int) -> dict:
    return {name: np.zeros((F, len(DOFS[name]))) for name in ("root",) + tuple(AMC_ORDER[1:])}


def set_root(motion, pos_m, rot_deg):
    """Root translation (F, 3) metres and rotation (F, 3) degrees (rx, ry, rz)."""
    motion["root"] = np.concatenate([pos_m / M_PER_UNIT, rot_deg], axis=1)


def arm_swing(motion, side, flex, elbow, abduct=6.0, clav_y=0.0, clav_z=5.0, twist=20.0):
    """Arms from the T rest pose down by the side, then swung forward by ``flex`` degrees
    (about the body's lateral axis), elbow bent by ``elbow``; ``twist`` turns the upper arm
    inwards so the forearm bends towards the body, not out to the side."""
    s = 1.0 if side == "l" else -1.0
    F = len(flex)
    L = rx(-np.asarray(flex, dtype=float)) @ rz(-s * (90.0 - np.asarray(abduct, dtype=float))) @ rx(twist)
    motion[side + "humerus"] = dofs_from_local(side + "humerus", L)
    motion[side + "radius"] = np.asarray(elbow, dtype=float)[:, None] * np.ones((F, 1))
    motion[side + "wrist"] = np.full((F, 1), -10.0)
    motion[side + "hand"] = np.stack([np.full(F, 8.0), np.zeros(F)], -1)
    motion[side + "fingers"] = np.full((F, 1), 12.0)
    motion[side + "thumb"] = np.stack([np.full(F, 10.0), np.full(F, s * 15.0)], -1)
    motion[side + "clavicle"] = np.stack(
        [s * np.broadcast_to(np.asarray(clav_y, dtype=float), (F,)), s * np.broadcast_to(np.asarray(clav_z, dtype=float), (F,))], -1
    )


def spine(motion, flex, twist=0.0, bend=0.0, head_flex=None):
    """Distribute trunk flexion/twist/side bend over the three spine bones; the neck
    and head take ``head_flex`` (default: keep the gaze roughly level)."""
    F = len(flex)
    f = np.asarray(flex, dtype=float) * np.ones(F)
    tw = np.asarray(twist, dtype=float) * np.ones(F)
    bd = np.asarray(bend, dtype=float) * np.ones(F)
    for name, share in (("lowerback", 0.3), ("upperback", 0.35), ("thorax", 0.35)):
        motion[name] = np.stack([share * f, share * tw, share * bd], -1)
    hf = -0.5 * f if head_flex is None else np.asarray(head_flex, dtype=float) * np.ones(F)
    for name, share in (("lowerneck", 0.4), ("upperneck", 0.35), ("head", 0.25)):
        motion[name] = np.stack([share * hf, -share * 0.5 * tw, -share * bd], -1)


# ---------------------------------------------------------------------------------------------
# the three motions


def walk():
    """~3 s straight walk along +z: 1.1 s gait cycle, 1.30 m stride (1.18 m/s)."""
    F = 360
    t = np.arange(F) / FPS
    Tc, stride, duty = 1.1, 1.30, 0.62
    TOE_OFF = 48.0  # foot pitch at toe-off, degrees
    v = stride / Tc
    tL = 0.12  # first left heel strike
    m = blank(F)
    ph = 2 * np.pi * (t - tL) / Tc
    root = np.stack(
        [
            0.022 * np.sin(ph - 2 * np.pi * 0.05),  # sway over the stance foot
            0.957 - 0.020 * np.cos(2 * ph - 4 * np.pi * 0.06),  # lowest just after heel strike
            -1.6 + v * t,
        ],
        -1,
    )
    rot = np.stack(
        [
            4.0 + 1.0 * np.cos(2 * ph),  # slight forward pelvic tilt
            -5.0 * np.cos(ph),  # pelvis yaws with the swing leg
            3.0 * np.sin(ph - 2 * np.pi * 0.05),  # drops on the swing side
        ],
        -1,
    )
    set_root(m, root, rot)
    spine(m, flex=-1.0 + 1.0 * np.cos(2 * ph), twist=10.0 * np.cos(ph), bend=-3.0 * np.sin(ph), head_flex=-2.0)
    for side, lag in (("l", 0.0), ("r", 0.5)):
        leg_fwd = np.cos(ph - 2 * np.pi * lag)  # +1 at this side's heel strike
        # the arm swings opposite its leg, and bends more on the way forward
        arm_swing(m, side, 3.0 - 16.0 * leg_fwd, elbow=16.0 + 12.0 * (1 - leg_fwd) / 2)
    clamped = 0
    for side, lag in (("l", 0.0), ("r", 0.5)):
        x0 = 0.095 if side == "l" else -0.095
        hs = tL + lag * Tc + Tc * np.arange(-2, 5)  # heel-strike times
        heel_z = -1.6 + v * hs + 0.28  # heel lands ahead of the pelvis
        ankle = np.zeros((F, 3))
        pitch = np.zeros(F)
        for j, ths in enumerate(hs[:-1]):
            tto = ths + duty * Tc
            tnext = hs[j + 1]
            # stance: heel rocker (toes come down), flat, then heel rises about the ball
            sel = (t >= ths) & (t < tto)
            u = (t[sel] - ths) / (duty * Tc)
            p = 18.0 * (1 - smoothstep(u / 0.14)) - TOE_OFF * smoothstep((u - 0.5) / 0.5) ** 1.5
            heel = np.array([x0, SOLE, heel_z[j]])
            ball_flat, heel_flat = foot_offsets(side, 0.0)
            ball = heel - heel_flat + ball_flat
            a_heel = ankle_from_pivot(side, p, heel_at=heel)
            a_ball = ankle_from_pivot(side, p, ball_at=ball)
            ankle[sel] = np.where((p >= 0)[:, None], a_heel, a_ball)
            pitch[sel] = p
            # swing: from toe-off to the next heel strike
            sel = (t >= tto) & (t < tnext)
            w = (t[sel] - tto) / (tnext - tto)
            a0 = ankle_from_pivot(side, -TOE_OFF, ball_at=ball)
            heel1 = np.array([x0, SOLE, heel_z[j + 1]])
            a1 = ankle_from_pivot(side, 18.0, heel_at=heel1)
            s = minjerk(w)
            pos = a0 + (a1 - a0) * s[:, None]
            # early swing: the knee folds and lifts the foot behind; late swing: clear the toes
            pos[:, 1] += 0.10 * np.sin(np.pi * np.clip(w / 0.75, 0, 1)) ** 2 + 0.02 * np.sin(np.pi * w) ** 2
            ankle[sel] = pos
            pitch[sel] = -TOE_OFF + (18.0 + TOE_OFF) * smoothstep(w) + 8.0 * np.sin(np.pi * w) ** 2
        clamped += solve_leg(m, side, ankle, pitch, np.minimum(pitch, 0.0))
    return m, clamped, "walk: two and a half gait cycles along +z"


def _hermite_path(t, segs):
    """Piecewise cubic Hermite through [(t0, p0, v0), (t1, p1, v1), ...] (velocities per s)."""
    out = np.full(t.shape, float(segs[0][1]))
    for (t0, p0, v0), (t1, p1, v1) in zip(segs[:-1], segs[1:]):
        sel = (t >= t0) & (t <= t1)
        tau = t1 - t0
        out[sel] = hermite((t[sel] - t0) / tau, p0, p1, v0 * tau, v1 * tau)
    out[t > segs[-1][0]] = segs[-1][1]
    return out


def jump():
    """~2.5 s: stand, crouch, swing the arms and jump forward ~0.55 m, land, recover."""
    F = 300
    t = np.arange(F) / FPS
    m = blank(F)
    y_stand = 1.0
    t_c0, t_c1, t_to = 0.35, 0.95, 1.20
    vy, vz = 2.35, 1.15
    y_to = 1.05
    y_land = 1.0
    # flight: y_to + vy s - g s^2 / 2 = y_land
    tf = (vy + np.sqrt(vy * vy + 2 * G * (y_to - y_land))) / G
    t_ld = t_to + tf
    vy_ld = vy - G * tf
    t_bot, t_end = t_ld + 0.28, t_ld + 0.76
    y_bot = y_land + vy_ld * 0.28 / 2  # constant deceleration to rest
    z_to = 0.10
    z_ld = z_to + vz * tf
    z_bot = z_ld + vz * 0.28 / 2
    y = _hermite_path(t, [(0, y_stand, 0), (t_c0, y_stand, 0), (t_c1, y_stand - 0.30, 0), (t_to, y_to, vy)])
    z = _hermite_path(t, [(0, 0, 0), (t_c0, 0, 0), (t_c1, -0.06, 0), (t_to, z_to, vz)])
    fl = (t > t_to) & (t < t_ld)
    s = t[fl] - t_to
    y[fl] = y_to + vy * s - 0.5 * G * s * s
    z[fl] = z_to + vz * s
    after = t >= t_ld
    y[after] = _hermite_path(t[after], [(t_ld, y_land, vy_ld), (t_bot, y_bot, 0), (t_end, y_stand, 0)])
    z[after] = _hermite_path(t[after], [(t_ld, z_ld, vz), (t_bot, z_bot, 0), (t_end, z_ld + 0.20, 0)])
    x = np.zeros(F)
    pel = keys(t, [(0.3, 3), (t_c1 - 0.1, 32), (t_to, 6), (t_ld - 0.05, 14), (t_bot, 30), (t_end, 3)])
    set_root(m, np.stack([x, y, z], -1), np.stack([pel, np.zeros(F), np.zeros(F)], -1))
    flex = keys(t, [(0.3, 0), (t_c1 - 0.05, 22), (t_to - 0.05, -6), (t_ld - 0.05, 12), (t_bot, 24), (t_end, 0)])
    spine(m, flex, head_flex=-0.6 * (pel + flex) + 6)
    arm = keys(t, [(0.3, 0), (t_c1 - 0.05, -42), (t_to + 0.02, 150), (t_ld, 55), (t_bot, 30), (t_end + 0.1, 0)])
    elbow = keys(t, [(0.3, 15), (t_c1, 30), (t_to, 10), (t_ld, 35), (t_end, 15)])
    for side in "lr":
        arm_swing(m, side, arm, elbow, abduct=keys(t, [(0.3, 9), (t_to, 14), (t_ld, 25), (t_end, 9)]))
    clamped = 0
    for side in "lr":
        x0 = 0.10 if side == "l" else -0.10
        ball0 = np.array([x0, SOLE, 0.10])
        ball1 = np.array([x0, SOLE, z_ld + 0.30])  # feet land ahead of the hips
        p_push = keys(t, [(t_c1 + 0.02, 0), (t_to, -42)])
        p_air = keys(t, [(t_to, -42), (t_to + 0.5 * tf, -15), (t_ld, -28)])
        p_land = keys(t, [(t_ld, -28), (t_ld + 0.10, 0)])
        pitch = np.where(t <= t_to, p_push, np.where(t < t_ld, p_air, p_land))
        a_to = ankle_from_pivot(side, -42.0, ball_at=ball0)
        a_ld = ankle_from_pivot(side, -28.0, ball_at=ball1)
        ankle = np.where((t <= t_to)[:, None], ankle_from_pivot(side, np.minimum(pitch, 0), ball_at=ball0),
                         ankle_from_pivot(side, np.minimum(pitch, 0), ball_at=ball1))
        # flight: the feet follow the root, tucked up in the middle
        root_to = np.array([x[0], y_to, z_to])
        root_ld = np.array([x[0], y_land, z_ld])
        rel0, rel1 = a_to - root_to, a_ld - root_ld
        sf = (t[fl] - t_to) / tf
        rel = rel0 + (rel1 - rel0) * smoothstep(sf)[:, None]
        rel += np.array([0, 0.20, 0.06]) * (np.sin(np.pi * sf) ** 2)[:, None]
        ankle[fl] = np.stack([x[fl], y[fl], z[fl]], -1) + rel
        clamped += solve_leg(m, side, ankle, pitch, np.minimum(pitch, 0))
    return m, clamped, f"jump: take-off {t_to:.2f} s, landing {t_ld:.2f} s"


def hands_down():
    """3 s: stand, bend down and put both hands flat on the floor in front of the feet,
    rock the hips a little with hands and feet planted, stand up again."""
    F = 360
    t = np.arange(F) / FPS
    m = blank(F)
    down0, down1, up0, up1 = 0.35, 1.35, 2.05, 2.85
    bend = ramp(t, down0, down1) * (1 - ramp(t, up0, up1))
    rock = np.sin(np.pi * np.clip((t - down1) / (up0 - down1), 0, 1)) ** 2
    y = 1.008 - 0.27 * bend - 0.02 * rock
    z = -0.02 - 0.14 * bend + 0.04 * rock
    pel = 3 + 82 * bend + 3 * rock
    set_root(m, np.stack([np.zeros(F), y, z], -1), np.stack([pel, np.zeros(F), np.zeros(F)], -1))
    flex = 50 * bend + 2 * rock
    spine(m, flex, head_flex=-0.45 * (pel + flex) + 10 * bend)
    # relaxed arms hang plumb as the trunk pitches forward, then reach a little ahead
    reach = 0.9 * (pel + flex) + 8 * bend
    for side in "lr":
        arm_swing(m, side, reach, 15 + 25 * bend, abduct=8,
                  clav_y=12 * bend, clav_z=5)
    clamped = 0
    for side in "lr":
        x0 = 0.10 if side == "l" else -0.10
        ball = np.array([x0, SOLE, 0.09])
        ankle = np.broadcast_to(ankle_from_pivot(side, 0.0, ball_at=ball), (F, 3)).copy()
        clamped += solve_leg(m, side, ankle, np.zeros(F), np.zeros(F))
    # hands: blend from the hanging arm to an IK pose with the palm flat on the floor
    # IK takes over while the hands are still in the air, then moves them forward first and
    # down last, so they land on their spot instead of sliding along the floor
    ik = ramp(t, down1 - 0.65, down1 - 0.45) * (1 - ramp(t, up0 + 0.45, up0 + 0.65))
    horiz = ramp(t, down1 - 0.45, down1 - 0.12) * (1 - ramp(t, up0 + 0.12, up0 + 0.45))
    vert = ramp(t, down1 - 0.22, down1 + 0.04) * (1 - ramp(t, up0 - 0.04, up0 + 0.22))
    blend = np.stack([horiz, vert, horiz], -1)
    for side in "lr":
        s = 1.0 if side == "l" else -1.0
        hand_end = np.array([s * 0.15, SOLE, 0.38])
        wrist = hand_end + np.array([0, 0.012, -0.05])
        pos, _ = fk(m)
        free = pos[side + "wrist"]
        target = free + (wrist - free) * blend
        hinge = np.broadcast_to(np.array([-1.0, 0, 0]), (F, 3))
        hand_dir = np.broadcast_to(unit([0, -0.2, 1]), (F, 3))
        clamped += solve_arm(m, side, target, hinge, hand_dir, ik)
    return m, clamped, "hands: bend down, both hands flat on the floor, stand up"


MOTIONS = (("sample_01", walk), ("sample_02", jump), ("sample_03", hands_down))

# ---------------------------------------------------------------------------------------------
# writing


def _num(v: float, digits: int = 6) -> str:
    s = f"{float(v):.{digits}g}"
    return "0" if s in ("-0", "0") else s


def asf_text() -> str:
    out = [
        "# AST/ASF file generated by kaihara_kf tools/make_sample.py -- do not edit, rerun the script",
        "# Our own skeleton (about 1.70 m tall) in the CMU bone layout; no CMU data is used.",
        ":version 1.10",
        ":name kaihara_kf_sample",
        ":units",
        "  mass 1.0",
        f"  length {UNIT}",
        "  angle deg",
        ":documentation",
        "   Built-in sample of kaihara_kf: CMU bone names, hierarchy and dof lists,",
        "   made-up proportions. Regenerate with: python tools/make_sample.py",
        ":root",
        "   order TX TY TZ RX RY RZ",
        "   axis XYZ",
        "   position 0 0 0",
        "   orientation 0 0 0",
        ":bonedata",
    ]
    for i, name in enumerate(BONE_ORDER, 1):
        d, length, axis, dofs, limits = BONES[name]
        out += [
            "  begin",
            f"     id {i}",
            f"     name {name}",
            "     direction " + " ".join(_num(c) for c in d),
            f"     length {_num(length / M_PER_UNIT)}",
            "     axis " + " ".join(_num(c) for c in axis) + "  XYZ",
        ]
        if dofs:
            out.append("    dof " + " ".join(dofs))
            for j, (lo, hi) in enumerate(limits):
                out.append(("    limits " if j == 0 else "           ") + f"({float(lo):.1f} {float(hi):.1f})")
        out.append("  end")
    out += [":hierarchy", "  begin"]
    out += [f"    {p} {' '.join(c)}" for p, c in HIERARCHY]
    out += ["  end"]
    return "\n".join(out) + "\n"


def amc_text(motion: dict, title: str) -> str:
    F = motion["root"].shape[0]
    lines = [f"# {title}", "# generated by kaihara_kf tools/make_sample.py -- do not edit, rerun the script",
             ":FULLY-SPECIFIED", ":DEGREES"]
    rounded = {}
    for name in AMC_ORDER:
        vals = np.round(motion[name], 4)  # 1e-4 degree / unit: far below mocap precision
        vals[vals == 0] = 0.0
        rounded[name] = vals
    for f in range(F):
        lines.append(str(f + 1))
        for name in AMC_ORDER:
            lines.append(name + " " + " ".join(_num(v) for v in rounded[name][f]))
    return "\n".join(lines) + "\n"


def build():
    """{filename: text} for the whole sample, plus per-clip notes (clamped IK frames)."""
    files = {"sample.asf": asf_text()}
    notes = {}
    for stem, fn in MOTIONS:
        motion, clamped, title = fn()
        files[stem + ".amc"] = amc_text(motion, title)
        notes[stem] = clamped
    return files, notes


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else Path(__file__).resolve().parent.parent / "assets"
    out.mkdir(parents=True, exist_ok=True)
    files, notes = build()
    for name, text in files.items():
        tmp = out / (name + ".tmp")
        tmp.write_text(text, encoding="ascii", newline="\n")
        tmp.replace(out / name)  # atomic: a reader never sees half a file
        print(f"{out / name}: {len(text.encode()) // 1024} KiB")
    bad = {k: v for k, v in notes.items() if v}
    if bad:
        print(f"warning: IK targets out of reach in {bad} frames", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
