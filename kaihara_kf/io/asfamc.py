"""Acclaim skeleton (.asf) and motion (.amc) reader.

Accepts any conforming file, not only CMU's usual layout: ``:units`` (length
unit, deg/rad), each bone's ``axis`` with its order token, ``dof`` lists in any
order and subset (``rx ry rz tx ty tz l``), the root's ``order``/``axis``/
``position``/``orientation``, limits with spaces or ``inf``, ``#`` comments,
commas and parentheses as white space, CRLF or LF, bones with no dof.

Readers take bytes (:func:`parse_asf`, :func:`parse_amc`, :func:`read_bytes`);
any byte is accepted in comments and names, a UTF-8 BOM is dropped, and CRLF,
LF or lone-CR line ends all read.

The AMC body is parsed in bulk, a few megabytes at a time (line starts, names
and token counts as numpy byte arrays, one C-level numeric parse per chunk)
straight into the (F, C) array, so peak memory is the input bytes plus about
the output. Only when that fast path finds something irregular does a
line-by-line pass run, either to name the first bad line or to fill bones that
are absent from some frames (held, with a warning). ``max_frames`` stops either
pass at the first frame over the limit.
"""

from __future__ import annotations

import io as _io
import re
from dataclasses import dataclass

import numpy as np

from ..errors import AmcError, AsfError, UsageError
from ..model import Clip, Skeleton
from ..options import METRES_PER_UNIT_RANGE
from ..rotations import euler_to_matrix, normalise_order
from ._text import (MAX_ANGLE_DEG, MAX_LENGTH_M, ReadLimitError, check_text, decode_line, decode_text,
                    normalise_newlines, read_file)
from .mapping import landmarks_for_asf, load_mapping

# Paths and companion skeletons are kaihara_kf.io's (read_motion, find_skeleton, companion_skeletons).
__all__ = ["read_bytes", "read_asf", "read_amc", "parse_asf", "parse_amc", "DEFAULT_FPS"]

#: CMU captures at 120 Hz; AMC files carry no rate.
DEFAULT_FPS = 120.0

_DOF_TOKENS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
_INCH_M = 0.0254


# --- text helpers ---------------------------------------------------------------

def _float(token: str, path, line, what: str, error) -> float:
    try:
        value = float(token)
    except ValueError:
        raise error(path, line, f"{what}: '{token}' is not a number") from None
    if not np.isfinite(value):
        raise error(path, line, f"{what}: value '{token}' is not finite")
    return value


# --- ASF --------------------------------------------------------------------------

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


