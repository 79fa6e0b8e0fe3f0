"""Which skeleton point is each landmark the 17 features need.

The features (SPEC §2) speak CMU/ASF: a bone name means the bone's **end**
away from the root. A BVH joint is where a bone **starts**, so the BVH point for
SPEC's ``lfoot`` (end of the foot bone) is the joint *after* ``LeftFoot``, and
``ltoes`` is the toe joint's End Site. We therefore map *points*, never names.

A rule is an ordered tuple of candidate *point specs*; the first one present in
the skeleton wins. A spec is

``Name``          the point called Name (matched exactly, else ignoring case,
                  ``_ - . space`` and any ``prefix:`` such as ``mixamorig:``);
``Name/end``      Name's End Site (the BVH reader names it ``Name_end``);
``Name/next``     Name's first child in file order (the joint after Name);
``Name/tip``      follow first children from Name down to a leaf;
``Name/parent``   the point Name hangs from.

Built-in families (chosen automatically by name matching) cover CMU ASF bones,
BVH files that reuse the ASF names at bone starts (IMUSim's ``16_15.bvh``), the
CMU BVH conversions (``Hips``, ``LeftUpLeg``, ``LeftToeBase`` ...) and Mixamo
(``mixamorig:`` prefix). These names are only a fast path: any other humanoid
tree is resolved from its shape by :mod:`kaihara_kf.io.rig`, and a TOML file
(``examples/mapping.example.toml``, :func:`load_mapping`) overrides either.

This module imports numpy only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..errors import MappingError
from ..model import LANDMARKS
from .rig import body_mask, resolve_rig

__all__ = [
    "FAMILIES",
    "UserMapping",
    "MappingResult",
    "normalise",
    "resolve",
    "choose",
    "resolve_landmarks",
    "load_mapping",
    "parse_mapping",
    "as_user_mapping",
    "landmarks_for_asf",
    "landmarks_for_bvh",
]

Rules = Mapping[str, Sequence[str]]

# CMU ASF: every point but the root is the END of the bone it is named after.
_CMU_ASF: dict[str, tuple[str, ...]] = {
    "root": ("root",),
    "head": ("head", "upperneck/next"),
    "lhand": ("lhand", "lwrist/next", "lwrist"),
    "rhand": ("rhand", "rwrist/next", "rwrist"),
    "lfoot": ("lfoot", "ltibia/next"),
    "rfoot": ("rfoot", "rtibia/next"),
    "ltoes": ("ltoes", "lfoot/next", "lfoot"),
    "rtoes": ("rtoes", "rfoot/next", "rfoot"),
    "lclavicle": ("lclavicle", "lhumerus/parent"),
    "rclavicle": ("rclavicle", "rhumerus/parent"),
    "thorax": ("thorax", "lowerneck/parent", "lclavicle/parent"),
    "thorax_start": ("thorax/parent",),
    "lhipjoint": ("lhipjoint", "lfemur/parent"),
    "rhipjoint": ("rhipjoint", "rfemur/parent"),
}

# BVH joints named after the ASF bones (IMUSim 16_15.bvh): each name sits at its
# bone's START, so the end of bone B is the joint of B's child.
_CMU_ASF_JOINTS: dict[str, tuple[str, ...]] = {
    "root": ("root", "hip", "hips"),
    "head": ("head/end", "head/tip", "head"),
    "lhand": ("lfingers", "lhand/next", "lhand/end", "lhand"),
    "rhand": ("rfingers", "rhand/next", "rhand/end", "rhand"),
    "lfoot": ("ltoes", "lfoot/next", "lfoot/end"),
    "rfoot": ("rtoes", "rfoot/next", "rfoot/end"),
    "ltoes": ("ltoes/end", "ltoes/tip", "ltoes"),
    "rtoes": ("rtoes/end", "rtoes/tip", "rtoes"),
    "lclavicle": ("lhumerus", "lclavicle/next"),
    "rclavicle": ("rhumerus", "rclavicle/next"),
    "thorax": ("lowerneck", "lclavicle", "thorax/next"),
    "thorax_start": ("thorax", "lowerneck/parent"),
    "lhipjoint": ("lfemur", "lhipjoint/next"),
    "rhipjoint": ("rfemur", "rhipjoint/next"),
}

# CMU BVH conversions (cgspeed-style names). Joint = start of the ASF bone:
# LeftUpLeg = end of lhipjoint, LeftToeBase = end of lfoot, LeftArm = end of
# lclavicle, LeftHand = wrist (end of lradius), LeftFingerBase = end of lwrist,
# LeftHandIndex1 = end of ASF lhand, Neck = end of thorax.
_CMU_BVH: dict[str, tuple[str, ...]] = {
    "root": ("Hips",),
    "head": ("Head/end", "HeadTop_End", "Head/tip", "Head"),
    "lhand": ("LeftHandIndex1", "LeftFingerBase/next", "LeftHandMiddle1", "LeftHand/end", "LeftHand/next"),
    "rhand": ("RightHandIndex1", "RightFingerBase/next", "RightHandMiddle1", "RightHand/end", "RightHand/next"),
    "lfoot": ("LeftToeBase", "LeftToe", "LeftFoot/next", "LeftFoot/end"),
    "rfoot": ("RightToeBase", "RightToe", "RightFoot/next", "RightFoot/end"),
    "ltoes": ("LeftToeBase/end", "LeftToe/end", "LeftToeBase/tip", "LeftToe/tip", "LeftFoot/tip"),
    "rtoes": ("RightToeBase/end", "RightToe/end", "RightToeBase/tip", "RightToe/tip", "RightFoot/tip"),
    "lclavicle": ("LeftArm", "LeftShoulder/next"),
    "rclavicle": ("RightArm", "RightShoulder/next"),
    "thorax": ("Neck", "LeftShoulder", "Neck1/parent"),
    "thorax_start": ("Neck/parent", "LeftShoulder/parent"),
    "lhipjoint": ("LeftUpLeg",),
    "rhipjoint": ("RightUpLeg",),
}

# Mixamo: no hip-joint bone (LeftUpLeg hangs off Hips: it IS the hip joint),
# Spine/Spine1/Spine2, HeadTop_End, LeftToe_End, five fingers per hand. The end
# of the hand bone is the knuckle row: LeftHandMiddle1.
_MIXAMO: dict[str, tuple[str, ...]] = {
    "root": ("Hips",),
    "head": ("HeadTop_End", "Head/end", "Head/tip", "Head"),
    "lhand": ("LeftHandMiddle1", "LeftHandIndex1", "LeftHandRing1", "LeftHand/end"),
    "rhand": ("RightHandMiddle1", "RightHandIndex1", "RightHandRing1", "RightHand/end"),
    "lfoot": ("LeftToeBase", "LeftFoot/next", "LeftFoot/end"),
    "rfoot": ("RightToeBase", "RightFoot/next", "RightFoot/end"),
    "ltoes": ("LeftToe_End", "LeftToeBase/end", "LeftToeBase/tip", "LeftFoot/tip"),
    "rtoes": ("RightToe_End", "RightToeBase/end", "RightToeBase/tip", "RightFoot/tip"),
    "lclavicle": ("LeftArm", "LeftShoulder/next"),
    "rclavicle": ("RightArm", "RightShoulder/next"),
    "thorax": ("Neck", "LeftShoulder"),
    "thorax_start": ("Neck/parent", "LeftShoulder/parent"),
    "lhipjoint": ("LeftUpLeg",),
    "rhipjoint": ("RightUpLeg",),
}

#: family -> (description, signature names that must all be present, rules).
#: Auto-detection tries them in this order; BVH files never get ``cmu-asf``.
FAMILIES: dict[str, tuple[str, tuple[str, ...], Rules]] = {
    "mixamo": ("Mixamo names", ("Hips", "LeftUpLeg", "Spine2", "LeftHand"), _MIXAMO),
    "cmu-asf-joints": ("CMU ASF names at BVH joints",
                       ("root", "lfemur", "ltibia", "lhumerus", "lradius"), _CMU_ASF_JOINTS),
    "cmu-bvh": ("CMU BVH conversion", ("Hips", "LeftUpLeg", "LeftFoot", "LeftHand"), _CMU_BVH),
    "cmu-asf": ("CMU ASF", ("root", "lfemur", "ltibia", "lhumerus"), _CMU_ASF),
}

_BVH_FAMILIES = ("mixamo", "cmu-asf-joints", "cmu-bvh")
_SUFFIXES = ("end", "next", "tip", "parent")


def normalise(name: str) -> str:
    """Name key for loose matching: drop ``prefix:``, case and ``_-. `` separators."""
    base = name.rsplit(":", 1)[-1]
    return re.sub(r"[\s_\-.]+", "", base).lower()


@dataclass(frozen=True)
class UserMapping:
    """A parsed mapping file; every field optional."""

    path: str
    landmarks: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    family: str | None = None
    unit: str | float | None = None
    up: str | None = None


@dataclass(frozen=True)
class MappingResult:
    """Resolved landmarks; ``body`` (P,) bool marks the drawn body, ``notes`` the stand-ins made."""

    landmarks: dict[str, int]
    family: str  # family key, 'user' or 'structure'
    description: str
    notes: tuple[str, ...] = ()
    body: np.ndarray | None = None


class _Index:
    """Name lookup plus tree navigation over (names, parents)."""

    def __init__(self, names: Sequence[str], parents: Sequence[int]):
        self.names = tuple(names)
        self.parents = np.asarray(parents, dtype=np.int64)
        self.exact = {n: i for i, n in enumerate(self.names)}
        loose: dict[str, list[int]] = {}
        for i, n in enumerate(self.names):
            loose.setdefault(normalise(n), []).append(i)
        self.loose = loose
        self.children: list[list[int]] = [[] for _ in self.names]
        for i, p in enumerate(self.parents):
            if p >= 0:
                self.children[int(p)].append(i)

    def find(self, name: str) -> int | None:
        if name in self.exact:
            return self.exact[name]
        hits = self.loose.get(normalise(name), [])
        return hits[0] if len(hits) == 1 else None

    def spec(self, spec: str) -> int | None:
        base, _, suffix = spec.rpartition("/")
        if not base or suffix not in _SUFFIXES:
            return self.find(spec)
        i = self.find(base)
        if i is None:
            return None
        if suffix == "parent":
            p = int(self.parents[i])
            return p if p >= 0 else None
        if suffix == "end":
            # The BVH reader names End Sites '<joint>_end' (numbered when several).
            for c in self.children[i]:
                if not self.children[c] and self.names[c].startswith(self.names[i] + "_end"):
                    return c
            return None
        if suffix == "next":
            return self.children[i][0] if self.children[i] else None
        while self.children[i]:  # tip
            i = self.children[i][0]
        return i


def resolve(names, parents, rules: Rules, rest: np.ndarray | None = None):
    """Resolve each landmark's candidate specs; returns ``(landmarks, missing)``.

    ``rest`` ((P, 3) rest positions) lets a zero-length thorax be lengthened:
    when ``thorax_start`` coincides with ``thorax`` (a converter that dropped the
    thorax bone) its ancestors are tried until the two points differ, so the
    raised/lowered plane (features 10, 11) keeps a direction.
    """
    idx = _Index(names, parents)
    found: dict[str, int] = {}
    missing: list[str] = []
    for lm in LANDMARKS:
        hit = None
        for spec in rules.get(lm, ()):
            hit = idx.spec(spec)
            if hit is not None:
                break
        if hit is None:
            missing.append(lm)
        else:
            found[lm] = hit
    if rest is not None and "thorax" in found and "thorax_start" in found:
        rest = np.asarray(rest, dtype=np.float64)
        scale = float(np.ptp(rest, axis=0).max()) or 1.0
        t, s = found["thorax"], found["thorax_start"]
        while np.linalg.norm(rest[t] - rest[s]) <= 1e-6 * scale and idx.parents[s] >= 0:
            s = int(idx.parents[s])
        found["thorax_start"] = s
    return found, missing


def _has_signature(idx: _Index, signature: Sequence[str]) -> bool:
    return all(idx.find(n) is not None for n in signature)


def choose(names, parents, rest=None, families: Sequence[str] = _BVH_FAMILIES) -> MappingResult:
    """The first family whose signature names are present and which resolves every
    landmark; raises :class:`MappingError` when none does (callers then ask the
    structural resolver, :mod:`kaihara_kf.io.rig`)."""
    idx = _Index(names, parents)
    for key in families:
        desc, signature, rules = FAMILIES[key]
        found, missing = resolve(names, parents, rules, rest)
        if not missing and _has_signature(idx, signature):
            return MappingResult(found, key, desc, notes=_stand_ins(found), body=body_mask(parents, found))
    raise MappingError(None, None, "no built-in naming family matches")


def _stand_ins(found: Mapping[str, int]) -> tuple[str, ...]:
    """Notes for landmarks a named rig fills with another point (walk01.bvh has no toes)."""
    return tuple(f"{side} leg: no toe joint: {side[0]}toes = {side[0]}foot" for side in ("left", "right")
                 if found[side[0] + "toes"] == found[side[0] + "foot"])


def _structural(names, parents, rest, poses) -> MappingResult:
    """The resolver over the tree's shape (:func:`kaihara_kf.io.rig.resolve_rig`)."""
    if rest is None:
        raise MappingError(None, None, "could not find the body's landmarks: no rest pose to read the "
                                       "skeleton's shape from; give a landmark mapping file", option="mapping")
    rig = resolve_rig(names, parents, rest, poses)
    how = {"names": "sides from names", "geometry": "sides from the pose",
           "default": "sides guessed"}[rig.sides]
    return MappingResult(dict(rig.landmarks), "structure", f"the skeleton's shape ({how})",
                         notes=rig.notes, body=rig.body)


