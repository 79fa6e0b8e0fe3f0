"""Landmarks from the skeleton itself: branching, bone lengths and pose geometry.

The name families in :mod:`kaihara_kf.io.mapping` recognise a few naming
conventions; this module finds the landmarks of *any* humanoid tree without
looking at what its joints are called (names only break the left/right tie).

How (all in :func:`resolve_rig`)
--------------------------------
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

from ..errors import MappingError
from ..model import LANDMARKS

__all__ = ["RigResult", "resolve_rig", "body_mask", "side_of_names"]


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


class _Tree:
    def __init__(self, names, parents, lengths):
        self.names = tuple(names)
        self.parents = np.asarray(parents, dtype=np.int64)
        n = len(self.names)
        self.children: list[list[int]] = [[] for _ in range(n)]
        for i, p in enumerate(self.parents):
            if p >= 0:
                self.children[int(p)].append(i)
        self.seg = np.asarray(lengths, dtype=np.float64)
        # Longest path down to a leaf, and the child it goes through (first wins ties).
        self.down = np.zeros(n)
        self.best = np.full(n, -1, dtype=np.int64)
        self.size = np.ones(n, dtype=np.int64)
        for i in self._postorder():
            for c in self.children[i]:
                reach = self.seg[c] + self.down[c]
                if self.best[i] < 0 or reach > self.down[i] + 1e-12:
                    self.down[i], self.best[i] = reach, c
                self.size[i] += self.size[c]
        self.depth = np.zeros(n, dtype=np.int64)
        for i in range(n):
            p = self.parents[i]
            self.depth[i] = self.depth[p] + 1 if p >= 0 else 0

    def _postorder(self) -> list[int]:
        order, stack = [], [i for i in range(len(self.names)) if self.parents[i] < 0]
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend(self.children[i])
        return order[::-1]

    def reach(self, c: int) -> float:
        return float(self.seg[c] + self.down[c])

    def main_path(self, start: int) -> list[int]:
        path = [start]
        while self.best[path[-1]] >= 0:
            path.append(int(self.best[path[-1]]))
        return path

    def subtree(self, i: int) -> list[int]:
        """``i`` and every point below it."""
        out, stack = [], [i]
        while stack:
            j = stack.pop()
            out.append(j)
            stack.extend(self.children[j])
        return out

    def ancestors(self, i: int) -> list[int]:
        """``i`` and every point above it, up to the file's root."""
        out = [i]
        while self.parents[out[-1]] >= 0:
            out.append(int(self.parents[out[-1]]))
        return out

    def inside(self, i: int, top: int) -> bool:
        return top in self.ancestors(i)

    def lca(self, a: int, b: int) -> int:
        up = set(self.ancestors(a))
        for x in self.ancestors(b):
            if x in up:
                return x
        return 0

    def diameter(self) -> float:
        best = 0.0
        for i in range(len(self.names)):
            r = sorted((self.reach(c) for c in self.children[i]), reverse=True)
            best = max(best, sum(r[:2]))
        return best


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


# --- the resolver ------------------------------------------------------------------

@dataclass
class _Limb:
    start: int              # first point of the branch (a child of the junction)
    path: list              # junction excluded, down to a tip
    junction: int


def _unit(v):
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros_like(v)


def _fail(detail: str):
    raise MappingError(None, None, f"could not find the body's landmarks from the skeleton: {detail}; "
                                   f"give a landmark mapping file (see examples/mapping.example.toml)",
                       option="mapping")