def parse_asf(data: bytes, name: str = "<asf>", mapping=None) -> Skeleton:
    """Parse Acclaim skeleton bytes; ``name`` is the file name errors and ``source`` carry."""
    path = name
    text = decode_text(path, data, AsfError, "ASF")
    length_unit, angle_scale = 1.0, np.pi / 180.0
    root_order, root_axis = ("tx", "ty", "tz", "rx", "ry", "rz"), "XYZ"
    root_position, root_orientation = np.zeros(3), np.zeros(3)
    bones: dict[str, _Bone] = {}
    children: dict[str, list[str]] = {}
    child_line: dict[str, int] = {}
    section = None
    bone: _Bone | None = None
    last_key = None
    seen_keywords: set[str] = set()
    first_line = None

    for number, tokens in _asf_lines(text):
        head = tokens[0]
        if first_line is None:
            first_line = number
            if not head.startswith(":"):
                raise AsfError(path, number, f"not an ASF skeleton: expected a ':' keyword such as ':version', got '{head[:40]}'")
        if head.startswith(":"):
            if bone is not None:
                raise AsfError(path, number, f"bone '{bone.name}' has no 'end' before {head}")
            section = head.lower()
            seen_keywords.add(section)
            last_key = None
            rest = tokens[1:]
            if section == ":units" and rest:
                tokens = rest  # tolerate ':units length 0.45' on one line
                head = tokens[0]
            else:
                continue
        if section == ":units":
            key = head.lower()
            if len(tokens) < 2:
                raise AsfError(path, number, f":units '{head}' needs a value")
            if key == "length":
                length_unit = _float(tokens[1], path, number, ":units length", AsfError)
                lo, hi = (_INCH_M / m for m in reversed(METRES_PER_UNIT_RANGE))
                if not lo <= length_unit <= hi:
                    raise AsfError(path, number, f":units length must be from {lo:g} to {hi:g} "
                                                 f"(units per inch), got {tokens[1]}")
            elif key == "angle":
                unit = tokens[1].lower()
                if unit in ("deg", "degree", "degrees"):
                    angle_scale = np.pi / 180.0
                elif unit in ("rad", "radian", "radians"):
                    angle_scale = 1.0
                else:
                    raise AsfError(path, number, f":units angle must be 'deg' or 'rad', got '{tokens[1]}'")
            # mass and vendor units do not affect positions
        elif section == ":root":
            key = head.lower()
            if key == "order":
                order = tuple(t.lower() for t in tokens[1:])
                bad = [t for t in order if t not in ("tx", "ty", "tz", "rx", "ry", "rz")]
                if bad or len(set(order)) != len(order):
                    raise AsfError(path, number, f"root order has unknown or repeated tokens: {' '.join(tokens[1:])}")
                root_order = order
            elif key == "axis":
                if len(tokens) != 2:
                    raise AsfError(path, number, "root axis needs one order token such as XYZ")
                try:
                    root_axis = normalise_order(tokens[1])
                except ValueError:
                    raise AsfError(path, number, f"unknown rotation order '{tokens[1]}' (use e.g. XYZ)") from None
                if len(root_axis) != 3:
                    raise AsfError(path, number, f"root axis order '{tokens[1]}' must name all three axes")
            elif key in ("position", "orientation"):
                if len(tokens) != 4:
                    raise AsfError(path, number, f"root {key} expects 3 values, got {len(tokens) - 1}")
                vec = np.array([_float(t, path, number, f"root {key}", AsfError) for t in tokens[1:]])
                if key == "position":
                    root_position = vec
                else:
                    root_orientation = vec
            else:
                raise AsfError(path, number, f"unknown :root field '{head}'")
        elif section == ":bonedata":
            key = head.lower()
            if key == "begin":
                bone = _Bone(name="", line=number)
                continue
            if bone is None:
                raise AsfError(path, number, f"'{head}' outside a begin/end bone block")
            if key == "end":
                if not bone.name:
                    raise AsfError(path, bone.line, "bone block has no name")
                if not bone.has_direction or not bone.has_length:
                    missing = "direction" if not bone.has_direction else "length"
                    raise AsfError(path, bone.line, f"bone '{bone.name}' has no {missing}")
                if bone.name in bones or bone.name == "root":
                    raise AsfError(path, bone.line, f"bone '{bone.name}' is defined twice")
                bones[bone.name] = bone
                bone = None
                continue
            if key == "id":
                pass
            elif key == "name":
                if len(tokens) != 2:
                    raise AsfError(path, number, "bone name must be one word")
                bone.name = tokens[1]
            elif key == "direction":
                if len(tokens) != 4:
                    raise AsfError(path, number, f"direction expects 3 values, got {len(tokens) - 1}")
                bone.direction = tuple(_float(t, path, number, "direction", AsfError) for t in tokens[1:])
                bone.has_direction = True
            elif key == "length":
                if len(tokens) != 2:
                    raise AsfError(path, number, f"length expects 1 value, got {len(tokens) - 1}")
                bone.length = _float(tokens[1], path, number, "length", AsfError)
                if bone.length < 0:
                    raise AsfError(path, number, f"length must not be negative, got {tokens[1]}")
                bone.has_length = True
                bone.length_line = number
            elif key == "axis":
                if len(tokens) != 5:
                    raise AsfError(path, number, "axis expects 3 angles and an order token, e.g. 'axis 0 0 20 XYZ'")
                bone.axis = tuple(_float(t, path, number, "axis", AsfError) for t in tokens[1:4])
                if max(map(abs, bone.axis)) * angle_scale > MAX_ANGLE_DEG * np.pi / 180.0:
                    raise AsfError(path, number, f"axis angle over {MAX_ANGLE_DEG:g} degrees; the file is corrupt")
                try:
                    bone.axis_order = normalise_order(tokens[4])
                except ValueError:
                    raise AsfError(path, number, f"unknown rotation order '{tokens[4]}' (use e.g. XYZ)") from None
                if len(bone.axis_order) != 3:
                    raise AsfError(path, number, f"axis order '{tokens[4]}' must name all three axes")
            elif key == "dof":
                dof = tuple(t.lower() for t in tokens[1:])
                bad = [t for t in dof if t not in _DOF_TOKENS]
                if bad:
                    raise AsfError(path, number, f"unknown dof '{bad[0]}' (expected rx ry rz tx ty tz l)")
                if len(set(dof)) != len(dof):
                    raise AsfError(path, number, "dof lists a channel twice")
                bone.dof = dof
            elif key == "limits":
                last_key = "limits"
                _check_limits(tokens[1:], path, number)
            elif key in ("bodymass", "cofmass"):
                pass
            elif last_key == "limits" and _looks_like_limit(tokens):
                _check_limits(tokens, path, number)  # continuation lines of limits
            else:
                raise AsfError(path, number, f"unknown bone field '{head}'")
            if key != "limits" and not (last_key == "limits" and _looks_like_limit(tokens)):
                last_key = key
        elif section == ":hierarchy":
            key = head.lower()
            if key in ("begin", "end"):
                continue
            parent = head
            for child in tokens[1:]:
                if child in child_line:
                    raise AsfError(path, number, f"bone '{child}' has two parents in :hierarchy")
                child_line[child] = number
                children.setdefault(parent, []).append(child)
                if parent != "root" and parent not in bones:
                    raise AsfError(path, number, f":hierarchy names unknown bone '{parent}'")
                if child not in bones:
                    raise AsfError(path, number, f":hierarchy names unknown bone '{child}'")
        # :version, :name, :documentation, :skin and vendor sections are ignored

    if bone is not None:
        raise AsfError(path, bone.line, f"file ends inside bone '{bone.name or '?'}' (truncated?)")
    if ":bonedata" not in seen_keywords:
        raise AsfError(path, None, "no :bonedata section")
    if ":hierarchy" not in seen_keywords or not children:
        raise AsfError(path, None, "no :hierarchy section (truncated?)")
    if "root" not in children:
        raise AsfError(path, None, ":hierarchy does not start at 'root'")
    to_m = _INCH_M / length_unit
    for b in bones.values():
        if b.length * to_m > MAX_LENGTH_M:
            raise AsfError(path, b.length_line, f"bone '{b.name}': length {b.length:g} is "
                                                f"{b.length * to_m:.3g} m; the file is corrupt or its :units wrong")
    if np.abs(root_position).max() * to_m > MAX_LENGTH_M:
        raise AsfError(path, None, f"root position {' '.join(f'{v:g}' for v in root_position)} is over "
                                   f"{MAX_LENGTH_M:g} m from the origin; the file is corrupt")
    return _build_skeleton(path, bones, children, child_line, length_unit, angle_scale,
                           root_order, root_axis, root_position, root_orientation, mapping)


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