def resolve_landmarks(names, parents, rest=None, *, user: UserMapping | None = None, source=None,
                      families: Sequence[str] = _BVH_FAMILIES, poses=None) -> MappingResult:
    """Landmarks of any skeleton: a user mapping over a built-in family or the structural resolver.

    Without a mapping file: the first matching name family (fast path), else the
    resolver (:mod:`kaihara_kf.io.rig`). With one, its ``[landmarks]`` entries win
    and any landmark it leaves out comes from its ``family``, a matching family,
    or the resolver. ``rest`` (P, 3) and ``poses`` (K, P, 3) are file-unit
    positions the resolver reads the shape from. Errors name ``source``.
    """
    try:
        if user is None:
            try:
                return choose(names, parents, rest, families)
            except MappingError:
                return _structural(names, parents, rest, poses)
        idx = _Index(names, parents)
        for lm, specs in user.landmarks.items():
            if all(idx.spec(s) is None for s in specs):
                shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
                raise MappingError(user.path, None, f"landmark '{lm}' = {list(specs)}: no such point "
                                   f"in the skeleton (points: {shown})")
        bases: list[str | None]
        if user.family is not None:
            bases = [user.family]
        elif len(user.landmarks) < len(LANDMARKS):
            # The file's landmarks over the first built-in family that fills the rest.
            bases = [k for k in families if _has_signature(idx, FAMILIES[k][1])] or list(families)
        else:
            bases = [None]
        best: tuple | None = None
        for key in bases:
            base_rules = dict(FAMILIES[key][2]) if key else {}
            found, missing = resolve(names, parents, {**base_rules, **user.landmarks}, rest)
            if best is None or len(missing) < len(best[2]):
                best = (key, found, missing)
            if not missing:
                break
        assert best is not None  # bases is never empty: the loop ran
        key, found, missing = best
        desc = f"user mapping over {FAMILIES[key][0]}" if key else "user mapping"
        notes: tuple = ()
        if missing and user.family is None:
            try:
                rig = _structural(names, parents, rest, poses)
            except MappingError:
                rig = None
            if rig is not None:
                found = {**{k: rig.landmarks[k] for k in missing}, **found}
                desc = "user mapping over the skeleton's shape"
                missing, notes = [], rig.notes
        if missing:
            raise MappingError(user.path, None, f"mapping leaves landmark(s) {', '.join(missing)} "
                               f"unresolved; add them under [landmarks]")
        found = {k: found[k] for k in LANDMARKS}
        return MappingResult(found, "user", desc, notes=notes, body=body_mask(parents, found))
    except MappingError as exc:
        if exc.path is None and source is not None:
            raise MappingError(source, None, exc.detail, option=exc.option) from None
        raise


