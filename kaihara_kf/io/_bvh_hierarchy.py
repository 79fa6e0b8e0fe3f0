"""BVH HIERARCHY section: a table of keyword handlers building the node table.

Each line's first word picks its handler in :data:`_HANDLERS` (``ROOT``/``JOINT``,
``End Site``, braces, ``OFFSET``, ``CHANNELS``). Two things other readers accept are
read with one warning each, not refused:

* a first node written ``JOINT`` instead of ``ROOT`` (Mixamo T-pose exports): it is
  the root;
* lines whose first word is no BVH keyword (a Kinect v2 exporter's ``ROT x y z w``
  after each ``OFFSET``): ignored, as Blender's importer and others ignore them. A BVH
  pose is defined by OFFSETs and CHANNELS alone (a joint's rest frame is its parent's);
  a reader that applied an extra rest rotation would draw every other tool's pose
  differently, so none is applied (``tests/test_bvh_lenient.py`` checks the positions
  equal those of the file without the lines).

Everything that protects the user is still refused with its line: unbalanced braces,
a second skeleton, a missing OFFSET, wrong counts, numbers that are not numbers, and
lines starting with anything but a word (a stray number row, punctuation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NoReturn

from ..errors import BvhError
from ._text import WORD, misspelled, numbers

__all__ = ["Hierarchy", "parse_hierarchy"]

_CHANNEL_TOKENS = {
    "xposition": "tx", "yposition": "ty", "zposition": "tz",
    "xrotation": "rx", "yrotation": "ry", "zrotation": "rz",
}
#: keyword -> whether a line's arguments have its shape: a misspelled keyword with the
#: keyword's arguments ("OFSET 0 -40 0") is a typo to refuse, not a vendor line to skip
#: (Kinect's "ROT x y z w" is one letter from ROOT, but ROOT takes a name, not 4 numbers).
_SHAPES = {
    "OFFSET": lambda args: len(args) == 3 and numbers(args),
    "CHANNELS": lambda args: bool(args) and args[0].isdigit(),
    "ROOT": lambda args: len(args) >= 1 and not numbers(args),
    "JOINT": lambda args: len(args) >= 1 and not numbers(args),
    "MOTION": lambda args: not args,
}


@dataclass
class Hierarchy:
    """The node table as written, plus findings.

    names, parents, offsets (3 floats each, file units), channels ('tx'..'rz'
    tuples), is_end, decl (1-based declaration lines): one entry per node in file
    order. motion_index : 0-based index of the MOTION line. notes : warnings
    (no file name). ignored : the words of the lines ignored, as first written.
    """

    names: list = field(default_factory=list)
    parents: list = field(default_factory=list)
    offsets: list = field(default_factory=list)
    channels: list = field(default_factory=list)
    is_end: list = field(default_factory=list)
    decl: list = field(default_factory=list)
    motion_index: int = -1
    notes: list = field(default_factory=list)
    ignored: tuple = ()


def _floats(tokens, path, line, what):
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        raise BvhError(path, line, f"{what}: expected numbers, got {' '.join(tokens)!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise BvhError(path, line, f"{what}: values must be finite, got {' '.join(tokens)!r}")
    return vals


class _Parser:
    """The state of one HIERARCHY parse (one per call of :func:`parse_hierarchy`)."""

    def __init__(self, path):
        self.path = path
        self.h = Hierarchy()
        self.seen: dict[str, int] = {}
        self.stack: list[int] = []  # open nodes
        self.pending: int | None = None  # declared, waiting for '{'
        self.root_done = False
        self.joint_root: tuple[int, str] | None = None  # (line, name) of a root written JOINT
        self.unknown: dict[str, list] = {}  # upper-case word -> [first line, as written, count]
        self.ignored_in: dict[int, tuple] = {}  # node -> (line, word) of its first ignored line

    def fail(self, line: int | None, detail: str) -> NoReturn:
        raise BvhError(self.path, line, detail)

    def label(self, node) -> str:
        h = self.h
        return f"End Site of {h.names[h.parents[node]]}" if h.is_end[node] else h.names[node]

    def declare(self, name: str, end: bool, line: int, opens: bool) -> None:
        h = self.h
        h.names.append(name)
        h.parents.append(self.stack[-1] if self.stack else -1)
        h.offsets.append(None)
        h.channels.append(())
        h.is_end.append(end)
        h.decl.append(line)
        node = len(h.names) - 1
        if opens:
            self.stack.append(node)
        else:
            self.pending = node

    def open_node(self) -> int | None:
        return self.stack[-1] if self.stack else None

    # --- keyword handlers: (tokens, text, line) ------------------------------------

    def node(self, tokens, text, line):
        kw = tokens[0].upper()
        rest = text[len(tokens[0]):].strip()
        opens = rest.endswith("{")
        name = rest[:-1].strip() if opens else rest
        if not name:
            self.fail(line, f"{tokens[0]} without a name")
        if kw == "JOINT" and not self.stack and not self.root_done:
            self.joint_root = (line, name)  # read as the ROOT, as other readers do
            kw = "ROOT"
        if kw == "ROOT":
            if self.root_done or self.stack:
                self.fail(line, "a second ROOT: only one skeleton per file is supported")
            self.root_done = True
        elif not self.stack:
            self.fail(line, f"JOINT '{name}' outside the ROOT's braces")
        elif self.h.is_end[self.stack[-1]]:
            self.fail(line, f"JOINT '{name}' inside an End Site")
        if name in self.seen:
            self.fail(line, f"duplicate joint name '{name}' (first on line {self.seen[name]}); "
                            f"joint names must be unique")
        self.seen[name] = line
        self.declare(name, False, line, opens)

    def end_site(self, tokens, text, line):
        if len(tokens) < 2 or tokens[1].upper() not in ("SITE", "SITE{"):
            self.fail(line, f"expected 'End Site', found {text[:40]!r}")
        if not self.stack:
            self.fail(line, "End Site outside the ROOT's braces")
        if self.h.is_end[self.stack[-1]]:
            self.fail(line, "End Site inside an End Site")
        self.declare("", True, line, text.endswith("{"))

    def brace_open(self, tokens, text, line):
        self.fail(line, "'{' without a ROOT, JOINT or End Site before it")

    def brace_close(self, tokens, text, line):
        if not self.stack:
            self.fail(line, "unbalanced '}': nothing is open here")
        node = self.stack.pop()
        if self.h.offsets[node] is None:
            kind = "End Site" if self.h.is_end[node] else f"joint '{self.h.names[node]}'"
            ignored = self.ignored_in.get(node)
            hint = f" (the '{ignored[1]}' on line {ignored[0]} is no BVH keyword)" if ignored else ""
            self.fail(line, f"{kind} (line {self.h.decl[node]}) has no OFFSET{hint}")

    def offset(self, tokens, text, line):
        node = self.open_node()
        if node is None:
            self.fail(line, "OFFSET outside a joint")
        if self.h.offsets[node] is not None:
            self.fail(line, "a second OFFSET for the same joint")
        if len(tokens) != 4:
            self.fail(line, f"OFFSET needs 3 numbers, got {len(tokens) - 1}")
        self.h.offsets[node] = _floats(tokens[1:], self.path, line, "OFFSET")

    def channels(self, tokens, text, line):
        node = self.open_node()
        if node is None:
            self.fail(line, "CHANNELS outside a joint")
        if self.h.is_end[node]:
            self.fail(line, "an End Site has no CHANNELS")
        if self.h.channels[node]:
            self.fail(line, "a second CHANNELS line for the same joint")
        if len(tokens) < 2 or not tokens[1].isdigit():
            self.fail(line, "CHANNELS needs a count then the channel names, e.g. "
                            "'CHANNELS 3 Zrotation Xrotation Yrotation'")
        count, given = int(tokens[1]), tokens[2:]
        if count != len(given):
            self.fail(line, f"CHANNELS says {count} but names {len(given)}")
        chans: list[str] = []
        for tok in given:
            key = _CHANNEL_TOKENS.get(tok.lower())
            if key is None:
                self.fail(line, f"unknown channel {tok[:40]!r}; expected X/Y/Z position or rotation "
                                f"(e.g. Zrotation)")
            if key in chans:
                self.fail(line, f"channel {tok} given twice")
            chans.append(key)
        self.h.channels[node] = tuple(chans)

    def other(self, tokens, text, line):
        word = tokens[0]
        if not WORD.match(word):
            self.fail(line, f"unexpected {word[:40]!r} in HIERARCHY")
        typo = misspelled(word, tokens[1:], _SHAPES)
        if typo is not None:
            self.fail(line, f"unexpected {word[:40]!r} in HIERARCHY (a misspelled {typo}?)")
        seen = self.unknown.setdefault(word.upper(), [line, word[:40], 0])
        seen[2] += 1
        node = self.open_node()
        if node is not None:
            self.ignored_in.setdefault(node, (line, word[:40]))

    # --- start and end ------------------------------------------------------------

    def brace_after_declaration(self, tokens, line):
        node = self.pending
        assert node is not None  # called only while a declaration waits for its '{'
        if tokens[0] != "{":
            self.fail(line, f"expected '{{' after the declaration on line {self.h.decl[node]}, "
                            f"found {tokens[0][:40]!r}")
        self.stack.append(node)
        self.pending = None
        if len(tokens) > 1:
            self.fail(line, f"unexpected {' '.join(tokens[1:])[:40]!r} after '{{'")

    def motion(self, line, index) -> Hierarchy:
        if not self.h.names:
            self.fail(line, "MOTION before any ROOT: the hierarchy is empty")
        if self.stack:
            node = self.stack[-1]
            self.fail(line, f"truncated hierarchy: MOTION while joint '{self.label(node)}' "
                            f"(line {self.h.decl[node]}) is still open; a '}}' is missing")
        self.h.motion_index = index
        self.h.notes = self.findings()
        self.h.ignored = tuple(w for _, w, _ in sorted(self.unknown.values()))
        return self.h

    def findings(self) -> list[str]:
        notes = []
        if self.joint_root is not None:
            line, name = self.joint_root
            notes.append(f"line {line}: the first node is written 'JOINT {name[:40]}', not 'ROOT'; "
                         f"read as the root, as other BVH readers do")
        if self.unknown:
            found = sorted(self.unknown.values())
            total = sum(n for _, _, n in found)
            words = ", ".join(f"'{w}'" + (f" (line {first})" if k else "")
                              for k, (first, w, _) in enumerate(found[:4]))
            more = f" and {len(found) - 4} more" if len(found) > 4 else ""
            plural = "s" if len(found) > 1 else ""
            notes.append(f"line {found[0][0]}: unknown keyword{plural} {words}{more} in HIERARCHY, "
                         f"{total} line{'s' if total > 1 else ''} ignored as other BVH readers do "
                         f"(the pose comes from OFFSET and CHANNELS)")
        return notes

    def end_error(self, lines) -> BvhError:
        """Why a file without a MOTION line is refused."""
        last = len(lines)
        while last > 1 and not lines[last - 1].strip():
            last -= 1
        if self.pending is not None or self.stack:
            node = self.pending if self.pending is not None else self.stack[-1]
            return BvhError(self.path, last, f"truncated hierarchy: file ends inside '{self.label(node)}' "
                                             f"(opened on line {self.h.decl[node]})")
        if not self.h.names:
            return BvhError(self.path, last, "no ROOT in HIERARCHY")
        return BvhError(self.path, last, "no MOTION section after the hierarchy (file truncated?)")


#: First word (upper case) -> handler; any other word goes to :meth:`_Parser.other`.
_HANDLERS = {
    "ROOT": _Parser.node, "JOINT": _Parser.node, "END": _Parser.end_site,
    "{": _Parser.brace_open, "}": _Parser.brace_close,
    "OFFSET": _Parser.offset, "CHANNELS": _Parser.channels,
}


def parse_hierarchy(lines: list[str], path) -> Hierarchy:
    """The node table of a BVH file's decoded ``lines`` up to MOTION; :class:`BvhError` with the line."""
    p = _Parser(path)
    started = False
    for i, raw in enumerate(lines):
        text = raw.strip()
        if not text:
            continue
        tokens = text.split()
        kw = tokens[0].upper()
        if not started:
            if kw != "HIERARCHY":
                p.fail(i + 1, f"not a BVH file: expected 'HIERARCHY', found {tokens[0][:40]!r}")
            started = True
        elif p.pending is not None:
            p.brace_after_declaration(tokens, i + 1)
        elif kw == "MOTION":
            return p.motion(i + 1, i)
        else:
            _HANDLERS.get(kw, _Parser.other)(p, tokens, text, i + 1)
    if not started:
        raise BvhError(path, None, "empty file; expected a BVH file starting with HIERARCHY")
    raise p.end_error(lines)