# --- AMC --------------------------------------------------------------------------

#: Bytes of AMC body parsed per bulk step: big enough that numpy's per-call cost
#: vanishes, small enough that the temporaries stay a few tens of megabytes.
_CHUNK_BYTES = 4 << 20


def read_amc(path, skeleton: Skeleton, *, fps: float | None = None, max_frames: int | None = None,
             max_bytes: int | None = None) -> Clip:
    """Read an Acclaim motion file for ``skeleton`` into a :class:`Clip`."""
    data = read_file(path, AmcError, max_bytes=max_bytes, what="motion file")
    return parse_amc(data, str(path), skeleton, fps=fps, max_frames=max_frames)


def parse_amc(data: bytes, name: str, skeleton: Skeleton, *, fps: float | None = None,
              max_frames: int | None = None) -> Clip:
    """Parse Acclaim motion bytes for ``skeleton``; ``name`` is the file name errors carry.

    Returns a :class:`Clip` with ``values`` (F, C) float64 in file units.
    """
    data = normalise_newlines(data)
    start = 3 if data.startswith(b"\xef\xbb\xbf") else 0  # an offset, not a copy of the file
    check_text(name, data, AmcError, "AMC")
    body_start, header_lines, angle_scale = _amc_header(name, data, start, skeleton)

    bone_cols = {}
    for bone, sl in zip(skeleton.names, skeleton.channel_slices()):
        bone_cols[bone] = np.arange(sl.start, sl.stop)
    limits = _value_limits(skeleton, angle_scale)
    values = _amc_fast(data, bone_cols, skeleton.n_channels, start=body_start, name=name,
                       first_line=header_lines + 1, limits=limits, max_frames=max_frames,
                       channel_names=[c for chans in skeleton.channels for c in chans])
    warnings: tuple = ()
    if values is None:
        values, warnings = _amc_slow(name, data, body_start, header_lines, bone_cols, skeleton,
                                     limits=limits, max_frames=max_frames)
    if angle_scale != skeleton.angle_to_radians:
        # An AMC ':RADIANS'/':DEGREES' header overrides the ASF for the motion's angles.
        rot = [i for i, c in enumerate(c for chans in skeleton.channels for c in chans) if c[0] == "r"]
        for col in rot:  # a column at a time: no (F, C) temporary
            values[:, col] *= angle_scale / skeleton.angle_to_radians
    return Clip(
        skeleton=skeleton,
        values=values,
        fps=float(fps) if fps else DEFAULT_FPS,
        source=str(name),
        warnings=warnings,
    )


