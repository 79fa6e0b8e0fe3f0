"""Reading and decoding the files the tool reads, with one-line errors shared by every reader.

:func:`read_bounded` is the one way a file named by the user is read: motions,
skeletons, mappings, scene presets, ``kaihara.toml`` settings, and any path an
option takes later (token files, templates). Only regular files are read: a
FIFO, a device, a socket or a directory is named for what it is (and never
opened, so nothing blocks). Each kind of file has a size bound in
:data:`FILE_KINDS` (a scene is a few kB), checked on the size the file reports
and again while reading (a file that grows meanwhile). Missing paths, special
files and wrong suffixes are :class:`PathError` (a ``UsageError``), files over
the bound :class:`ReadLimitError`: both exit 2, and both carry ``option``, the
option (``scene``, ``mapping``, ...) whose value was the path.

Decoding accepts any byte in comments and names: these are ASCII formats, and
real files carry Latin-1 bytes (HDM05's ``ü``); each line is UTF-8 when it
decodes as such, Latin-1 otherwise, so the same bytes give the same name in a
skeleton and its motion.
"""

from __future__ import annotations

import math
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError, UsageError

__all__ = ["MAX_LENGTH_M", "MAX_ANGLE_DEG", "ReadLimitError", "PathError", "FileKind", "FILE_KINDS",
           "check_path", "read_bounded", "read_file", "file_kind", "decode_text", "decode_line",
           "normalise_newlines", "check_size", "check_text", "strip_bom", "WORD", "numbers", "misspelled",
           "parse_number"]

_BOM = b"\xef\xbb\xbf"

#: Largest length or translation a file may give, in metres (100 km): past it a value
#: is corruption, and squaring it in the renderer would overflow.
MAX_LENGTH_M = 1e5
#: Largest angle a file may give, in degrees (about 2,800 turns).
MAX_ANGLE_DEG = 1e6


class ReadLimitError(InputError):
    """A file over a read limit (its kind's bound, ``ReadOptions.max_bytes`` or ``max_frames``)."""

    http_status = 413
    outcome = "over_limit"


class PathError(UsageError):
    """A path that cannot be a file of its kind: missing, not a regular file, a wrong suffix.

    ``path`` is the path as given, ``detail`` what is wrong with it (so a shell can
    put its own label in front: ``a/kaihara.toml: mapping: 'm.toml': ...``).
    """

    def __init__(self, path, detail: str, *, option: str | None = None):
        self.path = str(path)
        self.detail = " ".join(str(detail).split())
        super().__init__(f"{self.path}: {self.detail}", option=option)


@dataclass(frozen=True)
class FileKind:
    """One kind of file the tool reads.

    what : its name in messages ("scene file").
    max_bytes : the largest such file read, or None where the caller's limit
        (``ReadOptions.max_bytes``) is the only one.
    suffixes : the suffixes it may have, lower case; empty: any.
    option : the option in :data:`kaihara_kf.options.OPTIONS` whose value names it, if any.
    """

    what: str
    max_bytes: int | None = None
    suffixes: tuple[str, ...] = ()
    option: str | None = None


#: Every kind of file read, with its bound: the one table (a new path option adds a row).
FILE_KINDS: dict[str, FileKind] = {
    # Motions are as long as the capture: bounded by ReadOptions.max_bytes (the archive
    # and the service set it); their suffixes are the format table's (io.FORMATS).
    "motion": FileKind("motion file"),
    # CMU's skeletons are 10-20 kB; 16 MiB holds a 100,000-bone file.
    "skeleton": FileKind("skeleton file", 16 << 20, option="skeleton"),
    "mapping": FileKind("mapping file", 1 << 20, option="mapping"),
    "scene": FileKind("scene file", 64 << 10, (".toml",), option="scene"),
    "settings": FileKind("settings file", 64 << 10, (".toml",)),
    # The service's `name: token` lines (serve --tokens): 1 MiB is some ten thousand clients.
    "tokens": FileKind("tokens file", 1 << 20, option="tokens"),
    # For options to come: a page template given by path.
    "template": FileKind("template file", 1 << 20),
}


