"""Acclaim skeleton (.asf) reader: a table of section handlers and of bone-field handlers.

Accepts any conforming file, not only CMU's usual layout: ``:units`` (length
unit, deg/rad), each bone's ``axis`` with its order token, ``dof`` lists in any
order and subset (``rx ry rz tx ty tz l``), the root's ``order``/``axis``/
``position``/``orientation``, limits with spaces or ``inf``, ``#`` comments,
commas and parentheses as white space, CRLF or LF, bones with no dof.

What other ASF readers accept is read with one warning: sections the format does not
define (vendor sections; ``:version``, ``:name``, ``:documentation`` and ``:skin`` are
read silently, they do not affect the pose) and unknown keywords in ``:units``,
``:root`` or a bone (vendor fields such as a colour): ignored. A word one letter from a
keyword and shaped like it (``lenght 0.45``, ``axsi 0 0 20 XYZ``) is a typo and stays
an error, as do every missing field, bad number and broken hierarchy.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NoReturn

import numpy as np

from ..errors import AsfError
from ..model import Skeleton
from ..options import METRES_PER_UNIT_RANGE
from ..rotations import euler_to_matrix, normalise_order
from ._text import MAX_ANGLE_DEG, MAX_LENGTH_M, WORD, decode_text, misspelled, numbers, parse_number, read_file
from .mapping import landmarks_for_asf

__all__ = ["read_asf", "parse_asf"]

DOF_TOKENS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_ROOT_ORDER_TOKENS = ("tx", "ty", "tz", "rx", "ry", "rz")
_INCH_M = 0.0254
#: Sections read without a word: they do not change the pose.
_QUIET_SECTIONS = (":version", ":name", ":documentation", ":skin")


def _float(token, path, line, what):
    return parse_number(token, path, line, what, AsfError)


def _order_word(token: str) -> bool:
    return bool(re.fullmatch(r"[xyzXYZ]{1,3}", token))


def _is_word(token: str) -> bool:
    return bool(token) and not numbers([token])


#: Per section, keyword -> whether a line's arguments have its shape (for typos).
_SHAPES = {
    ":units": {"LENGTH": lambda a: len(a) == 1 and numbers(a), "ANGLE": lambda a: len(a) == 1 and _is_word(a[0]),
               "MASS": lambda a: len(a) == 1 and numbers(a)},
    ":root": {"ORDER": lambda a: bool(a) and all(t.lower() in _ROOT_ORDER_TOKENS for t in a),
              "AXIS": lambda a: len(a) == 1 and _order_word(a[0]),
              "POSITION": lambda a: len(a) == 3 and numbers(a),
              "ORIENTATION": lambda a: len(a) == 3 and numbers(a)},
    ":bonedata": {"BEGIN": lambda a: not a, "END": lambda a: not a, "ID": lambda a: len(a) == 1 and numbers(a),
                  "NAME": lambda a: len(a) == 1, "DIRECTION": lambda a: len(a) == 3 and numbers(a),
                  "LENGTH": lambda a: len(a) == 1 and numbers(a),
                  "AXIS": lambda a: len(a) == 4 and numbers(a[:3]) and _order_word(a[3]),
                  "DOF": lambda a: bool(a) and all(t.lower() in DOF_TOKENS for t in a),
                  "LIMITS": lambda a: bool(a) and numbers(a)},
}


@dataclass
class _Bone:
    name: str
    line: int
    direction: tuple = (0.0, 0.0, 0.0)
    length: float = 0.0
    axis: tuple = (0.0, 0.0, 0.0)
    axis_order: str = "XYZ"
    dof: tuple = ()
    has_direction: bool = False
    has_length: bool = False
    length_line: int = 0


def _asf_lines(text: str):
    """Yield (line_number, tokens) with comments, commas and parentheses removed."""
    # Only CR and LF end lines: str.splitlines would also split at a Latin-1 0x85 (NEL).
    for number, raw in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=1):
        body = raw.split("#", 1)[0].replace(",", " ").replace("(", " ").replace(")", " ")
        tokens = body.split()
        if tokens:
            yield number, tokens


def read_asf(path, mapping=None) -> Skeleton:
    """Read an Acclaim skeleton file into a :class:`Skeleton` (convention ``'asf'``).

    ``mapping``: a :class:`~kaihara_kf.io.mapping.UserMapping` (``--mapping``) over
    the CMU bone names and the structural resolver.
    """
    return parse_asf(read_file(path, AsfError, what="skeleton file"), str(path), mapping=mapping)


def parse_asf(data: bytes, name: str = "<asf>", mapping=None, warnings: list | None = None) -> Skeleton:
    """Parse Acclaim skeleton bytes; ``name`` is the file name errors and ``source`` carry.

    ``warnings``: a list the findings are appended to (one line each, file name first).
    """
    parser = _AsfParser(name)
    for number, tokens in _asf_lines(decode_text(name, data, AsfError, "ASF")):
        parser.line(number, tokens)
    skeleton = parser.finish(mapping)
    if warnings is not None:
        warnings.extend(parser.findings())
    return skeleton


class _AsfParser:
    """The state of one ASF parse: the section, the bone being read, what was found."""

    def __init__(self, path):
        self.path = path
        self.length_unit, self.angle_scale = 1.0, np.pi / 180.0
        self.root_order, self.root_axis = _ROOT_ORDER_TOKENS, "XYZ"
        self.root_position, self.root_orientation = np.zeros(3), np.zeros(3)
        self.bones: dict[str, _Bone] = {}
        self.children: dict[str, list[str]] = {}
        self.child_line: dict[str, int] = {}
        self.section: str | None = None
        self.bone: _Bone | None = None
        self.in_limits = False  # the bone's last field was limits: continuation lines follow
        self.seen: set[str] = set()
        self.started = False
        self.ignored: dict[tuple, list] = {}  # (section, word) -> [first line, count]

    def fail(self, line: int | None, detail: str) -> NoReturn:
        raise AsfError(self.path, line, detail)

    def line(self, number, tokens) -> None:
        head = tokens[0]
        if not self.started:
            self.started = True
            if not head.startswith(":"):
                self.fail(number, f"not an ASF skeleton: expected a ':' keyword such as ':version', got '{head[:40]}'")
        if head.startswith(":"):
            if self.bone is not None:
                self.fail(number, f"bone '{self.bone.name}' has no 'end' before {head}")
            self.section = head.lower()
            self.seen.add(self.section)
            self.in_limits = False
            if self.section not in _SECTIONS and self.section not in _QUIET_SECTIONS:
                self.ignore(number, head)
            if self.section != ":units" or len(tokens) == 1:
                return
            tokens, head = tokens[1:], tokens[1]  # tolerate ':units length 0.45' on one line
        handler = _SECTIONS.get(self.section or "")
        if handler is not None:
            handler(self, number, tokens, head.lower())

    def ignore(self, number, word) -> None:
        seen = self.ignored.setdefault((self.section, word[:40]), [number, 0])
        seen[1] += 1

    def unknown(self, number, tokens, what: str) -> None:
        """An unknown keyword: a typo of a known one is an error, a vendor word is ignored."""
        word = tokens[0]
        if not WORD.match(word):
            self.fail(number, f"unknown {what} '{word[:40]}'")
        typo = misspelled(word, tokens[1:], _SHAPES.get(self.section or "", {}))
        if typo is not None:
            self.fail(number, f"unknown {what} '{word[:40]}' (a misspelled {typo.lower()}?)")
        self.ignore(number, word)

    def findings(self) -> list[str]:
        if not self.ignored:
            return []
        base = str(self.path).replace("\\", "/").rsplit("/", 1)[-1]
        found = sorted((first, section, word, count) for (section, word), (first, count) in self.ignored.items())
        total = sum(f[3] for f in found)
        shown = ", ".join(f"'{w}'" if w.startswith(":") else f"'{w}' in {s}" for _, s, w, _ in found[:4])
        more = f" and {len(found) - 4} more" if len(found) > 4 else ""
        return [f"{base}: line {found[0][0]}: unknown section or keyword {shown}{more} ignored "
                f"({total} line{'s' if total > 1 else ''}), as other ASF readers do"]

    # --- sections ----------------------------------------------------------------------

    def units(self, number, tokens, key):
        if key not in ("length", "angle", "mass"):
            return self.unknown(number, tokens, ":units key")
        if len(tokens) < 2:
            self.fail(number, f":units '{tokens[0]}' needs a value")
        if key == "length":
            self.length_unit = _float(tokens[1], self.path, number, ":units length")
            lo, hi = (_INCH_M / m for m in reversed(METRES_PER_UNIT_RANGE))
            if not lo <= self.length_unit <= hi:
                self.fail(number, f":units length must be from {lo:g} to {hi:g} (units per inch), got {tokens[1]}")
        elif key == "angle":
            unit = tokens[1].lower()
            if unit not in ("deg", "degree", "degrees", "rad", "radian", "radians"):
                self.fail(number, f":units angle must be 'deg' or 'rad', got '{tokens[1]}'")
            self.angle_scale = 1.0 if unit.startswith("rad") else np.pi / 180.0
        # mass does not affect positions

    def root(self, number, tokens, key):
        if key == "order":
            order = tuple(t.lower() for t in tokens[1:])
            if any(t not in _ROOT_ORDER_TOKENS for t in order) or len(set(order)) != len(order):
                self.fail(number, f"root order has unknown or repeated tokens: {' '.join(tokens[1:])}")
            self.root_order = order
        elif key == "axis":
            if len(tokens) != 2:
                self.fail(number, "root axis needs one order token such as XYZ")
            self.root_axis = self.order(tokens[1], number, "root axis order")
        elif key in ("position", "orientation"):
            if len(tokens) != 4:
                self.fail(number, f"root {key} expects 3 values, got {len(tokens) - 1}")
            vec = np.array([_float(t, self.path, number, f"root {key}") for t in tokens[1:]])
            if key == "position":
                self.root_position = vec
            else:
                self.root_orientation = vec
        else:
            self.unknown(number, tokens, ":root field")

    def order(self, token, number, what) -> str:
        try:
            order = normalise_order(token)
        except ValueError:
            self.fail(number, f"unknown rotation order '{token}' (use e.g. XYZ)")
        if len(order) != 3:
            self.fail(number, f"{what} '{token}' must name all three axes")
        return order

    def bonedata(self, number, tokens, key):
        if key == "begin":
            self.bone, self.in_limits = _Bone(name="", line=number), False
            return
        if self.bone is None:
            self.fail(number, f"'{tokens[0]}' outside a begin/end bone block")
        if key == "end":
            return self.end_bone(self.bone)
        handler = _BONE_FIELDS.get(key)
        if handler is not None:
            self.in_limits = key == "limits"
            handler(self, self.bone, number, tokens)
        elif self.in_limits and _looks_like_limit(tokens):
            _check_limits(tokens, self.path, number)  # continuation lines of limits
        else:
            self.in_limits = False
            self.unknown(number, tokens, "bone field")

    def end_bone(self, bone: _Bone) -> None:
        if not bone.name:
            self.fail(bone.line, "bone block has no name")
        if not bone.has_direction or not bone.has_length:
            self.fail(bone.line, f"bone '{bone.name}' has no {'direction' if not bone.has_direction else 'length'}")
        if bone.name in self.bones or bone.name == "root":
            self.fail(bone.line, f"bone '{bone.name}' is defined twice")
        self.bones[bone.name] = bone
        self.bone = None

    def hierarchy(self, number, tokens, key):
        if key in ("begin", "end"):
            return
        parent = tokens[0]
        for child in tokens[1:]:
            if child in self.child_line:
                self.fail(number, f"bone '{child}' has two parents in :hierarchy")
            self.child_line[child] = number
            self.children.setdefault(parent, []).append(child)
            if parent != "root" and parent not in self.bones:
                self.fail(number, f":hierarchy names unknown bone '{parent}'")
            if child not in self.bones:
                self.fail(number, f":hierarchy names unknown bone '{child}'")

    # --- the end -----------------------------------------------------------------------

    def finish(self, mapping) -> Skeleton:
        path = self.path
        if self.bone is not None:
            self.fail(self.bone.line, f"file ends inside bone '{self.bone.name or '?'}' (truncated?)")
        if ":bonedata" not in self.seen:
            self.fail(None, "no :bonedata section")
        if ":hierarchy" not in self.seen or not self.children:
            self.fail(None, "no :hierarchy section (truncated?)")
        if "root" not in self.children:
            self.fail(None, ":hierarchy does not start at 'root'")
        to_m = _INCH_M / self.length_unit
        for b in self.bones.values():
            if b.length * to_m > MAX_LENGTH_M:
                self.fail(b.length_line, f"bone '{b.name}': length {b.length:g} is {b.length * to_m:.3g} m; "
                                         f"the file is corrupt or its :units wrong")
        if np.abs(self.root_position).max() * to_m > MAX_LENGTH_M:
            self.fail(None, f"root position {' '.join(f'{v:g}' for v in self.root_position)} is over "
                            f"{MAX_LENGTH_M:g} m from the origin; the file is corrupt")
        return _build_skeleton(path, self.bones, self.children, self.child_line, self.length_unit,
                               self.angle_scale, self.root_order, self.root_axis, self.root_position,
                               self.root_orientation, mapping)


# --- bone fields: (parser, bone, line, tokens) ----------------------------------------------

def _bone_id(p, bone, number, tokens):
    pass  # numbering only; bones are known by name


def _bone_name(p, bone, number, tokens):
    if len(tokens) != 2:
        p.fail(number, "bone name must be one word")
    bone.name = tokens[1]


def _bone_direction(p, bone, number, tokens):
    if len(tokens) != 4:
        p.fail(number, f"direction expects 3 values, got {len(tokens) - 1}")
    bone.direction = tuple(_float(t, p.path, number, "direction") for t in tokens[1:])
    bone.has_direction = True


def _bone_length(p, bone, number, tokens):
    if len(tokens) != 2:
        p.fail(number, f"length expects 1 value, got {len(tokens) - 1}")
    bone.length = _float(tokens[1], p.path, number, "length")
    if bone.length < 0:
        p.fail(number, f"length must not be negative, got {tokens[1]}")
    bone.has_length, bone.length_line = True, number


def _bone_axis(p, bone, number, tokens):
    if len(tokens) != 5:
        p.fail(number, "axis expects 3 angles and an order token, e.g. 'axis 0 0 20 XYZ'")
    bone.axis = tuple(_float(t, p.path, number, "axis") for t in tokens[1:4])
    if max(map(abs, bone.axis)) * p.angle_scale > MAX_ANGLE_DEG * np.pi / 180.0:
        p.fail(number, f"axis angle over {MAX_ANGLE_DEG:g} degrees; the file is corrupt")
    bone.axis_order = p.order(tokens[4], number, "axis order")


def _bone_dof(p, bone, number, tokens):
    dof = tuple(t.lower() for t in tokens[1:])
    bad = [t for t in dof if t not in DOF_TOKENS]
    if bad:
        p.fail(number, f"unknown dof '{bad[0]}' (expected rx ry rz tx ty tz l)")
    if len(set(dof)) != len(dof):
        p.fail(number, "dof lists a channel twice")
    bone.dof = dof


def _bone_limits(p, bone, number, tokens):
    _check_limits(tokens[1:], p.path, number)


def _bone_mass(p, bone, number, tokens):
    pass  # masses do not affect positions


_BONE_FIELDS = {"id": _bone_id, "name": _bone_name, "direction": _bone_direction, "length": _bone_length,
                "axis": _bone_axis, "dof": _bone_dof, "limits": _bone_limits,
                "bodymass": _bone_mass, "cofmass": _bone_mass}

#: section -> handler; any other section is skipped (with a warning unless it is quiet).
_SECTIONS = {":units": _AsfParser.units, ":root": _AsfParser.root, ":bonedata": _AsfParser.bonedata,
             ":hierarchy": _AsfParser.hierarchy}


_LIMIT_RE = re.compile(r"^[-+]?(inf|infinity|\d|\.\d)", re.I)


def _looks_like_limit(tokens) -> bool:
    return all(_LIMIT_RE.match(t) for t in tokens)


def _check_limits(tokens, path, number) -> None:
    for t in tokens:
        try:
            float(t)  # limits may be inf / -inf; they are not enforced on motion
        except ValueError:
            raise AsfError(path, number, f"limits: '{t}' is not a number") from None


def _unreachable(path, bones, children, child_line, orphans):
    """Why bones are not reached from root: a parent cycle, or no parent at all."""
    parent_of = {child: parent for parent, kids in children.items() for child in kids}
    name = orphans[0]
    chain = [name]
    while name in parent_of:
        name = parent_of[name]
        if name in chain:
            loop = chain[chain.index(name):] + [name]
            shown = " -> ".join(reversed(loop[-8:]))
            return AsfError(path, child_line.get(loop[0]),
                            f":hierarchy has a cycle ({shown}): these bones never reach root; "
                            f"each bone needs one chain of parents up to root")
        chain.append(name)
    more = f" (and {len(orphans) - 1} more)" if len(orphans) > 1 else ""
    return AsfError(path, bones[orphans[0]].line, f"bone '{orphans[0]}'{more} is not in the :hierarchy")


def _build_skeleton(path, bones, children, child_line, length_unit, angle_scale,
                    root_order, root_axis, root_position, root_orientation, mapping=None) -> Skeleton:
    order: list[str] = []
    parent_of: dict[str, str] = {}
    stack = ["root"]
    visited = set()
    while stack:  # depth-first, in :hierarchy order (matches CMU tools' point order)
        name = stack.pop()
        if name in visited:
            raise AsfError(path, None, f":hierarchy has a cycle through '{name}'")
        visited.add(name)
        order.append(name)
        for child in reversed(children.get(name, [])):
            parent_of[child] = name
            stack.append(child)
    orphans = [b for b in bones if b not in visited]
    if orphans:
        raise _unreachable(path, bones, children, child_line, orphans)

    index = {name: i for i, name in enumerate(order)}
    n = len(order)
    parents = np.full(n, -1, dtype=np.int64)
    offsets = np.zeros((n, 3))
    axis_angles = np.zeros((n, 3))
    axis_orders = [root_axis]
    channels = [root_order]
    axis_angles[0] = root_orientation
    for i, name in enumerate(order[1:], start=1):
        b = bones[name]
        parents[i] = index[parent_of[name]]
        direction = np.asarray(b.direction, dtype=np.float64)
        scale = np.abs(direction).max()  # divided out first: squaring 1e300 (or 1e-320) would not survive
        if scale == 0 and b.length > 0:
            raise AsfError(path, b.line, f"bone '{name}' has a zero direction")
        if scale > 0:
            direction = direction / scale
            direction /= np.linalg.norm(direction)
        offsets[i] = direction * b.length
        axis_angles[i] = b.axis
        axis_orders.append(b.axis_order)
        channels.append(b.dof)
    axes = np.empty((n, 3, 3))
    for order_token in set(axis_orders):
        rows = [i for i, o in enumerate(axis_orders) if o == order_token]
        axes[rows] = euler_to_matrix(axis_angles[rows] * angle_scale, order_token)

    # Landmarks through the one mapping path (CMU bone names, else the tree's shape,
    # under a --mapping file when given); rest = bone ends with every rotation zero.
    rest = np.zeros((n, 3))
    rest[0] = root_position
    for i in range(1, n):
        rest[i] = rest[parents[i]] + offsets[i]
    result = landmarks_for_asf(tuple(order), parents, rest, user=mapping, source=str(path))
    landmarks = result.landmarks
    return Skeleton(
        names=tuple(order),
        parents=parents,
        offsets=offsets,
        axes=axes,
        channels=tuple(channels),
        convention="asf",
        length_to_metres=_INCH_M / length_unit,
        angle_to_radians=float(angle_scale),
        up="y",
        root_offset=np.asarray(root_position, dtype=np.float64),
        landmarks=landmarks,
        source=str(path),
        body=result.body,
    )