def _find_pairs(tree: _Tree, tau: float):
    """Pairs of *limbs* (big branches with no fork of two big branches inside) of about
    equal length that hang off one point: (junction, a, b, similarity)."""
    n_points = len(tree.names)
    big = [[c for c in tree.children[n] if tree.reach(c) >= tau] for n in range(n_points)]
    forks = np.zeros(n_points, dtype=bool)  # the subtree holds a point with two big branches
    for n in tree._postorder():
        forks[n] = len(big[n]) >= 2 or any(forks[c] for c in tree.children[n])
    pairs = []
    for n in range(n_points):
        limbs = [c for c in big[n] if not forks[c]]
        for ia in range(len(limbs)):
            for ib in range(ia + 1, len(limbs)):
                a, b = limbs[ia], limbs[ib]
                la, lb = tree.reach(a), tree.reach(b)
                sim = min(la, lb) / max(la, lb)
                if sim >= 0.85:
                    pairs.append((n, a, b, sim))
    return pairs


def _choose_pairs(tree: _Tree, pairs):
    if not pairs:
        _fail("no two limbs of about equal length branch off one joint (expected a pair of legs and a pair of arms)")
    # Legs: the pair nearest the file's root; at equal depth the longer one.
    order = sorted(pairs, key=lambda p: (tree.depth[p[0]], -(tree.reach(p[1]) + tree.reach(p[2])), -p[3]))
    legs = order[0]
    arms = None
    for p in sorted(order[1:], key=lambda p: -p[3]):
        if {p[1], p[2]} & {legs[1], legs[2]}:
            continue
        if any(tree.inside(p[0], s) for s in (legs[1], legs[2])):
            continue  # a pair inside a leg (toes) is no arm pair
        arms = p
        break
    if arms is None:
        _fail("found one pair of limbs but no second pair (legs and arms)")
    return legs, arms


def _upright_score(pose, root, j_arms, ankles) -> float:
    spine = _unit(pose[j_arms] - pose[root])
    if not spine.any():
        return -1.0
    cos = [float(_unit(pose[a] - pose[root]) @ spine) for a in ankles]
    return -max(cos)


def _leg(tree: _Tree, limb: _Limb, pose, eps, name):
    path = limb.path
    j = limb.junction
    hip = next((p for p in path if np.linalg.norm(pose[p] - pose[j]) > eps), None)
    if hip is None:
        _fail(f"leg chain from '{name}' has no length")
    k = path.index(hip)
    reduced = [hip] + [p for p in path[k + 1:] if tree.seg[p] > eps]
    if len(reduced) < 3:
        _fail(f"leg chain from '{name}' has fewer than two bones below the hip (thigh and shin)")
    sums = [tree.seg[reduced[i + 1]] + tree.seg[reduced[i + 2]] for i in range(len(reduced) - 2)]
    i = int(np.argmax(sums))
    ankle = reduced[i + 2]
    after = reduced[i + 3:]
    notes = []
    if after:
        foot = after[0]
    else:
        foot = ankle
        notes.append("no foot bone past the ankle: {s}foot = {s}toes = the ankle")
    toes = path[-1]
    if after and toes == foot:
        notes.append("no toe joint: {s}toes = {s}foot")
    return {"hip": hip, "ankle": ankle, "foot": foot, "toes": toes}, notes


def _arm(tree: _Tree, limb: _Limb, pose, eps, name):
    path = limb.path
    j = limb.junction
    reduced = [j] + [p for p in path if tree.seg[p] > eps]
    if len(reduced) < 3:
        _fail(f"arm chain from '{name}' has fewer than two bones")
    # Upper arm + forearm: the longest pair of consecutive bones after the first
    # (the first leaves the spine: a clavicle, or the offset out to the shoulder).
    if len(reduced) >= 4:
        k = max(range(2, len(reduced) - 1),
                key=lambda m: (tree.seg[reduced[m]] + tree.seg[reduced[m + 1]], -m))
    else:
        k = len(reduced) - 1
    shoulder, elbow = reduced[k - 1], reduced[k]
    notes = []
    if k + 1 < len(reduced):
        wrist = reduced[k + 1]
    else:
        wrist = elbow
        notes.append("no forearm: {s}hand = the elbow or beyond")
    # Past the wrist the longest path is not always the hand: a prop, weapon bone or
    # finger stub hung at the knuckles can outreach the finger tip.  Follow instead,
    # at each fork, the branch reaching farthest along the forearm (elbow -> wrist),
    # as the fingers continue it; the longest path decides only where that is unclear.
    hand_path = _along(tree, wrist, _unit(pose[wrist] - pose[elbow]), pose, eps)
    if not hand_path:
        hand_path = path[path.index(wrist) + 1:]
    if hand_path:
        dist = np.cumsum([tree.seg[p] for p in hand_path])
        if dist[-1] > eps:
            cand = [(abs(d - 0.5 * dist[-1]), m) for m, d in enumerate(dist) if d > eps]
            hand = hand_path[min(cand)[1]]
        else:
            hand = hand_path[-1]  # a zero-length end site: the readers warn about those
    else:
        hand = wrist
        notes.append("no hand past the wrist: {s}hand = the wrist")
    clav_start = reduced[k - 2] if k >= 2 else j
    chain = path[:path.index(wrist) + 1] + hand_path
    return {"shoulder": shoulder, "elbow": elbow, "wrist": wrist, "hand": hand, "clav_start": clav_start,
            "chain": chain}, notes


