"""Per-clip reader and selection options: the command line, then ``kaihara.toml`` files.

A ``kaihara.toml`` in a folder of SRC applies to that folder and everything
below it; for each key the nearest file wins, and the command line's value is
what is left where no file sets the key (the files describe their folders, the
command line the whole run)::

    # SRC/bandai/kaihara.toml
    unit = "cm"
    up = "y"
    fps = 30
    mapping = "bandai-mapping.toml"   # relative to this file's folder, inside SRC
    method = "kaihara"
    count = 12

Keys: the ``read`` and ``select`` options of :data:`kaihara_kf.options.OPTIONS`
(skeleton, fps, unit, up, mapping, method, count, delta, gamma), each checked by
:func:`kaihara_kf.options.check_option`. An unknown key, a bad value or a path
that leaves SRC is a one-line :class:`~kaihara_kf.errors.UsageError` naming the
file and the key, before any clip is rendered.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from ..errors import UsageError
from ..io import FILE_KINDS, PathError, ReadLimitError, check_path, read_bounded

__all__ = ["SETTINGS_FILE", "KEYS", "ClipOptions", "FolderSettings", "root_settings", "folder_settings"]

SETTINGS_FILE = "kaihara.toml"
#: Largest settings file read (a settings file is a few lines): the "settings" row of io.FILE_KINDS.
MAX_SETTINGS_BYTES = FILE_KINDS["settings"].max_bytes


def _keys() -> tuple[str, ...]:
    from ..options import OPTIONS

    return tuple(o.name for o in OPTIONS if o.group in ("read", "select"))


KEYS: tuple[str, ...] = _keys()


@dataclass(frozen=True)
class ClipOptions:
    """Reader and selection options for one clip; ``None``: the file's own value or the default.

    mapping : absolute path of a TOML landmark mapping, or None.
    The skeleton is not here: it travels as bytes beside the motion.
    """

    fps: float | None = None
    unit: str | float | None = None
    up: str | None = None
    mapping: str | None = None
    method: str | None = None
    count: int | None = None
    delta: float | None = None
    gamma: float | None = None

    def to_dict(self) -> dict:
        """The options that are set (for the manifest and the hash)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def read_kwargs(self) -> dict:
        return {k: getattr(self, k) for k in ("fps", "unit", "up", "mapping")}

    def select_kwargs(self) -> dict:
        return {k: getattr(self, k) for k in ("method", "count", "delta", "gamma")}


@dataclass(frozen=True)
class FolderSettings:
    """What applies to the clips of one folder.

    options : the merged :class:`ClipOptions`.
    skeleton : absolute path of the ``.asf`` every ``.amc`` here uses, or None (companion rule).
    files : the ``kaihara.toml`` files that contributed, relative to SRC, farthest first.
    """

    options: ClipOptions = field(default_factory=ClipOptions)
    skeleton: Path | None = None
    files: tuple[str, ...] = ()


def root_settings(values: dict | None) -> FolderSettings:
    """The command line's options as the settings of SRC's parent (paths relative to the cwd).

    ``values``: ``{name: value}`` for names in :data:`KEYS`; ``None`` values are unset.
    """
    from ..options import check_option

    values = {k: v for k, v in (values or {}).items() if v is not None}
    unknown = sorted(set(values) - set(KEYS))
    if unknown:
        raise UsageError(f"archive: unknown option(s) {', '.join(unknown)}; known: {', '.join(KEYS)}")
    opts, skeleton = {}, None
    for key, value in values.items():
        label = f"--{key}"
        if key in ("skeleton", "mapping"):
            path = Path(value).expanduser()
            try:
                check_path(path, key)  # missing, a FIFO, a device, a folder, too large: said as such
            except (PathError, ReadLimitError) as exc:
                raise UsageError(f"{label} {value}: {exc.detail}", option=key) from None
            path = path.resolve()
            if key == "skeleton":
                skeleton = _check_skeleton(path, label)
            else:
                opts[key] = _check_mapping(path, label)
        else:
            opts[key] = check_option(key, value, label=label)
    return FolderSettings(options=ClipOptions(**opts), skeleton=skeleton)


def folder_settings(parent: FolderSettings, folder: Path, src: Path, rel: str) -> FolderSettings:
    """``parent`` overlaid with ``folder/kaihara.toml`` when there is one.

    folder : the folder's real path (inside ``src``, SRC's real path).
    rel : the folder's path relative to SRC as the user sees it ('' for SRC itself).
    """
    path = folder / SETTINGS_FILE
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return parent
    except OSError as exc:
        raise UsageError(f"{_name(rel)}: cannot read: {exc.strerror or exc}") from None
    name = _name(rel)
    if stat.S_ISLNK(st.st_mode):
        target = Path(os.path.realpath(path))
        if not _inside(target, src):
            raise UsageError(f"{name}: a link to outside SRC; put the settings file itself in SRC")
        st = os.stat(target)
        path = target
    try:
        raw = read_bounded(path, "settings")  # regular files only, a few kB (FILE_KINDS)
    except (PathError, ReadLimitError) as exc:
        raise UsageError(f"{name}: {exc.detail}") from None
    import tomllib

    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise UsageError(f"{name}: not UTF-8 text; a settings file is TOML") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{name}: not valid TOML: {exc}") from None
    return _overlay(parent, data, name, folder, src)


def _overlay(parent: FolderSettings, data: dict, name: str, folder: Path, src: Path) -> FolderSettings:
    from ..options import check_option

    opts, skeleton = {}, parent.skeleton
    for key, value in data.items():
        if key not in KEYS:
            raise UsageError(f"{name}: unknown key '{key}'; known keys: {', '.join(KEYS)}")
        label = f"{name}: {key}"
        if isinstance(value, (dict, list)):
            raise UsageError(f"{label}: expected a single value, got a {type(value).__name__}")
        if key in ("skeleton", "mapping"):
            if not isinstance(value, str) or not value.strip():
                raise UsageError(f"{label}: expected a file name relative to this file's folder")
            target = Path(os.path.realpath(folder / value))
            if not _inside(target, src):
                raise UsageError(f"{label}: '{value}' leaves SRC; keep skeletons and mappings inside SRC")
            try:
                check_path(target, key)
            except (PathError, ReadLimitError) as exc:
                beside = f" beside {SETTINGS_FILE}" if exc.detail == "no such file" else ""
                raise UsageError(f"{label}: '{value}': {exc.detail}{beside}", option=key) from None
            if key == "skeleton":
                skeleton = _check_skeleton(target, label)
            else:
                opts[key] = _check_mapping(target, label)
        else:
            opts[key] = check_option(key, value, label=label)
    return FolderSettings(options=replace(parent.options, **opts), skeleton=skeleton,
                          files=parent.files + (name,))


def _check_skeleton(path: Path, label: str) -> Path:
    if path.suffix.lower() != ".asf":
        raise UsageError(f"{label}: {path.name}: a skeleton for .amc clips is an .asf file")
    return path


def _check_mapping(path: Path, label: str) -> str:
    """Parse the mapping here, so a bad one stops the run before any work (exit 2)."""
    from ..io.mapping import load_mapping

    load_mapping(path)
    return str(path)


def _name(rel: str) -> str:
    return f"{rel}/{SETTINGS_FILE}" if rel else SETTINGS_FILE


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents
