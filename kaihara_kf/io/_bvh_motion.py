"""BVH MOTION section: the ``Frames``/``Frame Time`` headers and the frame rows.

The rows are parsed as bytes a chunk at a time into one preallocated (F, C)
array (one C-level numeric parse per chunk), so memory stays near the output's
size; a slow pass runs only to name the line of an error.
"""

from __future__ import annotations

import io as _io
import math
import re

import numpy as np

from ..errors import BvhError
from ._text import ReadLimitError

__all__ = ["FRAME_TIME_LINE", "parse_motion"]

#: The last header line of MOTION; text past it is frame rows, parsed as bytes.
FRAME_TIME_LINE = re.compile(rb"(?im)^[ \t]*frame[ \t]*time[ \t]*:")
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


def parse_motion(lines, motion_idx, n_channels, path, raw: bytes, body_start: int, *,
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