def landmarks_for_asf(names, parents, rest=None, user: UserMapping | None = None,
                      source: str | None = None) -> MappingResult:
    """Landmarks of an ASF skeleton (points = bone ends): CMU bone names, else the shape."""
    return resolve_landmarks(names, parents, rest, user=user, source=source, families=("cmu-asf",))


def landmarks_for_bvh(names, parents, rest=None, user: UserMapping | None = None,
                      source: str | None = None, poses=None) -> MappingResult:
    """Landmarks of a BVH skeleton: the user's mapping, a built-in family, or the shape."""
    return resolve_landmarks(names, parents, rest, user=user, source=source, families=_BVH_FAMILIES,
                             poses=poses)


def load_mapping(path) -> UserMapping:
    """Read and parse a TOML mapping file (format: ``examples/mapping.example.toml``).

    Keys: ``family`` (a built-in family to start from), ``unit``, ``up`` and a
    ``[landmarks]`` table of landmark = "spec" or ["spec", ...] (first found wins).
    """
    from ..errors import UsageError
    from ._text import read_bounded  # regular files only: a FIFO given as a mapping must not block

    p = Path(path)
    try:
        raw = read_bounded(p, "mapping", error=MappingError)
    except UsageError as exc:  # missing, or a FIFO, device or directory
        raise MappingError(p, None, f"cannot read mapping file: {str(exc).split(': ', 1)[-1]}") from None
    return parse_mapping(raw, str(p))


