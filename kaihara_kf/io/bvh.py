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

Errors are :class:`~kaihara_kf.errors.BvhError` with ``file:line``. The HIERARCHY
is read by the keyword handlers of :mod:`kaihara_kf.io._bvh_hierarchy` (which also
says what other readers' leniency is kept: a first node written ``JOINT``, vendor
keywords such as Kinect's ``ROT``), the MOTION block in one vectorised pass by
:mod:`kaihara_kf.io._bvh_motion`; a slow pass runs only to locate an error.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from .. import options as _options
from ..errors import BvhError, UsageError
from ..model import Clip, Skeleton
from ..options import FPS_RANGE, METRES_PER_UNIT_RANGE, UNITS, parse_unit
from . import ReadOptions
from ._bvh_hierarchy import parse_hierarchy
from ._bvh_motion import FRAME_TIME_LINE, parse_motion
from ._text import MAX_ANGLE_DEG, MAX_LENGTH_M, check_text, decode_text, normalise_newlines, read_file, strip_bom
from .mapping import MappingResult, as_user_mapping, landmarks_for_bvh
from .rig import NOT_UPRIGHT

__all__ = ["read", "read_bytes", "parse", "ParsedBvh", "UNITS", "parse_unit", "guess_unit", "rest_positions"]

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
    row_lines (F,) int64 1-based line of each frame row, ignored_keywords the
    HIERARCHY words read past (``('ROT',)``).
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
    ignored_keywords: tuple = ()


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


def parse(raw: bytes, path="<bvh>", *, max_frames: int | None = None) -> tuple[ParsedBvh, list[str]]:
    """Parse BVH bytes; returns the file's content and non-fatal findings.

    Only the text up to the ``Frame Time`` line is decoded; the frame rows are
    parsed as bytes (:mod:`kaihara_kf.io._bvh_motion`).
    """
    raw = normalise_newlines(strip_bom(raw))
    check_text(path, raw, BvhError, "BVH")
    m = FRAME_TIME_LINE.search(raw)
    body_start = len(raw) if m is None else (raw.find(b"\n", m.end()) + 1 or len(raw))
    lines = _decode(raw[:body_start], path)
    h = parse_hierarchy(lines, path)
    names, parents, offsets, channels, is_end, decl, motion_idx = (
        h.names, h.parents, h.offsets, h.channels, h.is_end, h.decl, h.motion_index)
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
    values, row_lines, declared, extra, frame_time, ft_text, frames_line, ft_line = parse_motion(
        lines, motion_idx, n_channels, path, raw, body_start, max_frames=max_frames)
    notes = [f"{_base(path)}: {note}" for note in h.notes]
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
        ignored_keywords=h.ignored,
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


def _fits_a_unit(height_raw: float) -> bool:
    """Whether some unit of :data:`kaihara_kf.options.UNITS` makes the body a plausible height."""
    lo, hi = _PLAUSIBLE_HEIGHT_M
    return any(lo <= height_raw * f <= hi for f in _options.UNITS.values())


def _no_unit_fits(height_raw: float, upright: bool, ignored: tuple) -> tuple[str, float, str]:
    """(label, metres per file unit, warning) for a body no unit gives a human height.

    The lengths are scaled so the body is a typical adult's height: a guess either
    way, but one that draws a person, not a 3.5 m giant; the warning says which
    unit came nearest and the likely cause.
    """
    near_label, near = guess_unit(height_raw) if height_raw > 0 else ("m", 1.0)
    to_m = _TYPICAL_HEIGHT_M / height_raw if height_raw > 0 else 1.0
    if not upright:
        cause = ("the skeleton never stands upright in the file (no pose has its legs below its spine), "
                 "so its height is measured along its bones")
        if ignored:
            words = "/".join(ignored[:3])
            cause += f"; its {words} lines, which BVH readers ignore, may hold the rest orientation its exporter meant"
    else:
        cause = "the file's length unit is none of m, dm, cm, mm, in or CMU's"
    return (f"{to_m:.3g} m/unit", to_m,
            f"no length unit gives a human height ({height_raw * near:.2f} m in "
            f"{_options.UNIT_WORDS[near_label]} is the nearest); likely cause: {cause}; drawn "
            f"{_TYPICAL_HEIGHT_M:.2f} m tall instead ({to_m:.3g} m per file unit): give the length unit if you know it")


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

    user = as_user_mapping(options.mapping)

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
    elif _fits_a_unit(height_raw):
        unit_label, to_m = guess_unit(height_raw)
        unit_text = f"lengths look like {_options.UNIT_WORDS[unit_label]}"
        guessed.insert(0, "unit")
    else:  # a giant in the nearest unit: say why, and draw a person's height instead
        upright = NOT_UPRIGHT not in result.notes and _detect_up(parsed, offsets, lm, sample)[1] == "detected"
        unit_label, to_m, note = _no_unit_fits(height_raw, upright, parsed.ignored_keywords)
        warnings.append(f"{name}: {note}")
        unit_text = "lengths scaled to a person's height"
        guessed.insert(0, "unit")
    height_m = height_raw * to_m
    if guessed:
        if_so = "" if unit_text.startswith("lengths scaled") else f" (height {height_m:.2f} m if so)"
        overrides = "option overrides" if len(guessed) == 1 else "options override"
        warnings.append(f"{name}: landmarks by {result.description}; {unit_text}{if_so}, {up_text}; "
                        f"the {'/'.join(guessed)} {overrides}")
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