def _along(tree: _Tree, start: int, direction, pose, eps) -> list:
    """Points after ``start``, at each fork taking the child whose subtree reaches
    farthest along ``direction`` (ties within ``eps``: the longer branch)."""
    if not direction.any():
        return []
    path, node = [], start
    while tree.children[node]:
        kids = tree.children[node]
        if len(kids) == 1:
            c = kids[0]
        else:
            ahead = [max(float((pose[d] - pose[node]) @ direction) for d in tree.subtree(k)) for k in kids]
            top = max(ahead)
            near = [k for k, a in zip(kids, ahead) if a >= top - eps]
            c = max(near, key=lambda k: (tree.reach(k), -k))
        path.append(c)
        node = c
    return path


def _head_path(tree: _Tree, j_arms: int, arm_starts, pose, up, eps) -> list:
    others = [c for c in tree.children[j_arms] if c not in arm_starts]
    if not others:
        return []
    node = max(others, key=lambda c: (tree.reach(c), -c))
    path = [node]
    while tree.children[node]:
        kids = tree.children[node]
        if len(kids) == 1:
            c = kids[0]
            v = pose[c] - pose[node]
            if np.linalg.norm(v) > eps and float(_unit(v) @ up) < -0.2:
                break  # turns down: a jaw, not the top of the head
        else:
            # The branch that rises highest carries on (a head-top end site over eyes,
            # face stubs or a twist bone); it must leave upward, else the face fans out here.
            rise = [max(float((pose[d] - pose[node]) @ up) for d in tree.subtree(k)) for k in kids]
            c = kids[int(np.argmax(rise))]
            v = pose[c] - pose[node]
            if np.linalg.norm(v) <= eps or float(_unit(v) @ up) < 0.5:
                break
        path.append(c)
        node = c
    return path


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
        _fail(f"only {P} point{'s' if P != 1 else ''}, too few for a body")
    candidates = [("rest", rest)]
    if poses is not None:
        poses = np.asarray(poses, dtype=np.float64)
        candidates += [(f"frame sample {k}", poses[k]) for k in range(len(poses))]
    # Bone lengths are the same in every pose (rotation-only joints); the median
    # over the poses also covers files whose translation channels restate the offsets.
    all_pos = np.stack([c[1] for c in candidates])
    seg = np.zeros(P)
    has_parent = parents >= 0
    seg[has_parent] = np.median(np.linalg.norm(
        all_pos[:, has_parent] - all_pos[:, parents[has_parent]], axis=-1), axis=0)
    tree = _Tree(names, parents, seg)
    diameter = tree.diameter()
    if diameter <= 0:
        _fail("every bone has zero length")
    eps = 1e-4 * diameter
    legs_pair, arms_pair = _choose_pairs(tree, _find_pairs(tree, 0.2 * diameter))
    j_legs, j_arms = legs_pair[0], arms_pair[0]
    root = tree.lca(j_legs, j_arms)
    if j_arms != root and not tree.inside(j_arms, root):
        _fail("the arms do not hang from the spine above the legs")

    limbs = {
        "a_leg": _Limb(legs_pair[1], tree.main_path(legs_pair[1]), j_legs),
        "b_leg": _Limb(legs_pair[2], tree.main_path(legs_pair[2]), j_legs),
        "a_arm": _Limb(arms_pair[1], tree.main_path(arms_pair[1]), j_arms),
        "b_arm": _Limb(arms_pair[2], tree.main_path(arms_pair[2]), j_arms),
    }
    notes: list[str] = []

    # The pose the geometry is read from: rest when it stands, else the most upright sample.
    ref_name, ref = candidates[0]
    pre = {k: _leg(tree, limbs[k], ref, eps, names[limbs[k].start])[0]["ankle"] for k in ("a_leg", "b_leg")}
    scores = [_upright_score(pos, root, j_arms, list(pre.values())) for _, pos in candidates]
    if scores[0] < 0.8 and len(candidates) > 1:
        best_pose = int(np.argmax(scores[1:])) + 1
        if scores[best_pose] > scores[0]:
            ref_name, ref = candidates[best_pose]
    if max(scores) < 0.3:
        notes.append("no pose stands upright (legs opposite the spine); left/right and head are uncertain")

    legs = {k: _leg(tree, limbs[k], ref, eps, names[limbs[k].start]) for k in ("a_leg", "b_leg")}
    arms = {k: _arm(tree, limbs[k], ref, eps, names[limbs[k].start]) for k in ("a_arm", "b_arm")}
    for k in arms:  # the chain through the hand chosen, not through a longer prop
        limbs[k] = _Limb(limbs[k].start, arms[k][0].pop("chain"), limbs[k].junction)
    up = _unit(ref[j_arms] - ref[root])

    # Left and right: names first, geometry otherwise.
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
        left = _unit(np.cross(up, _unit(facing)))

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

    for side, key in (("left", lleg), ("right", rleg)):
        notes.extend(f"{side} leg: " + n.format(s=side[0]) for n in legs[key][1])
    for side, key in (("left", larm), ("right", rarm)):
        notes.extend(f"{side} arm: " + n.format(s=side[0]) for n in arms[key][1])

    # Head: up the chain above the arms' junction.
    arm_starts = {limbs["a_arm"].start, limbs["b_arm"].start}
    head_path = _head_path(tree, j_arms, arm_starts, ref, up, eps)
    upper_arm = np.mean([tree.seg[arms[k][0]["elbow"]] for k in arms])
    if head_path:
        head = head_path[-1]
        reach = np.linalg.norm(ref[head] - ref[j_arms])
        if reach < 0.5 * upper_arm:
            notes.append(f"no head joint: head = '{names[head]}' (top of the neck chain), approximate")
    else:
        head = j_arms
        notes.append(f"no neck or head above the arms: head = '{names[head]}', approximate")

    # Thorax: the spine/neck point nearest where the clavicles start.
    spine = tree.ancestors(j_arms)
    spine = spine[:spine.index(root) + 1][::-1]  # root ... j_arms
    line = spine + head_path
    target = 0.5 * (ref[arms[larm][0]["clav_start"]] + ref[arms[rarm][0]["clav_start"]])
    d = np.linalg.norm(ref[line] - target, axis=1)
    tol = max(eps, 1e-6 * diameter)
    best = int(max(i for i in range(len(line)) if d[i] <= d.min() + tol))
    if best == 0:
        best = min(1, len(line) - 1)
    thorax = line[best]
    s = best - 1
    while s > 0 and np.linalg.norm(ref[line[s]] - ref[thorax]) <= eps:
        s -= 1
    thorax_start = line[max(s, 0)]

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
        "spine": tuple(spine), "head": tuple(head_path),
    }
    return RigResult(landmarks=lm, body=body_mask(parents, lm), notes=tuple(notes), chains=chains,
                     sides=sides_how, pose=ref_name)
