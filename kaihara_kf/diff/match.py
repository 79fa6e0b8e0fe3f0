"""Which body point of OLD is which of NEW: by name, by tree shape, or by pose geometry.

Three ways, tried in order (:func:`match_points`):

1. **names** — both versions use one convention (ASF bone ends, or BVH joints) and
   most of OLD's body points are named in NEW: points match by name (exactly, else
   ignoring case, separators and a ``prefix:``).
2. **structure** — what the names leave over is matched down the tree: an unmatched
   point whose parent is matched takes the unmatched child of its parent's partner with
   the most similar rest offset. A skeleton whose bones were renamed matches entirely
   this way (reported as renamed).
3. **geometry** — different conventions (an AMC and its BVH conversion: ASF names a
   bone's end, BVH its start, so equal names mean different places), or names that
   say nothing. The resolved landmarks (:data:`kaihara_kf.model.LANDMARKS`, found by
   ``io/mapping.py`` or ``io/rig.py``) fix the chains — root to each toe, hand and the
   head — and their branch points (the legs' and the arms' junctions), which are
   paired by role (where two chains part, which for a BVH naming joints after the bones
   starting there is three coinciding joints, not their parent). Between paired branch
   points the points of each chain are aligned in order (a small dynamic programme) by
   how closely their paths relative to the branch point agree, NEW scaled to OLD's leg
   length so a retarget still matches; points with no partner are gaps.

Points that sit on their parent (a zero-length end site, a BVH hip joint at the root)
are not places of their own: they are never matched, added or removed.

numpy only.
"""

from __future__ import annotations

import re

import numpy as np

from .model import Correspondence, Version

__all__ = ["match_points", "representatives", "body_parts", "bone_name"]

#: Two points closer than this (median over frames) are one place.
ALIAS_M = 1e-3
#: Share of OLD's body points NEW must name for matching by name.
_NAME_SHARE = 0.6
#: Geometry alignment: cost of leaving a point unmatched and largest cost of a match
#: (mean distance over the frames, in units of OLD's leg length).
_GAP = 0.15
_MAX_COST = 0.3
_END_LANDMARKS = ("ltoes", "rtoes", "lhand", "rhand", "head")


def _norm(name: str) -> str:
    return re.sub(r"[\s_.\-]", "", name.rsplit(":", 1)[-1]).lower()


