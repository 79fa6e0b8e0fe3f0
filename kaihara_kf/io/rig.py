"""Landmarks from the skeleton itself: branching, bone lengths and pose geometry.

The name families in :mod:`kaihara_kf.io.mapping` recognise a few naming
conventions; this module finds the landmarks of *any* humanoid tree without
looking at what its joints are called (names only break the left/right tie).

How (:func:`resolve_rig`; the parts are in :mod:`kaihara_kf.io._limbs`)
-----------------------------------------------------------------------
1. **Limb pairs.** A *big branch* of a point is a child subtree whose longest
   path is at least a fifth of the tree's longest leaf-to-leaf path (legs, arms,
   the spine with everything above it; never fingers, toes or face). A *limb* is
   a big branch with no point inside that forks into two big branches (so not
   the spine, which carries the arms). Two limbs of one point whose lengths
   agree within 15 % are a *pair* (extra twist bones or a prop on one side do
   not matter).
   The pair nearest the file's root is the legs, the other the arms (a tree
   rooted at the chest is unheard of; where both hang off one point the longer
   pair is the legs).
2. **Pelvis, spine, head.** ``root`` is where the legs' junction and the arms'
   junction meet (their lowest common ancestor); the spine runs from it to the
   arms' junction. The head chain is the longest other branch of the arms'
   junction, followed upward and stopped where it turns down or fans out into
   face joints (at a fork, the branch that rises highest carries on).
3. **Legs** are followed from the junction along the longest path to a toe tip:
   the hip (``lhipjoint``) is the first point off the junction, the ankle ends
   the longest pair of consecutive bones after it (thigh + shin), ``lfoot`` is
   the point after the ankle (the end of the foot bone, SPEC §6) and ``ltoes``
   the tip.
4. **Arms**: upper arm + forearm are the longest pair of consecutive bones
   after the first (which leaves the spine); the shoulder (``lclavicle``, the
   end of the clavicle) starts them, the wrist ends them, and ``lhand`` is the point of the hand chain halfway from the
   wrist to the finger tip (the knuckles: SPEC's end of the hand bone). The hand chain
   follows, at each fork past the wrist, the branch reaching farthest along the
   forearm (so a prop or stub at the knuckles that outreaches the fingers is not it).
   ``thorax`` is the spine or neck point nearest the clavicles' start and
   ``thorax_start`` the first spine point below it.
5. **Left and right** come from the pair's names where they differ by a side
   token (``Left``/``Right``, ``L``/``R``, ``l``/``r``, ``_L``, ``.L`` ...),
   else from geometry: the body faces where its toes point, and left is
   ``up × facing``. Geometry uses the rest pose when it stands upright (legs
   opposite the spine), else the most upright of the sampled poses given.

Every point not on a path from ``root`` to a landmark (a floor-level node above
the hips, face and eye joints, fingers beyond the hand, extra toes, props) is
outside the *body* mask: not drawn as a limb, not counted in the height.

This module imports numpy only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..model import LANDMARKS
from ._limbs import (Limb, Tree, arm_points, choose_pairs, fail, find_pairs, head_path, leg_points, unit,
                     upright_score)

__all__ = ["RigResult", "resolve_rig", "body_mask", "side_of_names", "NOT_UPRIGHT"]


@dataclass(frozen=True)
class RigResult:
    """What the resolver found.

    landmarks : landmark name (:data:`~kaihara_kf.model.LANDMARKS`) -> point index.
    body : (P,) bool, True for points drawn as the body.
    notes : stand-ins and guesses worth a warning, one line each (no file name).
    chains : named point paths (``lleg``, ``rleg``, ``larm``, ``rarm``, ``spine``,
        ``head``) for reports and tests.
    sides : how left/right was decided: 'names' or 'geometry' (or 'default').
    pose : which pose the geometry used: 'rest' or 'frame sample k'.
    """

    landmarks: dict
    body: np.ndarray
    notes: tuple = ()
    chains: dict = field(default_factory=dict)
    sides: str = "names"
    pose: str = "rest"


# --- left / right from names ----------------------------------------------------

_SIDE_TOKENS = (
    (re.compile(r"left", re.I), "l"), (re.compile(r"right", re.I), "r"),
    (re.compile(r"^(?:.*[:|])?[lL](?=[A-Z_.\-\s\d])"), "l"), (re.compile(r"^(?:.*[:|])?[rR](?=[A-Z_.\-\s\d])"), "r"),
    (re.compile(r"[_.\-\s][lL](?:$|[_.\-\s\d])"), "l"), (re.compile(r"[_.\-\s][rR](?:$|[_.\-\s\d])"), "r"),
    (re.compile(r"[a-z][L]$"), "l"), (re.compile(r"[a-z][R]$"), "r"),
)


def _pair_side(a: str, b: str) -> int:
    """+1 if name ``a`` is the left one of a mirror pair, -1 if ``b`` is, 0 if unclear."""
    x, y = a.lower(), b.lower()
    i = 0
    while i < min(len(x), len(y)) and x[i] == y[i]:
        i += 1
    j = 0
    while j < min(len(x), len(y)) - i and x[len(x) - 1 - j] == y[len(y) - 1 - j]:
        j += 1
    ra, rb = x[i:len(x) - j], y[i:len(y) - j]
    if ra and rb:
        if "left".startswith(ra) and "right".startswith(rb):
            return 1
        if "right".startswith(ra) and "left".startswith(rb):
            return -1
    return 0


def _token_side(name: str) -> int:
    votes = 0
    for rx, side in _SIDE_TOKENS:
        if rx.search(name):
            votes += 1 if side == "l" else -1
    return int(np.sign(votes))


def side_of_names(names_a: Sequence[str], names_b: Sequence[str]) -> int:
    """Vote over corresponding points of two mirror chains: +1 = ``a`` is left, -1 = right, 0 = no say."""
    vote = sum(_pair_side(a, b) for a, b in zip(names_a, names_b))
    if vote == 0:
        vote = sum(_token_side(a) - _token_side(b) for a, b in zip(names_a, names_b))
    return int(np.sign(vote))


def body_mask(parents, landmarks) -> np.ndarray:
    """(P,) bool: points on the path from ``root`` to some landmark (the drawn body)."""
    parents = np.asarray(parents, dtype=np.int64)
    body = np.zeros(len(parents), dtype=bool)
    root = landmarks.get("root")
    for i in landmarks.values():
        i = int(i)
        while i >= 0 and not body[i]:
            body[i] = True
            if i == root:
                break
            i = int(parents[i])
    return body


def resolve_rig(names, parents, rest, poses=None) -> RigResult:
    """Find every landmark of :data:`~kaihara_kf.model.LANDMARKS` from the tree's shape.

    Parameters
    ----------
    names : (P,) point names (used only for left/right).
    parents : (P,) int, -1 for the root, ``parents[p] < p``.
    rest : (P, 3) float64, file units and axes: the rest pose (all rotations zero).
    poses : (K, P, 3) float64 or None
        A few posed frames in the same units and axes; used when the rest pose
        does not stand upright (files whose joints carry pre-rotations).

    Raises :class:`~kaihara_kf.errors.MappingError` (no file named) saying what
    could not be found.
    """
    rest = np.asarray(rest, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    P = len(names)
    if P < 5:
        fail(f"only {P} point{'s' if P != 1 else ''}, too few for a body")
    candidates = [("rest", rest)]
    if poses is not None:
        poses = np.asarray(poses, dtype=np.float64)
        candidates += [(f"frame sample {k}", poses[k]) for k in range(len(poses))]
    tree = Tree(names, parents, _bone_lengths(candidates, parents))
    diameter = tree.diameter()
    if diameter <= 0:
        fail("every bone has zero length")
    eps = 1e-4 * diameter
    legs_pair, arms_pair = choose_pairs(tree, find_pairs(tree, 0.2 * diameter))
    j_legs, j_arms = legs_pair[0], arms_pair[0]
    root = tree.lca(j_legs, j_arms)
    if j_arms != root and not tree.inside(j_arms, root):
        fail("the arms do not hang from the spine above the legs")
    limbs = {
        "a_leg": Limb(legs_pair[1], tree.main_path(legs_pair[1]), j_legs),
        "b_leg": Limb(legs_pair[2], tree.main_path(legs_pair[2]), j_legs),
        "a_arm": Limb(arms_pair[1], tree.main_path(arms_pair[1]), j_arms),
        "b_arm": Limb(arms_pair[2], tree.main_path(arms_pair[2]), j_arms),
    }
    notes: list[str] = []
    ref_name, ref = _reference_pose(tree, limbs, candidates, root, j_arms, eps, notes)
    legs = {k: leg_points(tree, limbs[k], ref, eps, names[limbs[k].start]) for k in ("a_leg", "b_leg")}
    arms = {k: arm_points(tree, limbs[k], ref, eps, names[limbs[k].start]) for k in ("a_arm", "b_arm")}
    for k in arms:  # the chain through the hand chosen, not through a longer prop
        limbs[k] = Limb(limbs[k].start, arms[k][0].pop("chain"), limbs[k].junction)
    up = unit(ref[j_arms] - ref[root])
    (lleg, rleg, larm, rarm), sides_how = _sides(names, limbs, legs, ref, up, notes)
    for side, key in (("left", lleg), ("right", rleg)):
        notes.extend(f"{side} leg: " + n.format(s=side[0]) for n in legs[key][1])
    for side, key in (("left", larm), ("right", rarm)):
        notes.extend(f"{side} arm: " + n.format(s=side[0]) for n in arms[key][1])
    head, head_chain = _head(tree, j_arms, limbs, arms, ref, up, eps, names, notes)
    spine, thorax, thorax_start = _thorax(tree, root, j_arms, head_chain, arms[larm][0], arms[rarm][0], ref,
                                          eps, diameter)
    lm = {
        "root": root,
        "head": head,
        "lhand": arms[larm][0]["hand"], "rhand": arms[rarm][0]["hand"],
        "lfoot": legs[lleg][0]["foot"], "rfoot": legs[rleg][0]["foot"],
        "ltoes": legs[lleg][0]["toes"], "rtoes": legs[rleg][0]["toes"],
        "lclavicle": arms[larm][0]["shoulder"], "rclavicle": arms[rarm][0]["shoulder"],
        "thorax": thorax, "thorax_start": thorax_start,
        "lhipjoint": legs[lleg][0]["hip"], "rhipjoint": legs[rleg][0]["hip"],
    }
    lm = {k: int(lm[k]) for k in LANDMARKS}
    chains = {
        "lleg": tuple(limbs[lleg].path), "rleg": tuple(limbs[rleg].path),
        "larm": tuple(limbs[larm].path), "rarm": tuple(limbs[rarm].path),
        "spine": tuple(spine), "head": tuple(head_chain),
    }
    return RigResult(landmarks=lm, body=body_mask(parents, lm), notes=tuple(notes), chains=chains,
                     sides=sides_how, pose=ref_name)


def _bone_lengths(candidates, parents) -> np.ndarray:
    """(P,) bone lengths: the same in every pose (rotation-only joints); the median over
    the poses also covers files whose translation channels restate the offsets."""
    all_pos = np.stack([c[1] for c in candidates])
    seg = np.zeros(len(parents))
    has_parent = parents >= 0
    seg[has_parent] = np.median(np.linalg.norm(
        all_pos[:, has_parent] - all_pos[:, parents[has_parent]], axis=-1), axis=0)
    return seg


def _reference_pose(tree, limbs, candidates, root, j_arms, eps, notes):
    """(name, (P, 3) pose) the geometry is read from: rest when it stands, else the most upright sample."""
    names = tree.names
    ref_name, ref = candidates[0]
    ankles = [leg_points(tree, limbs[k], ref, eps, names[limbs[k].start])[0]["ankle"] for k in ("a_leg", "b_leg")]
    scores = [upright_score(pos, root, j_arms, ankles) for _, pos in candidates]
    if scores[0] < 0.8 and len(candidates) > 1:
        best = int(np.argmax(scores[1:])) + 1
        if scores[best] > scores[0]:
            ref_name, ref = candidates[best]
    if max(scores) < 0.3:
        notes.append(NOT_UPRIGHT)
    return ref_name, ref


#: The note for a skeleton with no upright pose (the BVH reader names it as a cause of odd heights).
NOT_UPRIGHT = "no pose stands upright (legs opposite the spine); left/right and head are uncertain"


def _sides(names, limbs, legs, ref, up, notes):
    """((left leg, right leg, left arm, right arm) keys, how): names first, the pose otherwise."""
    sides_how = "names"
    leg_vote = side_of_names([names[p] for p in limbs["a_leg"].path], [names[p] for p in limbs["b_leg"].path])
    arm_vote = side_of_names([names[p] for p in limbs["a_arm"].path], [names[p] for p in limbs["b_arm"].path])
    if leg_vote == 0 or arm_vote == 0:
        facing = np.zeros(3)
        for k in ("a_leg", "b_leg"):
            v = ref[legs[k][0]["toes"]] - ref[legs[k][0]["ankle"]]
            facing += v - (v @ up) * up
        foot_len = sum(np.linalg.norm(ref[legs[k][0]["toes"]] - ref[legs[k][0]["ankle"]]) for k in legs)
        if np.linalg.norm(facing) > 0.3 * max(foot_len, 1e-12):
            sides_how = "geometry"
        else:
            # No toes to say where the front is: BVH's usual rest facing (+z, or -y when z is up).
            facing = np.array([0.0, 0.0, 1.0]) if abs(up[1]) >= abs(up[2]) else np.array([0.0, -1.0, 0.0])
            facing = facing - (facing @ up) * up
            sides_how = "default"
            notes.append("left/right guessed: names give no side and the feet no facing direction")
        left = unit(np.cross(up, unit(facing)))

        def geo_vote(a, b):
            pa = ref[limbs[a].path].mean(axis=0)
            pb = ref[limbs[b].path].mean(axis=0)
            return 1 if float((pa - pb) @ left) >= 0 else -1
        if leg_vote == 0:
            leg_vote = geo_vote("a_leg", "b_leg")
        if arm_vote == 0:
            arm_vote = geo_vote("a_arm", "b_arm")
    lleg, rleg = ("a_leg", "b_leg") if leg_vote > 0 else ("b_leg", "a_leg")
    larm, rarm = ("a_arm", "b_arm") if arm_vote > 0 else ("b_arm", "a_arm")
    return (lleg, rleg, larm, rarm), sides_how


def _head(tree, j_arms, limbs, arms, ref, up, eps, names, notes):
    """(head point, head chain): up the chain above the arms' junction."""
    chain = head_path(tree, j_arms, {limbs["a_arm"].start, limbs["b_arm"].start}, ref, up, eps)
    upper_arm = np.mean([tree.seg[arms[k][0]["elbow"]] for k in arms])
    if not chain:
        notes.append(f"no neck or head above the arms: head = '{names[j_arms]}', approximate")
        return j_arms, chain
    head = chain[-1]
    if np.linalg.norm(ref[head] - ref[j_arms]) < 0.5 * upper_arm:
        notes.append(f"no head joint: head = '{names[head]}' (top of the neck chain), approximate")
    return head, chain


def _thorax(tree, root, j_arms, head_chain, larm, rarm, ref, eps, diameter):
    """(spine root..arms, thorax, thorax_start): the spine/neck point nearest where the clavicles start."""
    spine = tree.ancestors(j_arms)
    spine = spine[:spine.index(root) + 1][::-1]  # root ... j_arms
    line = spine + head_chain
    target = 0.5 * (ref[larm["clav_start"]] + ref[rarm["clav_start"]])
    d = np.linalg.norm(ref[line] - target, axis=1)
    tol = max(eps, 1e-6 * diameter)
    best = int(max(i for i in range(len(line)) if d[i] <= d.min() + tol))
    if best == 0:
        best = min(1, len(line) - 1)
    thorax = line[best]
    s = best - 1
    while s > 0 and np.linalg.norm(ref[line[s]] - ref[thorax]) <= eps:
        s -= 1
    return spine, thorax, line[max(s, 0)]
