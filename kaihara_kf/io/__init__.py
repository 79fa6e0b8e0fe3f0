"""Format readers: one table, :data:`FORMATS`, is the one place that knows formats.

Every reader takes **bytes**: :func:`read_motion_bytes` is what the service
(uploads) and the archive (bytes shipped to workers) call; :func:`read_motion`
reads files — only regular ones, bounded by ``max_bytes`` — finds the companion
skeleton by the one rule (:func:`companion_skeletons`) and calls it.

Adding a format = one module exposing ::

    read_bytes(data: bytes, name: str, skeleton: bytes | None,
               skeleton_name: str | None, options: ReadOptions) -> Clip

plus one :class:`Format` entry in :data:`FORMATS`. Everything else that knows
formats asks this module: which names are motions (:func:`is_motion`,
:func:`motion_suffixes`), which are skeletons (:func:`skeleton_suffixes`), what a
motion needs (:func:`format_for`), which motions a skeleton serves
(:func:`motions_using`), and how to say it to a user (:func:`formats_text`). The
table is read when asked, so a format registered at run time is seen everywhere.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Callable

from ..errors import InputError, UsageError
from ..options import FPS_RANGE
from ._text import FILE_KINDS, PathError, ReadLimitError, check_path, check_size, read_bounded, read_file

__all__ = [
    "ReadOptions", "Format", "FORMATS", "MOTION_SUFFIXES", "ReadLimitError",
    "read_motion", "read_motion_bytes", "companion_skeletons", "find_skeleton", "format_for",
    "FILE_KINDS", "PathError", "check_path", "read_bounded",
    "is_motion", "motion_suffixes", "skeleton_suffixes", "motions_using", "formats_text",
]


@dataclass(frozen=True)
class ReadOptions:
    """Reader overrides and limits; ``None`` means "use the file's or guess" / "no limit".

    fps : frames per second (AMC has none: 120 is CMU's rate).
    unit : a word of :data:`kaihara_kf.options.UNITS` or a float (metres per file
        unit) — BVH only.
    up : 'y' or 'z' — BVH only.
    mapping : path of a TOML landmark mapping — BVH only.
    max_bytes : largest motion (and skeleton) file read, in bytes; larger is a
        :class:`ReadLimitError` before anything is parsed.
    max_frames : most frames a motion may have; checked while parsing, so a long
        file stops at the first frame over the limit (:class:`ReadLimitError`).
    """

    fps: float | None = None
    unit: str | float | None = None
    up: str | None = None
    mapping: str | os.PathLike[str] | None = None
    max_bytes: int | None = None
    max_frames: int | None = None

    @classmethod
    def of(cls, request, *, max_bytes: int | None = None, max_frames: int | None = None) -> "ReadOptions":
        """The reader's part of a :class:`kaihara_kf.options.RequestOptions`, with the limits."""
        return cls(fps=request.fps, unit=request.unit, up=request.up, mapping=request.mapping,
                   max_bytes=max_bytes, max_frames=max_frames)


def _stem_prefix_companions(motion: Path, suffix: str, names=None) -> list[Path]:
    """``A_B_C.amc`` → ``A_B_C.asf``, ``A_B.asf``, ``A.asf``, then the folder's only ``.asf``.

    CMU names clips ``SS_TT.amc`` beside ``SS.asf``; HDM05 names them
    ``HDM_xx_<motion>_<nr>_120.amc`` beside ``HDM_xx.asf``: every ``_``-prefix of
    the stem, longest first, covers both without knowing either.
    """
    motion = Path(motion)
    parts = motion.stem.split("_")
    out = [motion.with_name("_".join(parts[:k]) + suffix) for k in range(len(parts), 0, -1)
           if "_".join(parts[:k])]
    if names is not None:  # the folder's file names from a listing (object storage), not the disk
        entries = [n for n in names if n.lower().endswith(suffix)]
    else:
        try:
            entries = [e.name for e in os.scandir(motion.parent or ".")
                       if e.name.lower().endswith(suffix) and e.is_file()]
        except OSError:
            entries = []
    if len(entries) == 1:
        only = motion.with_name(entries[0])
        if only not in out:
            out.append(only)
    return out


@dataclass(frozen=True)
class Format:
    """One motion format.

    suffix : the motion file's suffix, lower case (``.amc``).
    description : the format's name in messages.
    label : its short name (``ASF/AMC``), as ``inspect`` reports it.
    module : the reader module; its ``read_bytes`` (signature in the module doc)
        is imported only when used.
    skeleton_suffix : suffix of the separate skeleton file the motion needs, or
        None when the motion carries its own.
    companions : the companion-skeleton rule, ``(motion path, skeleton suffix, folder names
        or None) -> candidate paths`` in lookup order (None when no skeleton is needed).
    """

    suffix: str
    description: str
    module: str
    label: str = ""
    skeleton_suffix: str | None = None
    companions: Callable[..., list[Path]] | None = None

    @property
    def needs_skeleton(self) -> bool:
        return self.skeleton_suffix is not None

    def read_bytes(self, data: bytes, name: str, skeleton: bytes | None = None,
                   skeleton_name: str | None = None, options: ReadOptions | None = None):
        """Parse ``data`` (and its skeleton's bytes) into a :class:`~kaihara_kf.model.Clip`."""
        reader = import_module(self.module).read_bytes
        return reader(data, name, skeleton, skeleton_name, options or ReadOptions())


#: suffix -> format; the one table (motion suffixes, skeleton rule, reader).
FORMATS: dict[str, Format] = {
    ".amc": Format(".amc", "Acclaim motion (with an .asf skeleton)", "kaihara_kf.io.asfamc", "ASF/AMC",
                   skeleton_suffix=".asf", companions=_stem_prefix_companions),
    ".bvh": Format(".bvh", "Biovision hierarchy", "kaihara_kf.io.bvh", "BVH"),
}


def __getattr__(name: str):
    # MOTION_SUFFIXES is read from the table when asked (PEP 562), never a stale copy.
    if name == "MOTION_SUFFIXES":
        return motion_suffixes()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def motion_suffixes() -> tuple[str, ...]:
    """The motion suffixes of :data:`FORMATS`, lower case (``('.amc', '.bvh')``)."""
    return tuple(FORMATS)


def skeleton_suffixes() -> tuple[str, ...]:
    """The suffixes of separate skeleton files some formats need (``('.asf',)``)."""
    return tuple(dict.fromkeys(f.skeleton_suffix for f in FORMATS.values() if f.skeleton_suffix))


def _base(name) -> str:
    return str(name).replace("\\", "/").rsplit("/", 1)[-1]


def _suffix(name) -> str:
    return os.path.splitext(_base(name))[1].lower()


def is_motion(name) -> bool:
    """Whether a file name has a motion suffix of :data:`FORMATS` (any case)."""
    return _suffix(name) in FORMATS


def formats_text(sep: str = ", ") -> str:
    """The motion suffixes for messages and help (``.amc, .bvh``)."""
    return sep.join(FORMATS)


def format_for(name) -> Format:
    """The :class:`Format` of a file name by its suffix; :class:`UsageError` if unknown."""
    base = _base(name)
    suffix = _suffix(name)
    fmt = FORMATS.get(suffix)
    if fmt is None:
        raise UsageError(f"{base or '<motion>'}: unknown motion format '{suffix or '(none)'}'; "
                         f"known: {', '.join(sorted(FORMATS))}")
    return fmt


def _check_skeleton_name(fmt: Format, motion_name, skeleton_name) -> None:
    """The one skeleton rule: a format that needs one takes its own suffix; others take none."""
    if not fmt.needs_skeleton:
        raise UsageError(f"{_base(motion_name)} carries its own skeleton; no separate skeleton is read "
                         f"for a {fmt.suffix} file", option="skeleton")
    if _suffix(skeleton_name) != fmt.skeleton_suffix:
        raise UsageError(f"{_base(skeleton_name)}: a {fmt.suffix} motion needs a {fmt.skeleton_suffix} skeleton",
                         option="skeleton")


def companion_skeletons(motion_path, names=None) -> list[Path]:
    """Candidate skeleton paths for a motion file, in lookup order (``[]`` if it needs none).

    ``names``: the file names in the motion's folder, where they come from a listing
    (object storage) rather than the disk.
    """
    fmt = format_for(motion_path)
    if fmt.companions is None or fmt.skeleton_suffix is None:
        return []
    return list(fmt.companions(Path(motion_path), fmt.skeleton_suffix, names))


def motions_using(skeleton_path) -> list[Path]:
    """The motion files beside a skeleton whose companion rule finds that skeleton, sorted."""
    skeleton = Path(skeleton_path)
    wanted = os.path.realpath(skeleton)
    try:
        entries = sorted(e.name for e in os.scandir(skeleton.parent or "."))
    except OSError:
        return []
    out = []
    for name in entries:
        fmt = FORMATS.get(_suffix(name))
        if fmt is None or fmt.skeleton_suffix != _suffix(skeleton):
            continue
        try:
            if os.path.realpath(find_skeleton(skeleton.with_name(name))) == wanted:
                out.append(skeleton.with_name(name))
        except UsageError:
            continue
    return out


def find_skeleton(motion_path) -> Path:
    """The first of :func:`companion_skeletons` that is a regular file; :class:`UsageError`
    listing what was tried otherwise."""
    motion = Path(motion_path)
    fmt = format_for(motion)
    if not fmt.needs_skeleton:
        raise UsageError(f"{motion.name}: a {fmt.suffix} file carries its own skeleton")
    candidates = companion_skeletons(motion)
    suffix = fmt.skeleton_suffix or ""
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    tried = " or ".join(c.name for c in candidates)
    try:
        others = sorted(e.name for e in os.scandir(motion.parent or ".")
                        if e.name.lower().endswith(suffix) and e.is_file())
    except OSError:
        others = []
    odd = [c.name for c in candidates if os.path.exists(c) and not c.is_file()]
    if odd:
        tried += f" ({', '.join(odd)}: not a regular file)"
    if not others:
        folder = f"the folder has no {suffix} file"
    else:
        shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
        folder = f"the folder has {len(others)} {suffix} files ({shown}), so none is assumed"
    raise UsageError(f"{motion.name}: no skeleton given; {tried} not found in {motion.parent}, and {folder}; "
                     f"name its {suffix} skeleton", option="skeleton")


def _check_options(options: ReadOptions) -> ReadOptions:
    """Range checks the readers rely on (the CLI and service check too; this is the floor)."""
    if options.fps is not None:
        lo, hi = FPS_RANGE
        fps = options.fps
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not lo <= fps <= hi:
            raise UsageError(f"fps {str(fps)[:40]}: must be from {lo:g} to {hi:g}", option="fps")
    for field in ("max_bytes", "max_frames"):
        value = getattr(options, field)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise UsageError(f"{field} {str(value)[:40]}: must be a whole number of at least 1")
    return options


def read_motion_bytes(data: bytes, name: str, *, skeleton: bytes | None = None,
                      skeleton_name: str | None = None, options: ReadOptions | None = None):
    """Parse a motion held in memory into a :class:`~kaihara_kf.model.Clip`.

    Parameters
    ----------
    data : the motion file's bytes.
    name : its file name: the suffix picks the format and errors read ``name:line: ...``.
    skeleton, skeleton_name : the skeleton file's bytes and name, for formats that need one.
    options : :class:`ReadOptions`; ``max_bytes`` applies to both byte strings.
    """
    options = _check_options(options or ReadOptions())
    fmt = format_for(name)
    check_size(_base(name), len(data), options.max_bytes)
    if fmt.needs_skeleton and skeleton is None:
        raise UsageError(f"{_base(name)}: a {fmt.suffix} motion needs its {fmt.skeleton_suffix} "
                         f"skeleton; none was given", option="skeleton")
    if skeleton is not None:
        skeleton_name = skeleton_name or os.path.splitext(str(name))[0] + (fmt.skeleton_suffix or "")
        _check_skeleton_name(fmt, name, skeleton_name)
        check_size(_base(skeleton_name), len(skeleton), options.max_bytes)
    return fmt.read_bytes(data, str(name), skeleton, skeleton_name, options)


def read_motion(path, skeleton=None, options: ReadOptions | None = None):
    """Read a motion file (and its skeleton where the format needs one) into a Clip.

    Only regular files are read (a FIFO, device or directory is a :class:`UsageError`
    saying so); the skeleton defaults to the first of :func:`companion_skeletons`.
    """
    options = _check_options(options or ReadOptions())
    path = Path(path)
    fmt = format_for(path)
    data = read_file(path, InputError, max_bytes=options.max_bytes, what="motion file")
    if skeleton is not None and not fmt.needs_skeleton:
        _check_skeleton_name(fmt, path, skeleton)
    sk_bytes = sk_name = None
    if fmt.needs_skeleton:
        sk_path = Path(skeleton) if skeleton is not None else find_skeleton(path)
        # Read first: a FIFO, a device or a missing path is named as such, not as a wrong suffix.
        sk_bytes = read_file(sk_path, InputError, max_bytes=options.max_bytes, what="skeleton file")
        _check_skeleton_name(fmt, path, sk_path)
        sk_name = str(sk_path)
    return fmt.read_bytes(data, str(path), sk_bytes, sk_name, options)