def _value_limits(skeleton: Skeleton, angle_scale: float) -> np.ndarray:
    """(C,) largest magnitude each channel may take, in file units (see :data:`MAX_LENGTH_M`)."""
    angle = MAX_ANGLE_DEG * np.pi / 180.0 / angle_scale
    length = MAX_LENGTH_M / skeleton.length_to_metres
    return np.array([angle if c[0] == "r" else length for chans in skeleton.channels for c in chans],
                    dtype=np.float64)


def _out_of_range(name, line, bone: str, channel: str, token: str, value: float, limits_text: str):
    if not np.isfinite(value):
        return AmcError(name, line, f"bone '{bone}': value '{token}' is not finite")
    return AmcError(name, line, f"bone '{bone}': {channel} {token} is out of range (over {limits_text}); "
                                "the file is corrupt")


def _limit_text(channel: str) -> str:
    return f"{MAX_ANGLE_DEG:g} degrees" if channel[0] == "r" else f"{MAX_LENGTH_M:g} m"


def _amc_header(name, data: bytes, start: int, skeleton: Skeleton):
    """Locate the first frame; returns (byte offset, lines before it, angle scale)."""
    angle_scale = skeleton.angle_to_radians
    pos, number, n = start, 0, len(data)
    while pos < n:
        end = data.find(b"\n", pos)
        end = n if end < 0 else end
        line = data[pos:end].strip()
        number += 1
        if not line or line.startswith(b"#"):
            pass
        elif line.startswith(b":"):
            key = line.split()[0].upper()
            if key == b":DEGREES":
                angle_scale = np.pi / 180.0
            elif key == b":RADIANS":
                angle_scale = 1.0
        elif line.isdigit():
            return pos, number - 1, angle_scale
        else:
            text = decode_line(line)
            first = text.split()[0]
            if first in skeleton.names:
                raise AmcError(name, number, f"bone '{first}' before the first frame number")
            raise AmcError(name, number, f"not an AMC motion: expected ':FULLY-SPECIFIED' or a frame number, "
                                         f"got '{text[:40]}'")
        pos = end + 1
    raise AmcError(name, None, "no frames (truncated or not an AMC motion)")


_NAME_START = np.zeros(256, dtype=bool)
_NAME_START[[*range(65, 91), *range(97, 123), 95]] = True


def _is_digit(byte: int) -> bool:
    return 48 <= byte <= 57


def _chunk_end(data: bytes, pos: int, n: int) -> int:
    """End of the bulk chunk from ``pos``: the start of a frame-number line (or ``n``)."""
    end = pos + _CHUNK_BYTES
    if end >= n:
        return n
    i = data.rfind(b"\n", pos, end)
    while i > pos:  # the last frame-number line inside the chunk
        if _is_digit(data[i + 1]):
            return i + 1
        i = data.rfind(b"\n", pos, i)
    i = data.find(b"\n", end)  # one frame longer than a chunk: extend to its end
    while 0 <= i < n - 1:
        if _is_digit(data[i + 1]):
            return i + 1
        i = data.find(b"\n", i + 1)
    return n