def as_user_mapping(value) -> UserMapping | None:
    """What a reader's ``mapping`` option may hold, as a :class:`UserMapping`.

    None; a parsed :class:`UserMapping` (the archive parses the file once on the
    client and ships it, so a worker never opens a path of the client's machine);
    or a path, read here (the command line's ``--mapping``).
    """
    if value is None or isinstance(value, UserMapping):
        return value
    return load_mapping(value)


def parse_mapping(raw: bytes, name: str) -> UserMapping:
    """Parse a mapping file's bytes; ``name`` is how messages name the file (and ``UserMapping.path``)."""
    import tomllib

    p = name
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise MappingError(p, line, "not UTF-8 text; a mapping file is TOML") from None
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        detail = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(exc))
        raise MappingError(p, int(m.group(1)) if m else None, f"invalid TOML: {detail}") from None

    allowed = {"family", "unit", "up", "landmarks"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise MappingError(p, None, f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    family = data.get("family")
    if family is not None and family not in FAMILIES:
        raise MappingError(p, None, f"family '{family}' unknown; one of {', '.join(FAMILIES)}")
    unit = data.get("unit")
    if unit is not None:
        from ..errors import UsageError
        from ..options import parse_unit  # the one unit vocabulary

        try:
            parse_unit(unit, name="unit =")
        except UsageError as exc:
            raise MappingError(p, None, str(exc)) from None
        unit = float(unit) if isinstance(unit, (int, float)) else unit
    up = data.get("up")
    if up is not None and up not in ("y", "z"):
        raise MappingError(p, None, f"up = {up!r}: use 'y' or 'z'")
    table = data.get("landmarks", {})
    if not isinstance(table, dict):
        raise MappingError(p, None, "'landmarks' must be a table: [landmarks] then name = \"point\" lines")
    landmarks: dict[str, tuple[str, ...]] = {}
    for lm, value in table.items():
        if lm not in LANDMARKS:
            raise MappingError(p, None, f"[landmarks] '{lm}' is not a landmark; known: {', '.join(LANDMARKS)}")
        specs = (value,) if isinstance(value, str) else value
        if not isinstance(specs, (list, tuple)) or not specs or not all(isinstance(s, str) and s for s in specs):
            raise MappingError(p, None, f"[landmarks] {lm}: give a point name or a list of point names")
        landmarks[lm] = tuple(specs)
    if not landmarks and family is None:
        raise MappingError(p, None, "mapping has neither 'family' nor a [landmarks] table")
    return UserMapping(path=str(p), landmarks=landmarks, family=family, unit=unit, up=up)
