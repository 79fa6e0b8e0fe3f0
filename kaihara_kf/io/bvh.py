"""Biovision hierarchy (.bvh) reader: HIERARCHY + MOTION into a :class:`Clip`.

Points are the joints in file order plus one point per ``End Site``, named
``<joint>_end`` (``<joint>_end2``... when a joint has several). Channel order is
read per joint (CMU conversions mix orders); values keep the file's column
order. Lengths stay in file units: ``length_to_metres`` comes from ``--unit`` or
a guess from the skeleton's height; the up axis from ``--up`` or the pose.

Translation channels *replace* the OFFSET on their axes (files that carry them
repeat the rest position there, e.g. IMUSim's root OFFSET equals frame 0's
translation; adding both would double it), so the reader zeroes those OFFSET
components and kinematics can add ``offset + t`` uniformly.

Errors are :class:`~kaihara_kf.errors.BvhError` with ``file:line``. The MOTION
block is parsed in one vectorised pass; a slow pass runs only to locate an error.
"""

from __future__ import annotations

import io as _io
import math
import re
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from .. import options as _options
from ..errors import BvhError, UsageError
from ..model import Clip, Skeleton
from ..options import UNIT_WORDS as _UNIT_WORDS
from ..options import FPS_RANGE, METRES_PER_UNIT_RANGE, UNITS, parse_unit
from . import ReadOptions
from ._text import (MAX_ANGLE_DEG, MAX_LENGTH_M, ReadLimitError, check_text, decode_text,
                    normalise_newlines, read_file, strip_bom)
from .mapping import MappingResult, landmarks_for_bvh, load_mapping

__all__ = ["read", "read_bytes", "parse", "ParsedBvh", "UNITS", "parse_unit", "guess_unit", "rest_positions"]

_CHANNEL_TOKENS = {
    "xposition": "tx", "yposition": "ty", "zposition": "tz",
    "xrotation": "rx", "yrotation": "ry", "zrotation": "rz",
}

#: A typical adult's height; the unit guess picks the unit closest to it (log scale).
_TYPICAL_HEIGHT_M = 1.7
_PLAUSIBLE_HEIGHT_M = (0.5, 3.0)


@dataclass(frozen=True)
class ParsedBvh:
    """The file as written: no unit, up axis or landmarks yet.

    names (P,), parents (P,) int64, offsets (P, 3) file units (raw OFFSETs),
    channels (P,) tuples of 'tx'..'rz', is_end (P,) bool, lines (P,) 1-based
    declaration lines, values (F, C) float64, frame_time s (or None when the
    file gives 0), frame_time_text as written, frame_time_line 1-based,
    row_lines (F,) int64 1-based line of each frame row.
    """

    names: tuple
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple
    is_end: np.ndarray
    lines: tuple
    values: np.ndarray
    frame_time: float
    frame_time_text: str
    frame_time_line: int
    row_lines: np.ndarray | None = None


# --- decoding -----------------------------------------------------------------

def _decode(raw: bytes, path) -> list[str]:
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    text = decode_text(path, raw, BvhError, "BVH")
    bad = re.search(r"[\x01-\x08\x0e-\x1f\x7f]", text)
    if bad:
        raise BvhError(path, text.count("\n", 0, bad.start()) + 1,
                       f"control character {bad.group()!r}: binary or corrupted data")
    # CRLF, LF and lone CR all end a line.
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


# --- hierarchy ----------------------------------------------------------------

