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
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..io import FILE_KINDS, FORMATS, PathError, ReadLimitError, check_path, read_bounded, skeleton_suffixes
from ..io.mapping import UserMapping, load_mapping
from ..options import SETTINGS_FILE, SETTINGS_GROUPS, RequestOptions, check_option, names

__all__ = ["SETTINGS_FILE", "KEYS", "ClipOptions", "FolderSettings", "root_settings", "folder_settings",
           "parse_settings", "overlay_settings", "check_skeleton_name", "mapping_from_bytes", "shown_options",
           "hashed_options"]

#: Largest settings file read (a settings file is a few lines): the "settings" row of io.FILE_KINDS.
MAX_SETTINGS_BYTES = FILE_KINDS["settings"].max_bytes

#: The keys a settings file (and the command line, for every clip) may set.
KEYS: tuple[str, ...] = names(*SETTINGS_GROUPS)

#: A clip's options are one request's (:class:`kaihara_kf.options.RequestOptions`): only
#: the read and select ones are set here; the skeleton travels as bytes beside the motion
#: (or as its key in object storage), ``mapping`` is the parsed
#: :class:`~kaihara_kf.io.mapping.UserMapping`. The old name stays for this release.
ClipOptions = RequestOptions


@dataclass(frozen=True)
class FolderSettings:
    """What applies to the clips of one folder.

    options : the merged :class:`~kaihara_kf.options.RequestOptions` (read and select ones).
    skeleton : the ``.asf`` every ``.amc`` here uses, or None (companion rule): a real path,
        or (SRC in object storage) its key relative to SRC.
    files : the ``kaihara.toml`` files that contributed, relative to SRC, farthest first.
    """

    options: RequestOptions = field(default_factory=RequestOptions)
    skeleton: Path | None = None
    files: tuple[str, ...] = ()


def root_settings(values: dict | None) -> FolderSettings:
    """The command line's options as the settings of SRC's parent (paths relative to the cwd).

    ``values``: ``{name: value}`` for names in :data:`KEYS`; ``None`` values are unset.
    """
    values = {k: v for k, v in (values or {}).items() if v is not None}
    unknown = sorted(set(values) - set(KEYS))
    if unknown:
        raise UsageError(f"archive: unknown option(s) {', '.join(unknown)}; known: {', '.join(KEYS)}")
    opts: dict[str, Any] = {}
    skeleton = None
    for key, value in values.items():
        if key in ("skeleton", "mapping"):
            path = Path(value).expanduser()
            try:
                check_path(path, key)  # missing, a FIFO, a device, a folder, too large: said as such
            except (PathError, ReadLimitError) as exc:
                raise UsageError(f"{key} {value}: {exc.detail}", option=key) from None
            path = path.resolve()
            if key == "skeleton":
                skeleton = _check_skeleton(path, key)
            else:
                opts[key] = _check_mapping(path)
        else:
            opts[key] = check_option(key, value)
    return FolderSettings(options=RequestOptions(**opts), skeleton=skeleton)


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

    def resolve(key: str, value: str, label: str):
        target = Path(os.path.realpath(folder / value))
        if not _inside(target, src):
            raise UsageError(f"{label}: '{value}' leaves SRC; keep skeletons and mappings inside SRC")
        try:
            check_path(target, key)
        except (PathError, ReadLimitError) as exc:
            beside = f" beside {SETTINGS_FILE}" if exc.detail == "no such file" else ""
            raise UsageError(f"{label}: '{value}': {exc.detail}{beside}", option=key) from None
        if key == "skeleton":
            return _check_skeleton(target, label)
        return _check_mapping(target, _rel_name(target, src))

    return overlay_settings(parent, parse_settings(raw, name), name, resolve)


def parse_settings(raw: bytes, name: str) -> dict:
    """A settings file's bytes as a table; a one-line :class:`UsageError` naming ``name`` otherwise."""
    import tomllib  # only where a settings file exists: importing the archive stays light (a test checks)

    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise UsageError(f"{name}: not UTF-8 text; a settings file is TOML") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{name}: not valid TOML: {exc}") from None


