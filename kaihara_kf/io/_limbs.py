"""The parts of the structural resolver (:mod:`kaihara_kf.io.rig`): the tree, limb
pairs, and the points along a leg, an arm and the head chain.

Everything here works on point indices of one skeleton and a reference pose; the
order in which :func:`kaihara_kf.io.rig.resolve_rig` calls these is the recipe
described in that module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NoReturn

import numpy as np

from ..errors import MappingError

__all__ = ["Tree", "Limb", "unit", "fail", "find_pairs", "choose_pairs", "upright_score", "leg_points",
           "arm_points", "head_path"]


class Tree:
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




@dataclass
class Limb:
    start: int              # first point of the branch (a child of the junction)
    path: list              # junction excluded, down to a tip
    junction: int


def unit(v):
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.zeros_like(v)


def fail(detail: str) -> NoReturn:
    raise MappingError(None, None, f"could not find the body's landmarks from the skeleton: {detail}; "
                                   f"give a landmark mapping file (see examples/mapping.example.toml)",
                       option="mapping")


def find_pairs(tree: Tree, tau: float):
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


def choose_pairs(tree: Tree, pairs):
    if not pairs:
        fail("no two limbs of about equal length branch off one joint (expected a pair of legs and a pair of arms)")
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
        fail("found one pair of limbs but no second pair (legs and arms)")
    return legs, arms


def upright_score(pose, root, j_arms, ankles) -> float:
    spine = unit(pose[j_arms] - pose[root])
    if not spine.any():
        return -1.0
    cos = [float(unit(pose[a] - pose[root]) @ spine) for a in ankles]
    return -max(cos)


def leg_points(tree: Tree, limb: Limb, pose, eps, name):
    path = limb.path
    j = limb.junction
    hip = next((p for p in path if np.linalg.norm(pose[p] - pose[j]) > eps), None)
    if hip is None:
        fail(f"leg chain from '{name}' has no length")
    k = path.index(hip)
    reduced = [hip] + [p for p in path[k + 1:] if tree.seg[p] > eps]
    if len(reduced) < 3:
        fail(f"leg chain from '{name}' has fewer than two bones below the hip (thigh and shin)")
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


def arm_points(tree: Tree, limb: Limb, pose, eps, name):
    path = limb.path
    j = limb.junction
    reduced = [j] + [p for p in path if tree.seg[p] > eps]
    if len(reduced) < 3:
        fail(f"arm chain from '{name}' has fewer than two bones")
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
    hand_path = _along(tree, wrist, unit(pose[wrist] - pose[elbow]), pose, eps)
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


def _along(tree: Tree, start: int, direction, pose, eps) -> list:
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


def head_path(tree: Tree, j_arms: int, arm_starts, pose, up, eps) -> list:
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
            if np.linalg.norm(v) > eps and float(unit(v) @ up) < -0.2:
                break  # turns down: a jaw, not the top of the head
        else:
            # The branch that rises highest carries on (a head-top end site over eyes,
            # face stubs or a twist bone); it must leave upward, else the face fans out here.
            rise = [max(float((pose[d] - pose[node]) @ up) for d in tree.subtree(k)) for k in kids]
            c = kids[int(np.argmax(rise))]
            v = pose[c] - pose[node]
            if np.linalg.norm(v) <= eps or float(unit(v) @ up) < 0.5:
                break
        path.append(c)
        node = c
    return path