def _floats(tokens, path, line, what):
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        raise BvhError(path, line, f"{what}: expected numbers, got {' '.join(tokens)!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise BvhError(path, line, f"{what}: values must be finite, got {' '.join(tokens)!r}")
    return vals


def _parse_hierarchy(lines: list[str], path):
    """Returns the node table and the index of the MOTION line."""
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float] | None] = []
    channels: list[tuple[str, ...]] = []
    is_end: list[bool] = []
    decl: list[int] = []
    seen: dict[str, int] = {}
    stack: list[int] = []  # open nodes
    pending: int | None = None  # declared, waiting for '{'
    started = False
    root_done = False

    def close(node: int, lineno: int):
        if offsets[node] is None:
            kind = "End Site" if is_end[node] else f"joint '{names[node]}'"
            raise BvhError(path, lineno, f"{kind} (line {decl[node]}) has no OFFSET")

    def declare(name: str, end: bool, lineno: int, opens: bool):
        nonlocal pending
        parent = stack[-1] if stack else -1
        names.append(name)
        parents.append(parent)
        offsets.append(None)
        channels.append(())
        is_end.append(end)
        decl.append(lineno)
        node = len(names) - 1
        if opens:
            stack.append(node)
        else:
            pending = node

    for i, raw in enumerate(lines):
        lineno = i + 1
        text = raw.strip()
        if not text:
            continue
        tokens = text.split()
        kw = tokens[0].upper()
        if not started:
            if kw != "HIERARCHY":
                raise BvhError(path, lineno, f"not a BVH file: expected 'HIERARCHY', found {tokens[0][:40]!r}")
            started = True
            continue
        if pending is not None:
            if kw != "{":
                raise BvhError(path, lineno, f"expected '{{' after the declaration on line {decl[pending]}, "
                                             f"found {tokens[0][:40]!r}")
            stack.append(pending)
            pending = None
            if len(tokens) > 1:
                raise BvhError(path, lineno, f"unexpected {' '.join(tokens[1:])[:40]!r} after '{{'")
            continue
        if kw in ("ROOT", "JOINT"):
            rest = text[len(tokens[0]):].strip()
            opens = rest.endswith("{")
            name = rest[:-1].strip() if opens else rest
            if not name:
                raise BvhError(path, lineno, f"{tokens[0]} without a name")
            if kw == "ROOT":
                if root_done or stack:
                    raise BvhError(path, lineno, "a second ROOT: only one skeleton per file is supported")
                root_done = True
            else:
                if not stack:
                    raise BvhError(path, lineno, f"JOINT '{name}' outside the ROOT's braces")
                if is_end[stack[-1]]:
                    raise BvhError(path, lineno, f"JOINT '{name}' inside an End Site")
            if name in seen:
                raise BvhError(path, lineno, f"duplicate joint name '{name}' (first on line {seen[name]}); "
                                             f"joint names must be unique")
            seen[name] = lineno
            declare(name, False, lineno, opens)
        elif kw == "END":
            if len(tokens) < 2 or tokens[1].upper() not in ("SITE", "SITE{"):
                raise BvhError(path, lineno, f"expected 'End Site', found {text[:40]!r}")
            if not stack:
                raise BvhError(path, lineno, "End Site outside the ROOT's braces")
            if is_end[stack[-1]]:
                raise BvhError(path, lineno, "End Site inside an End Site")
            declare("", True, lineno, text.endswith("{"))
        elif kw == "{":
            raise BvhError(path, lineno, "'{' without a ROOT, JOINT or End Site before it")
        elif kw == "}":
            if not stack:
                raise BvhError(path, lineno, "unbalanced '}': nothing is open here")
            close(stack.pop(), lineno)
        elif kw == "OFFSET":
            if not stack:
                raise BvhError(path, lineno, "OFFSET outside a joint")
            node = stack[-1]
            if offsets[node] is not None:
                raise BvhError(path, lineno, "a second OFFSET for the same joint")
            if len(tokens) != 4:
                raise BvhError(path, lineno, f"OFFSET needs 3 numbers, got {len(tokens) - 1}")
            offsets[node] = _floats(tokens[1:], path, lineno, "OFFSET")
        elif kw == "CHANNELS":
            if not stack:
                raise BvhError(path, lineno, "CHANNELS outside a joint")
            node = stack[-1]
            if is_end[node]:
                raise BvhError(path, lineno, "an End Site has no CHANNELS")
            if channels[node]:
                raise BvhError(path, lineno, "a second CHANNELS line for the same joint")
            if len(tokens) < 2 or not tokens[1].isdigit():
                raise BvhError(path, lineno, "CHANNELS needs a count then the channel names, e.g. "
                                             "'CHANNELS 3 Zrotation Xrotation Yrotation'")
            count = int(tokens[1])
            given = tokens[2:]
            if count != len(given):
                raise BvhError(path, lineno, f"CHANNELS says {count} but names {len(given)}")
            chans = []
            for tok in given:
                key = _CHANNEL_TOKENS.get(tok.lower())
                if key is None:
                    raise BvhError(path, lineno, f"unknown channel {tok[:40]!r}; expected X/Y/Z position "
                                                 f"or rotation (e.g. Zrotation)")
                if key in chans:
                    raise BvhError(path, lineno, f"channel {tok} given twice")
                chans.append(key)
            channels[node] = tuple(chans)
        elif kw == "MOTION":
            if not names:
                raise BvhError(path, lineno, "MOTION before any ROOT: the hierarchy is empty")
            if stack:
                raise BvhError(path, lineno, f"truncated hierarchy: MOTION while joint "
                                             f"'{_label(names, is_end, parents, stack[-1])}' "
                                             f"(line {decl[stack[-1]]}) is still open; a '}}' is missing")
            return names, parents, offsets, channels, is_end, decl, i
        else:
            raise BvhError(path, lineno, f"unexpected {tokens[0][:40]!r} in HIERARCHY")

    last = len(lines)
    while last > 1 and not lines[last - 1].strip():
        last -= 1
    if not started:
        raise BvhError(path, None, "empty file; expected a BVH file starting with HIERARCHY")
    if pending is not None or stack:
        node = pending if pending is not None else stack[-1]
        raise BvhError(path, last, f"truncated hierarchy: file ends inside "
                                   f"'{_label(names, is_end, parents, node)}' (opened on line {decl[node]})")
    if not names:
        raise BvhError(path, last, "no ROOT in HIERARCHY")
    raise BvhError(path, last, "no MOTION section after the hierarchy (file truncated?)")