def representatives(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(P,) int64: for each point, the first point of its place (itself if it has one of its own).

    A point shares its place with its parent, or with an earlier sibling, when their
    median distance over the frames of ``local`` (T, P, 3) is under :data:`ALIAS_M`: a
    zero-length end site, a BVH hip joint on the root, and the clavicles and neck of a
    BVH that names joints after the bones starting there (all three at the chest's top).
    """
    parents = np.asarray(parents, dtype=np.int64)
    rep = np.arange(parents.size, dtype=np.int64)
    children: dict[int, list[int]] = {}
    for p in range(parents.size):  # parents[p] < p: one pass in order
        q = int(parents[p])
        if q >= 0:
            if np.median(np.linalg.norm(local[:, p] - local[:, q], axis=-1)) < ALIAS_M:
                rep[p] = rep[q]
            else:
                for sib in children.get(q, []):
                    if rep[sib] == sib and np.median(np.linalg.norm(local[:, p] - local[:, sib], axis=-1)) < ALIAS_M:
                        rep[p] = sib
                        break
            children.setdefault(q, []).append(p)
    return rep


def _ancestors(parents, i: int) -> list[int]:
    out = [int(i)]
    while parents[out[-1]] >= 0:
        out.append(int(parents[out[-1]]))
    return out


def _lca(parents, a: int, b: int) -> int:
    up = set(_ancestors(parents, a))
    return next(x for x in _ancestors(parents, b) if x in up)


def _body(version: Version) -> np.ndarray:
    poses = version.poses
    body = np.ones(len(poses.names), dtype=bool) if poses.body is None else np.asarray(poses.body, dtype=bool).copy()
    root = poses.landmarks["root"]
    inside = np.array([root in _ancestors(poses.parents, p) for p in range(len(poses.names))])
    return body & inside


def _junctions(parents, landmarks) -> dict:
    """Branch points by role: the legs' junction, the arms' junction, the head's branch."""
    legs = _lca(parents, landmarks["ltoes"], landmarks["rtoes"])
    arms = _lca(parents, landmarks["lhand"], landmarks["rhand"])
    return {"root": int(landmarks["root"]), "legs": int(legs), "arms": int(arms),
            "neck": int(_lca(parents, landmarks["head"], arms))}


def body_parts(parents, landmarks, n_points: int) -> tuple:
    """(P,) part of each point: a leg below the legs' junction, an arm beyond the arms'
    junction, the head beyond the head's branch, the torso otherwise."""
    parents = np.asarray(parents, dtype=np.int64)
    j = _junctions(parents, landmarks)
    part = ["torso"] * n_points
    for end, start, name in (("ltoes", "legs", "left leg"), ("rtoes", "legs", "right leg"),
                             ("lhand", "arms", "left arm"), ("rhand", "arms", "right arm"),
                             ("head", "neck", "head")):
        for p in _ancestors(parents, landmarks[end]):
            if p == j[start]:
                break
            part[p] = name
    # Points below a part's chain (fingers past the hand, a toe stub) take its part.
    for p in range(n_points):
        if parents[p] >= 0 and part[p] == "torso" and part[parents[p]] != "torso":
            part[p] = part[parents[p]]
    return tuple(part)


def bone_name(version: Version, point: int) -> str:
    """The bone that ends at ``point``: ASF names a bone by its end, BVH by its start joint."""
    poses = version.poses
    if version.clip.skeleton.convention == "asf" or poses.parents[point] < 0:
        return poses.names[point]
    return poses.names[int(poses.parents[point])]


# --- 1 and 2: names and structure ----------------------------------------------------


def _by_names(old: Version, new: Version, old_body: np.ndarray) -> dict:
    exact = {n: i for i, n in enumerate(new.poses.names)}
    loose: dict[str, int] = {}
    for i, n in enumerate(new.poses.names):
        loose.setdefault(_norm(n), i)
    pairs: dict[int, int] = {}
    taken: set[int] = set()
    for a in np.flatnonzero(old_body):
        name = old.poses.names[a]
        b = exact.get(name, loose.get(_norm(name)))
        if b is not None and b not in taken:
            pairs[int(a)] = int(b)
            taken.add(int(b))
    return pairs


def _offsets_m(version: Version) -> np.ndarray:
    sk = version.clip.skeleton
    return np.asarray(sk.offsets, dtype=np.float64) * float(sk.length_to_metres)


def _by_structure(old: Version, new: Version, old_body: np.ndarray, pairs: dict) -> dict:
    """Extend ``pairs`` down the tree: children of matched parents, by rest offset."""
    o_off, n_off = _offsets_m(old), _offsets_m(new)
    n_children: dict[int, list[int]] = {}
    for i, p in enumerate(new.poses.parents):
        n_children.setdefault(int(p), []).append(i)
    taken = set(pairs.values())
    for a in map(int, np.flatnonzero(old_body)):  # parents before children
        pa = int(old.poses.parents[a])
        if a in pairs or pa not in pairs:
            continue
        free = [b for b in n_children.get(pairs[pa], []) if b not in taken]
        if not free:
            continue
        size = [max(float(np.linalg.norm(o_off[a])), float(np.linalg.norm(n_off[b])), 1e-3) for b in free]
        score = [np.linalg.norm(o_off[a] - n_off[b]) / s for b, s in zip(free, size)]
        k = int(np.argmin(score))
        if score[k] < 0.5:
            pairs[a] = free[k]
            taken.add(free[k])
    return pairs


# --- 3: geometry along the landmark chains ----------------------------------------------


def _places(parents, rep, end: int) -> list[int]:
    """The distinct places (representatives) from the root down to ``end``."""
    out: list[int] = []
    for p in _ancestors(parents, end)[::-1]:
        r = int(rep[p])
        if not out or out[-1] != r:
            out.append(r)
    return out


def _common(a: list[int], b: list[int]) -> int:
    """The last place two root-first chains share: where they branch."""
    k = 0
    while k < min(len(a), len(b)) and a[k] == b[k]:
        k += 1
    return a[k - 1]


def _after(chain: list[int], start: int) -> list[int]:
    return chain[chain.index(start) + 1:] if start in chain else chain[1:]


def _align(cost: np.ndarray) -> list[tuple[int, int]]:
    """Order-keeping alignment of two sequences: pairs (i, j) minimising match costs plus gaps."""
    n, m = cost.shape
    D = np.zeros((n + 1, m + 1))
    D[:, 0] = np.arange(n + 1) * _GAP
    D[0, :] = np.arange(m + 1) * _GAP
    move = np.zeros((n + 1, m + 1), dtype=np.int8)  # 0 match, 1 skip OLD, 2 skip NEW
    move[1:, 0], move[0, 1:] = 1, 2
    for i in range(1, n + 1):  # chains are short (a dozen points): plain loops are fine
        for j in range(1, m + 1):
            c = cost[i - 1, j - 1]
            options = (D[i - 1, j - 1] + c if c <= _MAX_COST else np.inf, D[i - 1, j] + _GAP, D[i, j - 1] + _GAP)
            move[i, j] = int(np.argmin(options))
            D[i, j] = options[move[i, j]]
    pairs, i, j = [], n, m
    while i > 0 or j > 0:
        mv = move[i, j]
        if mv == 0:
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif mv == 1:
            i -= 1
        else:
            j -= 1
    return pairs[::-1]


def _length(local: np.ndarray, chain: list[int]) -> float:
    """Median length along a chain of places (metres)."""
    if len(chain) < 2:
        return 0.0
    return float(np.median(np.linalg.norm(local[:, chain[1:]] - local[:, chain[:-1]], axis=-1), axis=0).sum())


class _Side:
    """One version's chains of places for the geometry matching."""

    def __init__(self, version: Version, local: np.ndarray, rep: np.ndarray):
        lm, par = version.poses.landmarks, version.poses.parents
        self.local = local
        self.chains = {e: _places(par, rep, lm[e]) for e in _END_LANDMARKS}
        self.root = self.chains["head"][0]
        self.junction = {"root": self.root,
                         "legs": _common(self.chains["ltoes"], self.chains["rtoes"]),
                         "arms": _common(self.chains["lhand"], self.chains["rhand"])}
        # Leg length (legs' junction to the ball of the foot): the scale between the versions.
        legs = []
        for foot in ("lfoot", "rfoot"):
            chain = _places(par, rep, lm[foot])
            legs.append(_length(local, chain[chain.index(self.junction["legs"]):]
                                if self.junction["legs"] in chain else chain))
        self.size = max(float(np.mean(legs)), 1e-3)


def _pair_chain(o: _Side, n: _Side, oc: list[int], nc: list[int], o_start: int, n_start: int, pairs: dict) -> None:
    """Pair the unpaired places of two chains (after their paired starts) by their paths
    relative to the start, NEW scaled to OLD's leg length."""
    taken = set(pairs.values())
    oc = [p for p in oc if p not in pairs]
    nc = [p for p in nc if p not in taken]
    if not oc or not nc:
        return
    d_o = o.local[:, oc] - o.local[:, [o_start]]
    d_n = (n.local[:, nc] - n.local[:, [n_start]]) * (o.size / n.size)
    cost = np.linalg.norm(d_o[:, :, None] - d_n[:, None, :], axis=-1).mean(axis=0) / o.size
    for i, j in _align(cost):
        pairs[oc[i]] = nc[j]


def _by_geometry(old: Version, new: Version, old_local: np.ndarray, new_local: np.ndarray,
                 old_rep: np.ndarray, new_rep: np.ndarray) -> dict:
    o, n = _Side(old, old_local, old_rep), _Side(new, new_local, new_rep)
    pairs = {o.root: n.root}
    # A junction is paired by role where it is a place apart from the root in both versions
    # or in neither (a pelvis bone in one version only leaves the legs' junction unpaired).
    pinned = {"root"} | {r for r in ("legs", "arms")
                         if (o.junction[r] == o.root) == (n.junction[r] == n.root)}
    for role, end in (("arms", "lhand"), ("legs", "ltoes")):  # the spine, the pelvis
        if role in pinned and o.junction[role] != o.root:
            pairs[o.junction[role]] = n.junction[role]
            oc, nc = o.chains[end], n.chains[end]
            _pair_chain(o, n, oc[1:oc.index(o.junction[role])], nc[1:nc.index(n.junction[role])],
                        o.root, n.root, pairs)
    for end, role in (("ltoes", "legs"), ("rtoes", "legs"), ("lhand", "arms"), ("rhand", "arms"), ("head", "arms")):
        oc, nc = o.chains[end], n.chains[end]
        if not (role in pinned and o.junction[role] in oc and n.junction[role] in nc):
            role = "root"
        _pair_chain(o, n, _after(oc, o.junction[role]), _after(nc, n.junction[role]),
                    o.junction[role], n.junction[role], pairs)
    return pairs


# --- putting it together ---------------------------------------------------------------


def _method(old: Version, new: Version, old_body: np.ndarray) -> str:
    if old.clip.skeleton.convention != new.clip.skeleton.convention:
        return "geometry"
    names = set(new.poses.names)
    loose = {_norm(n) for n in new.poses.names}
    idx = np.flatnonzero(old_body)
    named = sum(1 for a in idx if old.poses.names[a] in names or _norm(old.poses.names[a]) in loose)
    if idx.size and named / idx.size >= _NAME_SHARE:
        return "names"
    same_tree = (len(old.poses.parents) == len(new.poses.parents)
                 and np.array_equal(old.poses.parents, new.poses.parents))
    return "structure" if same_tree else "geometry"


def match_points(old: Version, new: Version, old_local: np.ndarray, new_local: np.ndarray) -> Correspondence:
    """The :class:`Correspondence` of OLD's and NEW's body points.

    ``old_local``, ``new_local`` : (T, P, 3) and (T, Q, 3) float64, metres — each version's
    root-relative, facing-free positions at the same moments (a sample is enough).
    """
    old_body, new_body = _body(old), _body(new)
    old_rep = representatives(old_local, old.poses.parents)
    new_rep = representatives(new_local, new.poses.parents)
    method = _method(old, new, old_body)
    if method == "geometry":
        pairs = _by_geometry(old, new, old_local, new_local, old_rep, new_rep)
    else:
        pairs = _by_names(old, new, old_body) if method == "names" else {}
        pairs[int(old.poses.landmarks["root"])] = int(new.poses.landmarks["root"])
        before = len(pairs)
        pairs = _by_structure(old, new, old_body, pairs)
        if method == "names" and len(pairs) > before:
            method = "structure"
        if not any(old.poses.names[a] != new.poses.names[b] for a, b in pairs.items()):
            method = "names"
    # Only places of their own, inside both bodies.
    pairs = {a: b for a, b in pairs.items() if old_body[a] and old_rep[a] == a and new_rep[b] == b}
    olds = np.array(sorted(pairs), dtype=np.int64)
    news = np.array([pairs[a] for a in olds], dtype=np.int64)
    slot = {int(a): k for k, a in enumerate(olds)}
    parent = np.full(olds.size, -1, dtype=np.int64)
    for k, a in enumerate(olds):
        up = _ancestors(old.poses.parents, int(a))[1:]
        parent[k] = next((slot[u] for u in up if u in slot), -1)
    parts_all = body_parts(old.poses.parents, old.poses.landmarks, len(old.poses.names))
    o_names, n_names = old.poses.names, new.poses.names
    matched_new = set(int(b) for b in news)
    removed = tuple(o_names[a] for a in np.flatnonzero(old_body) if old_rep[a] == a and int(a) not in pairs)
    added = tuple(n_names[b] for b in np.flatnonzero(new_body) if new_rep[b] == b and int(b) not in matched_new)
    renamed = tuple((o_names[a], n_names[b]) for a, b in zip(olds, news) if o_names[a] != n_names[b])
    return Correspondence(old=olds, new=news, parent=parent, part=tuple(parts_all[a] for a in olds),
                          method=method, renamed=renamed, removed=removed, added=added)