def file_kind(mode: int) -> str | None:
    """What a non-regular file is, in words (None for a regular file)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_size(name, size: int, max_bytes: int | None, *, what: str | None = None,
               option: str | None = None) -> None:
    """:class:`ReadLimitError` when ``size`` bytes are over ``max_bytes`` (``what``: the kind's bound)."""
    if max_bytes is not None and size > max_bytes:
        bound = f" for a {what}" if what else ""
        raise ReadLimitError(name, None, f"{size} bytes is over the read limit of {max_bytes} bytes{bound}",
                             option=option)


def _limit(spec: FileKind, max_bytes: int | None) -> tuple[int | None, str | None]:
    """The bound that applies, and the kind's name when it is the kind's own bound."""
    if spec.max_bytes is not None and (max_bytes is None or spec.max_bytes < max_bytes):
        return spec.max_bytes, spec.what
    return max_bytes, None


def _regular(path: Path, mode: int, spec: FileKind) -> None:
    kind = file_kind(mode)
    if kind is not None:
        wanted = f"{spec.what} ({' or '.join(spec.suffixes)})" if spec.suffixes else spec.what
        raise PathError(path, f"is {kind}, not a regular file; give a {wanted}", option=spec.option)


def check_path(path, kind: str = "motion", *, max_bytes: int | None = None, suffixes=None,
               error=InputError) -> os.stat_result:
    """What is wrong with ``path`` as a file of ``kind``, checked without opening it.

    In order: missing, not a regular file (named: a FIFO, a device, a directory),
    over the bound (the smaller of ``max_bytes`` and the kind's), wrong suffix
    (``suffixes`` or the kind's). Returns the file's ``os.stat`` (links followed:
    a link to ``/dev/zero`` is a device). An unreadable path is ``error``.
    """
    spec = FILE_KINDS[kind]
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise PathError(path, "no such file", option=spec.option) from None
    except NotADirectoryError:
        raise PathError(path, "no such file (a folder on the way is a file)", option=spec.option) from None
    except OSError as exc:
        raise error(path, None, f"cannot read: {exc.strerror or exc}", option=spec.option) from None
    _regular(path, st.st_mode, spec)
    limit, what = _limit(spec, max_bytes)
    check_size(path, st.st_size, limit, what=what, option=spec.option)
    allowed = spec.suffixes if suffixes is None else tuple(s.lower() for s in suffixes)
    suffix = path.suffix.lower()
    if allowed and suffix not in allowed:
        has = f"ends in {suffix!r}" if suffix else "has no suffix"
        raise PathError(path, f"a {spec.what} ends in {' or '.join(allowed)}; this one {has}", option=spec.option)
    return st


def read_bounded(path, kind: str = "motion", *, max_bytes: int | None = None, suffixes=None,
                 error=InputError) -> bytes:
    """The bytes of the regular file ``path``, a file of ``kind`` (a key of :data:`FILE_KINDS`).

    Checks as :func:`check_path`, then reads at most the bound plus one byte
    (never blocking: should the path become a FIFO after the check, the open
    does not wait). ``error``: the format's :class:`InputError` for a file the
    system cannot read.
    """
    spec = FILE_KINDS[kind]
    path = Path(path)
    check_path(path, kind, max_bytes=max_bytes, suffixes=suffixes, error=error)
    limit, what = _limit(spec, max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(path, None, f"cannot read: {exc.strerror or exc}", option=spec.option) from None
    with open(fd, "rb", closefd=True) as fh:
        _regular(path, os.fstat(fd).st_mode, spec)
        try:
            data = fh.read() if limit is None else fh.read(limit + 1)
        except OSError as exc:
            raise error(path, None, f"cannot read: {exc.strerror or exc}", option=spec.option) from None
    check_size(path, len(data), limit, what=what, option=spec.option)  # the file grew since the stat
    return data


def read_file(path, error, *, max_bytes: int | None = None, what: str = "motion file") -> bytes:
    """:func:`read_bounded` by the kind's name in messages (``what="skeleton file"``)."""
    kind = next((k for k, spec in FILE_KINDS.items() if spec.what == what), "motion")
    return read_bounded(path, kind, max_bytes=max_bytes, error=error)


def strip_bom(data: bytes) -> bytes:
    return data[3:] if data.startswith(_BOM) else data


def normalise_newlines(data: bytes) -> bytes:
    """Lone CRs (classic Mac files) become LF; CRLF stays (CR is white space to the parsers)."""
    cr = data.count(b"\r")
    if cr and cr != data.count(b"\r\n"):
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    return data


def decode_line(raw: bytes) -> str:
    """One line (or name) as text: UTF-8 if it is, else Latin-1 (every byte is a character)."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


_SOLID = re.compile(rb"\S")


def check_text(name, data: bytes, error, kind: str) -> None:
    """Empty files and binary junk (a NUL byte) raise ``error`` with the line; no copy is made."""
    if _SOLID.search(data) is None:
        raise error(name, None, f"empty file; expected {kind} text")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise error(name, data.count(b"\n", 0, nul) + data.count(b"\r", 0, nul) - data.count(b"\r\n", 0, nul) + 1,
                    f"binary data (NUL byte): not a text {kind} file")


def decode_text(name, data: bytes, error, kind: str) -> str:
    """Bytes → text; empty files and binary junk raise ``error`` with the line.

    Non-UTF-8 bytes are accepted (see the module doc); a UTF-8 BOM is dropped.
    """
    data = strip_bom(data)
    check_text(name, data, error, kind)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return "".join(decode_line(line) for line in data.splitlines(keepends=True))


# --- keywords: vendor lines and typos --------------------------------------------------

#: A first word that may be a vendor keyword (ignored with a warning by the lenient
#: readers); anything else (a number, punctuation, ``Frames:``) stays an error.
WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def numbers(args) -> bool:
    """Whether every token of ``args`` is a number (``inf`` included)."""
    try:
        [float(a) for a in args]
    except ValueError:
        return False
    return True


def _edits(a: str, b: str) -> int:
    """Edit distance of two short words, a swap of neighbours counting one (JIONT, JOINT)."""
    d = [[i + j if i * j == 0 else 0 for j in range(len(b) + 1)] for i in range(len(a) + 1)]
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            d[i][j] = min(d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (a[i - 1] != b[j - 1]))
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                d[i][j] = min(d[i][j], d[i - 2][j - 2] + 1)
    return d[-1][-1]


def misspelled(word: str, args, shapes) -> str | None:
    """The keyword of ``shapes`` that ``word args`` is a typo of, or None.

    ``shapes``: keyword (upper case) -> whether a line's arguments fit it. A typo is
    a word one edit from the keyword (two for keywords of 6 letters or more) whose
    arguments fit it: ``OFSET 0 -40 0`` is OFFSET misspelled, Kinect's ``ROT x y z w``
    is one letter from ROOT but ROOT takes a name, not four numbers.
    """
    up = word.upper()[:16]
    for keyword, fits in shapes.items():
        if up != keyword and _edits(up, keyword) <= (2 if len(keyword) >= 6 else 1) and fits(args):
            return keyword
    return None


def parse_number(token: str, path, line, what: str, error) -> float:
    """``float(token)``, finite, else ``error`` naming the line."""
    try:
        value = float(token)
    except ValueError:
        raise error(path, line, f"{what}: '{token}' is not a number") from None
    if not math.isfinite(value):
        raise error(path, line, f"{what}: value '{token}' is not finite")
    return value