def _label(names, is_end, parents, node) -> str:
    return f"End Site of {names[parents[node]]}" if is_end[node] else names[node]


# --- motion -------------------------------------------------------------------

#: The last header line of MOTION; text past it is frame rows, parsed as bytes.
_FRAME_TIME_LINE = re.compile(rb"(?im)^[ \t]*frame[ \t]*time[ \t]*:")
#: Bytes of frame rows parsed per bulk step.
_CHUNK_BYTES = 4 << 20

_FRAMES_RE = re.compile(r"^frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^frame\s*time\s*:\s*(\S*)\s*$", re.IGNORECASE)


def _header(lines, start, path, regex, what):
    """Next non-blank line after ``start`` must match ``regex``; returns (index, value text)."""
    i = start + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise BvhError(path, len(lines), f"file ends before the '{what}:' line of MOTION")
    m = regex.match(lines[i].strip())
    if not m or not m.group(1):
        raise BvhError(path, i + 1, f"expected '{what}: <number>', found {lines[i].strip()[:40]!r}")
    return i, m.group(1)


def _parse_motion(lines, motion_idx, n_channels, path, raw: bytes, body_start: int, *,
                  max_frames: int | None = None):
    """The MOTION block: headers from ``lines``, frame rows from ``raw[body_start:]``.

    ``lines`` are the decoded lines up to the ``Frame Time`` line (the whole file
    when there is none); the rows are parsed as bytes a chunk at a time into one
    preallocated array, so memory stays near the output's size.
    """
    fi, frames_text = _header(lines, motion_idx, path, _FRAMES_RE, "Frames")
    if not frames_text.isdigit():
        raise BvhError(path, fi + 1, f"Frames must be a whole number, got {frames_text[:40]!r}")
    if len(frames_text) > 15:  # int() of thousands of digits raises; no clip has 10^15 frames
        raise BvhError(path, fi + 1, f"Frames: {frames_text[:20]}... is not a plausible frame count")
    declared = int(frames_text)
    if max_frames is not None and declared > max_frames:
        raise ReadLimitError(path, fi + 1, f"Frames: {declared} is over the limit of {max_frames} frames per clip")
    ti, ft_text = _header(lines, fi, path, _FRAME_TIME_RE, "Frame Time")
    try:
        frame_time = float(ft_text)
    except ValueError:
        raise BvhError(path, ti + 1, f"Frame Time must be a number of seconds, got {ft_text[:40]!r}") from None
    if not (math.isfinite(frame_time) and frame_time >= 0):
        raise BvhError(path, ti + 1, f"Frame Time must be positive seconds, got {ft_text[:40]!r}")
    first_line = ti + 2  # 1-based line of the first data line
    values, row_lines = _parse_rows(raw, body_start, first_line, n_channels, path, max_frames)
    n_rows = values.shape[0]
    if n_rows < declared:
        raise BvhError(path, int(row_lines[-1]) + 1 if n_rows else first_line,
                       f"file ends after {n_rows} of the {declared} frames declared on line {fi + 1} (truncated?)")
    if n_rows == 0:
        raise BvhError(path, fi + 1, "Frames: 0; a clip needs at least one frame")
    extra = n_rows - declared
    return values, row_lines, declared, extra, frame_time, ft_text, fi + 1, ti + 1