def _amc_fast(data: bytes, bone_cols: dict, n_channels: int, *, start: int = 0, name="<amc>",
              first_line: int = 1, limits: np.ndarray | None = None, max_frames: int | None = None,
              channel_names: list | None = None):
    """Bulk parse of a regular body (every frame lists the same bones); None if irregular.

    Parses ``data[start:]`` a chunk of whole frames at a time into one preallocated
    (F, C) array. Values that are not finite or over ``limits`` raise :class:`AmcError`
    naming their line; frame ``max_frames + 1`` raises :class:`ReadLimitError`.
    """
    n = len(data)
    out = None
    filled, pos, line, prev_frame = 0, start, first_line, None
    while pos < n:
        cut = _chunk_end(data, pos, n)
        chunk = _amc_fast_chunk(data[pos:cut], bone_cols, n_channels)
        if chunk is None:
            return None
        table, pattern, widths, covered = chunk
        k, lines_per_frame = table.shape[0], len(pattern) + 1
        if prev_frame is not None and table[0, 0] != prev_frame + 1:
            return None  # the careful path explains the jump
        prev_frame = table[-1, 0]
        if max_frames is not None and filled + k > max_frames:
            raise ReadLimitError(name, line + (max_frames - filled) * lines_per_frame,
                                 f"frame {max_frames + 1}: over the limit of {max_frames} frames per clip")
        vals = table[:, 1:]
        if limits is not None:
            bad = ~(np.abs(vals) <= limits[covered])  # NaN compares False: caught here too
            if bad.any():
                r, c = np.argwhere(bad)[0]
                b = int(np.searchsorted(np.cumsum(widths), c, side="right"))
                channel = channel_names[covered[c]] if channel_names is not None else "value"
                raise _out_of_range(name, line + int(r) * lines_per_frame + 1 + b, pattern[b], channel,
                                    f"{vals[r, c]:g}", float(vals[r, c]), _limit_text(channel))
        if out is None:
            # Every frame has the same lines here, so the line count gives the frame count.
            total_lines = data.count(b"\n", pos) + (0 if data.endswith(b"\n") else 1)
            out = np.empty((total_lines // lines_per_frame + 1, n_channels))
        if filled + k > out.shape[0]:
            return None  # frames of another shape later on: the careful path reads them
        out[filled:filled + k, covered] = vals
        filled += k
        line += k * lines_per_frame
        pos = cut
    return None if out is None else out[:filled]


def _amc_fast_chunk(raw: bytes, bone_cols: dict, n_channels: int):
    """One chunk of whole frames → (table (k, 1 + C), bone names, dof counts, columns), or None.

    Works on the raw bytes with numpy: line starts, the bone name at the head of
    each line (compared as a byte matrix against the first frame's), the token
    count of every line, then one C-level numeric parse with one row per frame.
    """
    b = np.frombuffer(raw, dtype=np.uint8)
    if b.size == 0:
        return None
    newline = np.flatnonzero(b == 10)
    starts = np.concatenate(([0], newline + 1))
    starts = starts[starts < b.size]
    head = b[starts]
    if (head <= 32).any():
        return None  # blank lines or indentation: the careful path handles them
    is_name = _NAME_START[head]
    marker_lines = np.flatnonzero(~is_name)
    n_frames = marker_lines.size
    if n_frames == 0 or marker_lines[0] != 0:
        return None
    per_frame = int(marker_lines[1]) - 1 if n_frames > 1 else int(starts.size) - 1
    if per_frame < 1 or starts.size != n_frames * (per_frame + 1):
        return None
    if not np.array_equal(marker_lines, np.arange(n_frames) * (per_frame + 1)):
        return None
    # Token count of every line: token starts summed over each line's bytes.
    solid = b > 32  # blank = space, tab, CR, LF (and other control bytes, as str.split does)
    token_start = solid.copy()
    token_start[1:] &= ~solid[:-1]
    counts = np.add.reduceat(token_start.view(np.uint8), starts, dtype=np.int32)
    del token_start
    # Bone names: the first token of each bone line, read a byte column at a time.
    name_lines = starts[is_name]
    ref_length = np.array([len(raw[st:st + 256].split(None, 1)[0]) for st in name_lines[:per_frame].tolist()])
    width = int(ref_length.max())
    ref = np.zeros((per_frame, width), dtype=np.uint8)
    length = np.zeros(name_lines.size, dtype=np.int64)
    inside = np.ones(name_lines.size, dtype=bool)
    for k in range(width + 1):  # a dozen columns, each vectorised over all lines
        column = b[np.minimum(name_lines + k, b.size - 1)]
        inside &= column > 32
        length += inside
        if k < width:
            table_k = column.reshape(n_frames, per_frame)
            ref[:, k] = np.where(k < ref_length, table_k[0], 0)
            if not (table_k[:, k < ref_length] == table_k[0, k < ref_length]).all():
                return None
    if not np.array_equal(length.reshape(n_frames, per_frame), np.broadcast_to(ref_length, (n_frames, per_frame))):
        return None
    pattern = [decode_line(bytes(row[:n])) for row, n in zip(ref, ref_length)]
    if len(set(pattern)) != per_frame or any(name not in bone_cols for name in pattern):
        return None
    widths = [len(bone_cols[name]) for name in pattern]
    if 0 in widths:
        return None
    covered = np.concatenate([bone_cols[name] for name in pattern])
    if covered.size != n_channels:
        return None  # some bone with dof never appears: the careful path warns and holds it
    # Token count of every line must be exactly 1 (frame number) or 1 + dof (bone line).
    expected = np.tile(np.array([1] + [1 + w for w in widths]), n_frames)
    if not np.array_equal(counts, expected):
        return None
    # Blank the names and join each frame's lines into one row, then parse in C.
    numeric = np.maximum(b, np.uint8(32))  # every blank byte becomes a space
    shortest = int(ref_length.min())
    for k in range(width):
        numeric[name_lines + k if k < shortest else name_lines[length > k] + k] = 32
    numeric[starts[marker_lines[1:]] - 1] = 10
    row = 1 + sum(widths)
    try:
        table = np.loadtxt(_io.BytesIO(numeric.tobytes()), dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        return None
    if table.shape != (n_frames, row):
        return None
    frame_numbers = table[:, 0]
    if n_frames > 1 and not np.all(np.diff(frame_numbers) == 1):
        return None  # the careful path explains the jump
    return table, pattern, widths, covered


class _Rows:
    """A growing (n, width) float64 array: rows appended in place, doubling when full."""

    def __init__(self, width: int):
        self.buf = np.empty((1024, width))
        self.n = 0

    def append(self, row: np.ndarray) -> None:
        if self.n == self.buf.shape[0]:
            grown = np.empty((2 * self.n, self.buf.shape[1]))
            grown[:self.n] = self.buf
            self.buf = grown
        self.buf[self.n] = row
        self.n += 1

    def array(self) -> np.ndarray:
        return self.buf[:self.n]


def _summarise(name: str, items: list[str], one, many) -> list[str]:
    """One warning per item up to three; past that one line with the count and the first few."""
    if len(items) <= 3:
        return [one(item) for item in items]
    shown = ", ".join(items[:5])
    return [many(len(items), shown + (", ..." if len(items) > 5 else ""))]


def _amc_slow(name, data: bytes, start: int, line_offset: int, bone_cols: dict, skeleton: Skeleton, *,
              limits: np.ndarray | None = None, max_frames: int | None = None):
    """Line-by-line parse of ``data[start:]``: the first bad line raises; absent bones are held."""
    base = _base(name)
    n_channels = skeleton.n_channels
    rows = _Rows(n_channels)
    current = np.zeros(n_channels)
    present: set[str] = set()
    absent_counts: dict[str, int] = {}
    n_frames, last_frame, first_jump = 0, None, None
    dof_bones = [bone for bone, cols in bone_cols.items() if len(cols)]
    asf_name = _base(skeleton.source) if skeleton.source else "the skeleton"
    channel_names = [c for chans in skeleton.channels for c in chans]

    def close_frame():
        for bone in dof_bones:
            if bone not in present:
                absent_counts[bone] = absent_counts.get(bone, 0) + 1
        rows.append(current)

    last_line = number = line_offset
    pos, n = start, len(data)
    while pos < n:
        end = data.find(b"\n", pos)
        end = n if end < 0 else end
        tokens = decode_line(data[pos:end]).split()
        pos = end + 1
        number += 1
        if not tokens or tokens[0].startswith("#"):
            continue
        last_line = number
        head = tokens[0]
        if head.isdigit() and len(tokens) == 1:
            if len(head) > 15:  # int() of thousands of digits raises; no clip has 10^15 frames
                raise AmcError(name, number, f"frame number {head[:20]}... is not plausible")
            if n_frames:
                close_frame()
            if max_frames is not None and n_frames >= max_frames:
                raise ReadLimitError(name, number, f"frame {max_frames + 1}: over the limit of "
                                                   f"{max_frames} frames per clip")
            frame = int(head)
            if last_frame is not None and frame != last_frame + 1 and first_jump is None:
                first_jump = (last_frame, frame)
            last_frame = frame
            n_frames += 1
            present = set()
            continue
        if not n_frames:
            raise AmcError(name, number, f"expected a frame number, got '{head[:40]}'")
        if head not in bone_cols:
            if head[0].isdigit() or head[0] in "+-.":
                raise AmcError(name, number, f"expected a bone name or frame number, got '{head[:40]}'")
            raise AmcError(name, number, f"unknown bone '{head}' (not in {asf_name})")
        if head in present:
            raise AmcError(name, number, f"bone '{head}' appears twice in frame {last_frame}")
        cols = bone_cols[head]
        if len(tokens) - 1 != len(cols):
            if len(cols) == 0:
                raise AmcError(name, number, f"bone '{head}' has no dof in {asf_name} but has {len(tokens) - 1} values here")
            raise AmcError(name, number, f"bone '{head}' expects {len(cols)} value{'s' if len(cols) != 1 else ''}, got {len(tokens) - 1}")
        for col, token in zip(cols, tokens[1:]):
            value = _float(token, name, number, f"bone '{head}'", AmcError)
            if limits is not None and not abs(value) <= limits[col]:
                channel = channel_names[col]
                raise _out_of_range(name, number, head, channel, token, value, _limit_text(channel))
            current[col] = value
        present.add(head)
    if not n_frames:
        raise AmcError(name, None, "no frames")
    missing_last = [bone for bone in dof_bones if bone not in present]
    if missing_last and len(present) > 0 and not data.endswith((b"\n", b"\r")):
        raise AmcError(name, last_line, f"file ends in the middle of frame {last_frame} (truncated?)")
    if missing_last and n_frames > 1 and len(missing_last) == len(dof_bones):
        raise AmcError(name, last_line, f"frame {last_frame} has no bone values (truncated?)")
    close_frame()

    total = rows.n
    never = [bone for bone, count in absent_counts.items() if count == total]
    partial = [bone for bone, count in absent_counts.items() if count < total]
    warnings = _summarise(
        base, never,
        lambda bone: f"{base}: bone '{bone}' never appears; held at its rest pose",
        lambda count, shown: f"{base}: {count} bones of {asf_name} never appear ({shown}); "
                             "held at their rest pose")
    warnings += _summarise(
        base, partial,
        lambda bone: (f"{base}: bone '{bone}' is absent from {absent_counts[bone]} of {total} frames; "
                      "its previous value is held"),
        lambda count, shown: (f"{base}: {count} bones are absent from some of the {total} frames ({shown}); "
                              "their previous values are held"))
    if first_jump is not None:
        warnings.append(f"{base}: frame numbers jump from {first_jump[0]} to {first_jump[1]}; "
                        "frames are used in file order")
    return rows.array(), tuple(warnings)


def _base(name) -> str:
    return str(name).replace("\\", "/").rsplit("/", 1)[-1]


# --- dispatch entry ----------------------------------------------------------------

def read_bytes(data: bytes, name: str, skeleton: bytes | None, skeleton_name: str | None, options) -> Clip:
    """Format-table entry for ``.amc``: the motion's and its skeleton's bytes → :class:`Clip`."""
    if skeleton is None:
        raise UsageError(f"{_base(name)}: an .amc motion needs its .asf skeleton; none was given")
    mapping = load_mapping(options.mapping) if options.mapping else None
    sk = parse_asf(skeleton, skeleton_name or "<asf>", mapping=mapping)
    return parse_amc(data, name, sk, fps=options.fps, max_frames=options.max_frames)
