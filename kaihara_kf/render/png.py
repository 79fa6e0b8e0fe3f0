"""PNG bytes from an RGB array: deterministic, no metadata, fast.

Filter "up" on every row and zlib level :data:`PNG_LEVEL`: on a 135_06 sheet
level 3 is ~8 % larger than Pillow's adaptive filtering at level 4 for about
half the time (the README's table); the bytes depend only on the pixels and zlib.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

__all__ = ["encode_png", "PNG_LEVEL"]

#: zlib level of the PNG writer (filter "up"): see the module docstring.
PNG_LEVEL = 3


def encode_png(rgb: np.ndarray, level: int = PNG_LEVEL) -> bytes:
    """``(H, W, 3) uint8`` → PNG bytes: filter "up" on every row, zlib ``level``, no metadata.

    Deterministic for a given zlib; ~2× faster than Pillow's adaptive filtering at
    level 4 for ~8 % more bytes on a sheet (README, Rendering).
    """
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    H, W = rgb.shape[:2]
    rows = rgb.reshape(H, W * 3)
    raw = np.empty((H, W * 3 + 1), dtype=np.uint8)
    raw[:, 0] = 2  # "up": each byte minus the one above (flat sheets compress well)
    raw[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=raw[1:, 1:])

    def chunk(kind: bytes, data) -> tuple:
        return struct.pack(">I", len(data)), kind, data, struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))

    ihdr = struct.pack(">IIBBBBB", W, H, 8, 2, 0, 0, 0)
    # The filtered rows go to zlib as they lie in memory, and the chunks are joined once:
    # no copy of the image or of the compressed stream on the way (same bytes).
    return b"".join((b"\x89PNG\r\n\x1a\n", *chunk(b"IHDR", ihdr), *chunk(b"IDAT", zlib.compress(raw.data, level)),
                     *chunk(b"IEND", b"")))