_CONTROL = re.compile(rb"[\x01-\x08\x0e-\x1f\x7f]")


def _parse_rows(raw: bytes, start: int, first_line: int, n_channels: int, path, max_frames):
    """Frame rows → ((F, C) float64, (F,) 1-based line of each row); errors name the line."""
    n = len(raw)
    # Every row has n_channels tokens, so at least 2 C - 1 bytes: an upper bound on the
    # rows that needs no pass over the data. Untouched pages of the buffer cost nothing.
    cap = min(raw.count(b"\n", start) + 1, (n - start) // max(2 * n_channels - 1, 1) + 1)
    if max_frames is not None:
        cap = min(cap, max_frames + 1)
    values = np.empty((max(cap, 0), n_channels))
    row_lines = np.empty(max(cap, 0), dtype=np.int64)
    filled, pos, line = 0, start, first_line
    while pos < n:
        cut = n if pos + _CHUNK_BYTES >= n else raw.rfind(b"\n", pos, pos + _CHUNK_BYTES) + 1
        if cut <= pos:  # one line longer than a chunk
            cut = raw.find(b"\n", pos + _CHUNK_BYTES) + 1 or n
        chunk = raw[pos:cut]
        bad = _CONTROL.search(chunk)
        if bad:
            raise BvhError(path, line + chunk.count(b"\n", 0, bad.start()),
                           f"control character {chr(chunk[bad.start()])!r}: binary or corrupted data")
        b = np.frombuffer(chunk, dtype=np.uint8)
        starts = np.concatenate(([0], np.flatnonzero(b == 10) + 1))
        starts = starts[starts < b.size]
        solid = b > 32
        token_start = solid.copy()
        token_start[1:] &= ~solid[:-1]
        counts = np.add.reduceat(token_start.view(np.uint8), starts, dtype=np.int64) if starts.size else starts
        del solid, token_start
        rows = np.flatnonzero(counts)  # chunk lines holding a frame
        wrong = np.flatnonzero(counts[rows] != n_channels)
        k = rows.size
        over = max_frames - filled if max_frames is not None and filled + k > max_frames else None
        if wrong.size and (over is None or wrong[0] < over):
            r = int(rows[wrong[0]])
            raise BvhError(path, line + r, f"frame {filled + int(wrong[0])} has {int(counts[r])} values; "
                                           f"the hierarchy declares {n_channels} channels")
        if over is not None:  # what follows the limit is never parsed
            raise ReadLimitError(path, line + int(rows[over]),
                                 f"frame {max_frames + 1}: over the limit of {max_frames} frames per clip")
        if k:
            if filled + k > values.shape[0]:  # cannot happen (cap bounds the rows); stay safe
                values = np.concatenate([values[:filled], np.empty((filled + k, n_channels))])
                row_lines = np.concatenate([row_lines[:filled], np.empty(filled + k, dtype=np.int64)])
            table = None
            if b"_" not in chunk and not (b >= 128).any():  # '_': digit groups only Python reads
                try:
                    table = np.loadtxt(_io.BytesIO(chunk), dtype=np.float64, ndmin=2, comments=None)
                except ValueError:
                    table = None
            if table is None or table.shape != (k, n_channels):
                _locate_bad_number(chunk, line, path)
                raise BvhError(path, line, "frame rows could not be read as numbers")  # not reached
            finite = np.isfinite(table)
            if not finite.all():
                r, c = np.argwhere(~finite)[0]
                token = chunk.splitlines()[int(rows[r])].split()[int(c)].decode("ascii", "replace")
                raise BvhError(path, line + int(rows[r]), f"non-finite value {token!r} in frame {filled + int(r)}")
            values[filled:filled + k] = table
            row_lines[filled:filled + k] = line + rows
            filled += k
        line += chunk.count(b"\n")
        pos = cut
    return values[:filled], row_lines[:filled]


def _locate_bad_number(chunk: bytes, line: int, path) -> None:
    """Raise naming the first token of ``chunk`` that is not a plain number (slow; errors only)."""
    for i, raw_line in enumerate(chunk.split(b"\n")):
        for tok in raw_line.split():
            try:
                if b"_" in tok or any(c >= 128 for c in tok):
                    raise ValueError
                float(tok)
            except ValueError:
                shown = tok.decode("ascii", errors="replace")[:40]
                raise BvhError(path, line + i, f"not a number: {shown!r}") from None


def parse(raw: bytes, path="<bvh>", *, max_frames: int | None = None) -> tuple[ParsedBvh, list[str]]:
    """Parse BVH bytes; returns the file's content and non-fatal findings.

    Only the text up to the ``Frame Time`` line is decoded; the frame rows are
    parsed as bytes (see :func:`_parse_rows`).
    """
    raw = normalise_newlines(strip_bom(raw))
    check_text(path, raw, BvhError, "BVH")
    m = _FRAME_TIME_LINE.search(raw)
    body_start = len(raw) if m is None else (raw.find(b"\n", m.end()) + 1 or len(raw))
    lines = _decode(raw[:body_start], path)
    names, parents, offsets, channels, is_end, decl, motion_idx = _parse_hierarchy(lines, path)
    # End Sites get unique '<joint>_end' names.
    taken = set(names)
    for p, end in enumerate(is_end):
        if end:
            base, k = f"{names[parents[p]]}_end", 1
            name = base
            while name in taken:
                k += 1
                name = f"{base}{k}"
            names[p] = name
            taken.add(name)
    n_channels = sum(len(c) for c in channels)
    if n_channels == 0:
        raise BvhError(path, decl[0], "no joint has CHANNELS: nothing moves")
    values, row_lines, declared, extra, frame_time, ft_text, frames_line, ft_line = _parse_motion(
        lines, motion_idx, n_channels, path, raw, body_start, max_frames=max_frames)
    notes = []
    if extra > 0:
        notes.append(f"{_base(path)}: {extra} more frame rows than the {declared} declared on line "
                     f"{frames_line}; all rows read")
    parsed = ParsedBvh(
        names=tuple(names),
        parents=np.asarray(parents, dtype=np.int64),
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        is_end=np.asarray(is_end, dtype=bool),
        lines=tuple(decl),
        values=values,
        frame_time=frame_time,
        frame_time_text=ft_text,
        frame_time_line=ft_line,
        row_lines=row_lines,
    )
    return parsed, notes


# --- units, up axis, frame rate ----------------------------------------------

def rest_positions(parents, offsets) -> np.ndarray:
    """(P, 3) positions with every rotation zero (the BVH rest pose), file units."""
    pos = np.zeros((len(parents), 3))
    for p, parent in enumerate(parents):
        pos[p] = offsets[p] + (pos[parent] if parent >= 0 else 0.0)
    return pos


def guess_unit(height_file_units: float) -> tuple[str, float]:
    """The unit (of :data:`kaihara_kf.options.UNITS`, dm included) whose implied height
    is closest (log scale) to a typical adult's."""
    units = _options.UNITS
    if not (height_file_units > 0):
        return "m", 1.0
    best = min(units, key=lambda u: abs(math.log(height_file_units * units[u] / _TYPICAL_HEIGHT_M)))
    return best, units[best]


def body_height(sample: np.ndarray, up: str, parents, lm, body, rest) -> float:
    """Standing height in file units, from body points only (no floor-level root node).

    The 90th percentile over the sampled poses of the body's extent along the up
    axis (a standing frame gives the height); when the clip never stands (a
    crawl), the bone lengths from the root up to the head and down to the lower
    foot instead.
    """
    axis = "yz".index(up) + 1
    pts = sample[:, body, axis] if body is not None and np.any(body) else sample[:, :, axis]
    posed = float(np.percentile(pts.max(axis=1) - pts.min(axis=1), 90))
    seg = np.zeros(len(parents))
    has = np.asarray(parents) >= 0
    seg[has] = np.linalg.norm(rest[has] - rest[np.asarray(parents)[has]], axis=1)

    def path_length(i):
        total = 0.0
        while i >= 0 and i != lm["root"]:
            total += seg[i]
            i = int(parents[i])
        return total

    chain = path_length(lm["head"]) + max(path_length(lm["lfoot"]), path_length(lm["rfoot"]))
    return posed if posed >= 0.6 * chain else chain


def _skeleton(parsed: ParsedBvh, offsets: np.ndarray, *, to_m: float = 1.0, up: str = "y",
              landmarks=None, source: str = "", body: np.ndarray | None = None) -> Skeleton:
    P = len(parsed.names)
    return Skeleton(
        names=parsed.names,
        parents=parsed.parents,
        offsets=offsets,
        axes=np.broadcast_to(np.eye(3), (P, 3, 3)).copy(),
        channels=parsed.channels,
        convention="bvh",
        length_to_metres=float(to_m),
        angle_to_radians=math.pi / 180.0,
        up=up,
        root_offset=np.zeros(3),
        landmarks=dict(landmarks or {}),
        source=source,
        body=body,
    )


def _sample_positions(parsed: ParsedBvh, offsets: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Positions (len(frames), P, 3) in file units and axes, for the up-axis vote:
    :mod:`kaihara_kf.kinematics` on the sampled frames (the one FK)."""
    from ..kinematics import global_rotations

    clip = Clip(skeleton=_skeleton(parsed, offsets), values=parsed.values[frames], fps=1.0)
    return global_rotations(clip)[0]


def _detect_up(parsed, offsets, lm, pos=None) -> tuple[str, str]:
    """'y' or 'z' from the feet -> head direction over sampled frames; (axis, how)."""
    if pos is None:
        frames = np.unique(np.linspace(0, parsed.values.shape[0] - 1, 32).astype(np.int64))
        pos = _sample_positions(parsed, offsets, frames)
    feet = 0.5 * (pos[:, lm["lfoot"]] + pos[:, lm["rfoot"]])
    v = np.median(pos[:, lm["head"]] - feet, axis=0)
    a = np.abs(v)
    axis = "y" if a[1] >= a[2] else "z"
    clear = a["yz".index(axis) + 1] >= 0.7 * np.linalg.norm(v) and v["yz".index(axis) + 1] > 0
    return axis, ("detected" if clear else "unclear")


def _nice_fps(frame_time: float, text: str) -> float:
    """1/Frame Time, snapped to a whole rate when the printed digits allow it
    (``0.008333`` is 120 fps written to 6 decimals, not 120.005 fps)."""
    fps = 1.0 / frame_time
    whole = round(fps)
    try:
        exponent = Decimal(text).as_tuple().exponent
    except InvalidOperation:
        return fps
    # Both: the digits allow the whole rate, and it is within 0.2% (0.0123 s fits 81 fps
    # to 4 decimals too, but 81.3 fps is what it says).
    if (whole > 0 and isinstance(exponent, int) and abs(fps - whole) <= 0.002 * whole
            and abs(1.0 / whole - frame_time) <= 0.5 * 10.0 ** exponent + 1e-15):
        return float(whole)
    return fps


def _check_magnitudes(parsed: ParsedBvh, path, to_m: float) -> None:
    """Offsets and translations past :data:`MAX_LENGTH_M`, angles past :data:`MAX_ANGLE_DEG`:
    a one-line error naming the line, not garbage (or overflow) downstream."""
    limit = MAX_LENGTH_M / to_m
    far = np.flatnonzero(~(np.abs(parsed.offsets) <= limit).all(axis=1))
    if far.size:
        p = int(far[0])
        raise BvhError(path, parsed.lines[p], f"OFFSET of '{parsed.names[p]}' is over {MAX_LENGTH_M:g} m "
                                              f"from its parent; the file is corrupt or the length unit wrong",
                       option="unit")
    kinds = np.array([c[0] == "r" for chans in parsed.channels for c in chans])
    limits = np.where(kinds, MAX_ANGLE_DEG, limit)
    # Column maxima first: one pass over the values, no (F, C) temporary.
    values = parsed.values
    peak = np.maximum(values.max(axis=0), -values.min(axis=0)) if values.size else np.zeros(len(kinds))
    over = np.flatnonzero(peak > limits)
    if over.size:
        c = int(over[0])
        r = int(np.argmax(np.abs(parsed.values[:, c]) > limits[c]))
        line = int(parsed.row_lines[r]) if parsed.row_lines is not None else None
        what = f"{MAX_ANGLE_DEG:g} degrees" if kinds[c] else f"{MAX_LENGTH_M:g} m"
        raise BvhError(path, line, f"frame {r}: value {parsed.values[r, c]:g} in column {c + 1} is over "
                                   f"{what}; the file is corrupt" + ("" if kinds[c] else " or the length unit wrong"),
                       option=None if kinds[c] else "unit")


def _base(path) -> str:
    return str(path).replace("\\", "/").rsplit("/", 1)[-1]


# --- the reader ---------------------------------------------------------------

def read(path, skeleton_path=None, options: ReadOptions | None = None) -> Clip:
    """Read a .bvh file into a :class:`Clip` (convention 'bvh')."""
    options = options or ReadOptions()
    path = Path(path)
    if skeleton_path is not None:
        raise UsageError(f"{path.name} carries its own skeleton; no separate skeleton is read for a .bvh file",
                         option="skeleton")
    raw = read_file(path, BvhError, max_bytes=options.max_bytes, what="motion file")
    return read_bytes(raw, str(path), None, None, options)


def read_bytes(raw: bytes, name: str, skeleton: bytes | None = None, skeleton_name: str | None = None,
               options: ReadOptions | None = None) -> Clip:
    """Format-table entry for ``.bvh``: the file's bytes → :class:`Clip` (convention 'bvh')."""
    options = options or ReadOptions()
    if skeleton is not None:
        raise UsageError(f"{_base(name)} carries its own skeleton; no separate skeleton is read for a .bvh file",
                         option="skeleton")
    path = name
    parsed, notes = parse(raw, path, max_frames=options.max_frames)
    # Absurd in any unit (metres per unit at its smallest): refused before the guesses square them.
    _check_magnitudes(parsed, path, METRES_PER_UNIT_RANGE[0])
    warnings = list(notes)
    name = _base(path)

    user = load_mapping(options.mapping) if options.mapping else None

    # Translation channels replace the OFFSET on their axes (see module doc).
    offsets = parsed.offsets.copy()
    for p, chans in enumerate(parsed.channels):
        for ch in chans:
            if ch[0] == "t":
                offsets[p, "xyz".index(ch[1])] = 0.0
    rest = rest_positions(parsed.parents, parsed.offsets)
    frames = np.unique(np.linspace(0, parsed.values.shape[0] - 1, 32).astype(np.int64))
    sample = _sample_positions(parsed, offsets, frames)  # file units and axes
    result: MappingResult = landmarks_for_bvh(parsed.names, parsed.parents, rest, user, source=str(path),
                                              poses=sample)
    lm = result.landmarks
    warnings.extend(f"{name}: {note}" for note in result.notes)

    guessed = []
    up_opt = options.up if options.up is not None else (user.up if user else None)
    if up_opt is not None:
        if up_opt not in ("y", "z"):
            raise UsageError(f"up {up_opt!r}: use y or z", option="up")
        up = up_opt
        up_text = f"{up}-up"
    else:
        up, how = _detect_up(parsed, offsets, lm, sample)
        up_text = f"{up}-up" if how == "detected" else f"{up}-up (unclear from the pose)"
        guessed.append("up")
    height_raw = body_height(sample, up, parsed.parents, lm, result.body, rest)
    unit_opt = options.unit if options.unit is not None else (user.unit if user else None)
    if unit_opt is not None:
        unit_label, to_m = _options.parse_unit(unit_opt)
        unit_text = f"lengths in {_options.UNIT_WORDS.get(unit_label, unit_label)}"
    else:
        unit_label, to_m = guess_unit(height_raw)
        unit_text = f"lengths look like {_options.UNIT_WORDS[unit_label]}"
        guessed.insert(0, "unit")
    height_m = height_raw * to_m
    if guessed:
        overrides = "option overrides" if len(guessed) == 1 else "options override"
        warnings.append(f"{name}: landmarks by {result.description}; {unit_text} (height {height_m:.2f} m "
                        f"if so), {up_text}; the {'/'.join(guessed)} {overrides}")
    if not (_PLAUSIBLE_HEIGHT_M[0] <= height_m <= _PLAUSIBLE_HEIGHT_M[1]):
        warnings.append(f"{name}: skeleton would be {height_m:.2f} m tall in "
                        f"{_options.UNIT_WORDS.get(unit_label, unit_label)}; check the unit option")
    flat = [k for k in ("head", "ltoes", "rtoes", "lhand", "rhand")
            if parsed.parents[lm[k]] >= 0 and np.allclose(rest[lm[k]], rest[parsed.parents[lm[k]]])]
    if flat:
        warnings.append(f"{name}: {', '.join(flat)} sit on their parent joint (zero-length end segment in "
                        f"the file); features using them are approximate")

    if options.fps is not None:
        fps = float(options.fps)
    elif parsed.frame_time > 0:
        lo, hi = FPS_RANGE
        if not 1.0 / hi <= parsed.frame_time <= 1.0 / lo:  # checked before dividing: 1/1e-320 is inf
            raise BvhError(path, parsed.frame_time_line,
                           f"Frame Time {parsed.frame_time_text[:40]} s is not {lo:g} to {hi:g} frames per "
                           f"second; give the frame rate", option="fps")
        fps = _nice_fps(parsed.frame_time, parsed.frame_time_text)
    else:
        raise BvhError(path, parsed.frame_time_line, "Frame Time: 0; give the frame rate", option="fps")

    _check_magnitudes(parsed, path, to_m)
    sk = _skeleton(parsed, offsets, to_m=to_m, up=up, landmarks=lm, source=str(path),
                   body=result.body)
    return Clip(skeleton=sk, values=parsed.values, fps=fps, source=str(path), warnings=tuple(warnings))

