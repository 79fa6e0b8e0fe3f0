"""Reading and decoding text motion files, with file:line errors shared by every reader."""

from __future__ import annotations

from pathlib import Path

from ..errors import UsageError

__all__ = ["read_bytes", "decode_text"]


def read_bytes(path: Path, error) -> bytes:
    """The file's bytes; a missing file is a usage error, an unreadable one ``error``."""
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a directory, expected a file") from None
    except OSError as exc:
        raise error(path, None, f"cannot read: {exc.strerror or exc}") from None


def decode_text(path, data: bytes, error, kind: str) -> str:
    """Bytes → text; empty files, binary junk and non-UTF-8 raise ``error`` with the line."""
    if not data.strip():
        raise error(path, None, f"empty file; expected {kind} text")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise error(path, data.count(b"\n", 0, nul) + 1, f"binary data (NUL byte): not a text {kind} file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise error(path, line, f"not UTF-8 text (byte 0x{data[exc.start]:02x})") from None
