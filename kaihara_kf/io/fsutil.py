"""Atomic file output: write to a temporary sibling, fsync, then rename.

A killed process therefore leaves either the old file or the new one, never a
half-written one (temporary names start with ``.`` and end with ``.part``).

Any operating-system failure (the path is a directory or a device, the folder is
read-only, the disk is full) is an :class:`kaihara_kf.errors.OutputError` naming
the path, and the temporary file is removed.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from ..errors import OutputError

__all__ = ["atomic_write_bytes", "atomic_write_text", "write_temp"]


def _check_target(path: Path) -> None:
    try:
        st = path.stat()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputError(path, exc.strerror or exc) from None
    if stat.S_ISDIR(st.st_mode):
        raise OutputError(path, "is a directory; name a file inside it")
    if not stat.S_ISREG(st.st_mode):
        # Renaming over a device or FIFO would replace the node itself (as root: /dev/full).
        raise OutputError(path, "is not a regular file (a device, FIFO or socket); name a regular file")


def write_temp(path, data: bytes) -> str:
    """``data`` in a fsynced temporary sibling of ``path`` (``.NAME.<random>.part``); its name.

    The caller renames it into place (:func:`atomic_write_bytes`, or a group of files
    renamed in an order of its own: :mod:`kaihara_kf.archive.outputs`). Raises
    :class:`OutputError` naming ``path``; nothing is left behind then.
    """
    path = Path(path)
    _check_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        raise OutputError(path, exc.strerror or exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o644)  # mkstemp makes 0600; outputs are meant to be shared and served
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException as exc:
        _discard(tmp)
        if isinstance(exc, OSError):
            raise OutputError(path, exc.strerror or exc) from None
        raise
    return tmp


def atomic_write_bytes(path, data: bytes) -> Path:
    path = Path(path)
    tmp = write_temp(path, data)
    try:
        os.replace(tmp, path)
    except BaseException as exc:
        _discard(tmp)
        if isinstance(exc, OSError):
            raise OutputError(path, exc.strerror or exc) from None
        raise
    return path


def _discard(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


def atomic_write_text(path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))
