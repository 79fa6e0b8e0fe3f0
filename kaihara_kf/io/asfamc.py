"""Acclaim motion (.amc) reader, and the format-table entry for ASF/AMC.

The skeleton is read by :mod:`kaihara_kf.io.asf` (re-exported here: ``read_asf``,
``parse_asf``); any conforming motion reads, with ``:DEGREES``/``:RADIANS``
headers, bones in any order, bones absent from some frames (held, with a warning).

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
from dataclasses import replace

import numpy as np

from ..errors import AmcError, UsageError
from ..model import Clip, Skeleton
from ._text import (MAX_ANGLE_DEG, MAX_LENGTH_M, ReadLimitError, check_text, decode_line, normalise_newlines,
                    parse_number, read_file)
from .asf import parse_asf, read_asf
from .mapping import as_user_mapping

# Paths and companion skeletons are kaihara_kf.io's (read_motion, find_skeleton, companion_skeletons).
__all__ = ["read_bytes", "read_asf", "read_amc", "parse_asf", "parse_amc", "DEFAULT_FPS"]

#: CMU captures at 120 Hz; AMC files carry no rate.
DEFAULT_FPS = 120.0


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
            value = parse_number(token, name, number, f"bone '{head}'", AmcError)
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
    mapping = as_user_mapping(options.mapping)
    notes: list[str] = []
    sk = parse_asf(skeleton, skeleton_name or "<asf>", mapping=mapping, warnings=notes)
    clip = parse_amc(data, name, sk, fps=options.fps, max_frames=options.max_frames)
    return replace(clip, warnings=(*notes, *clip.warnings)) if notes else clip