def overlay_settings(parent: FolderSettings, data: dict, name: str, resolve) -> FolderSettings:
    """``parent`` with the keys of one settings file (``name``: how messages name it).

    ``resolve(key, value, label)`` turns a ``skeleton`` or ``mapping`` value (a name
    relative to the file's folder) into what the clips carry: the skeleton's place
    (a real path, or a key in object storage) or the parsed mapping; it raises a
    :class:`UsageError` starting with ``label`` for one that leaves SRC or is missing.
    """
    opts: dict[str, Any] = {}
    skeleton = parent.skeleton
    for key, value in data.items():
        if key not in KEYS:
            raise UsageError(f"{name}: unknown key '{key}'; known keys: {', '.join(KEYS)}")
        label = f"{name}: {key}"
        if isinstance(value, (dict, list)):
            raise UsageError(f"{label}: expected a single value, got a {type(value).__name__}")
        if key in ("skeleton", "mapping"):
            if not isinstance(value, str) or not value.strip():
                raise UsageError(f"{label}: expected a file name relative to this file's folder")
            target = resolve(key, value, label)
            if key == "skeleton":
                skeleton = target
            else:
                opts[key] = target
        else:
            opts[key] = check_option(key, value, label=label)
    return FolderSettings(options=replace(parent.options, **opts), skeleton=skeleton,
                          files=parent.files + (name,))


def _check_skeleton(path, label: str):
    """A skeleton given for a folder's clips has a skeleton suffix of :data:`kaihara_kf.io.FORMATS`."""
    if os.path.splitext(str(path))[1].lower() not in skeleton_suffixes():
        kinds = " or ".join(f"a {f.skeleton_suffix} file for {f.suffix} clips"
                            for f in FORMATS.values() if f.needs_skeleton)
        # The command line's label is the option's name (the shell adds how to set it);
        # a settings file's label names the file and key, which says where to fix it.
        raise UsageError(f"{label}: {str(path).rsplit('/', 1)[-1]}: a skeleton is {kinds}",
                         option="skeleton" if label == "skeleton" else None)
    return path


def _check_mapping(path: Path, shown: str | None = None) -> UserMapping:
    """Read and parse the mapping here, once: a bad one stops the run before any work (exit 2),
    and workers get the parsed mapping with each clip, never a path to open.

    ``shown`` names it in the manifest and in messages (SRC-relative for a kaihara.toml's).
    """
    return replace(load_mapping(path), path=shown or str(path))


def _rel_name(path: Path, src: Path) -> str:
    try:
        return path.relative_to(src).as_posix()
    except ValueError:
        return str(path)


def _name(rel: str) -> str:
    return f"{rel}/{SETTINGS_FILE}" if rel else SETTINGS_FILE


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def check_skeleton_name(name: str, label: str) -> str:
    """:func:`_check_skeleton` for a key in object storage."""
    return _check_skeleton(name, label)


def mapping_from_bytes(raw: bytes, shown: str) -> UserMapping:
    """A mapping read from object storage, parsed once on the client (as :func:`_check_mapping`)."""
    from ..io.mapping import parse_mapping

    return parse_mapping(raw, shown)


def shown_options(options: RequestOptions) -> dict:
    """The options that are set, JSON-able, as the manifest and sidecars show them (a mapping by its name)."""
    opts = options.to_dict()
    if isinstance(opts.get("mapping"), UserMapping):
        opts["mapping"] = opts["mapping"].path
    return opts


def hashed_options(options: RequestOptions) -> dict:
    """The options as a clip's hash sees them: a mapping by its parsed content, not its name."""
    opts = options.to_dict()
    mapping = opts.get("mapping")
    if isinstance(mapping, UserMapping):
        import hashlib
        import json

        content = {"landmarks": {k: list(v) for k, v in sorted(mapping.landmarks.items())},
                   "family": mapping.family, "unit": mapping.unit, "up": mapping.up}
        opts["mapping"] = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()
    return opts
