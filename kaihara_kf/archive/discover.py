"""Finding the clips under SRC, and reading their bytes safely.

What is read: regular files inside SRC with a motion suffix of
:data:`kaihara_kf.io.FORMATS`. A symbolic link is followed only when
its target stays inside SRC (a link to ``/etc/passwd`` or ``/dev/zero`` is
never opened); devices, FIFOs and sockets are never opened, whatever their
name. Everything left out that a user may have meant is a *note* (one line
each, printed by the runner): names starting with ``.``, links out of SRC,
files that are not regular, and OUT when it lies inside SRC.

Reads are bounded: :func:`read_bounded` opens without following links and
without blocking, checks the file is regular and no larger than the limit,
and reads at most the limit.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from ..io import companion_skeletons, format_for, is_motion
from ..io._text import file_kind
from ..options import ARCHIVE_MAX_BYTES, spelling
from .settings import FolderSettings, folder_settings

__all__ = ["ClipSource", "Discovery", "discover", "discover_objects", "read_bounded", "Unreadable",
           "MAX_FILE_BYTES", "too_big_message"]

#: Largest motion or skeleton file read by default (the ``max_mb`` option).
MAX_FILE_BYTES = ARCHIVE_MAX_BYTES


@dataclass(frozen=True)
class ClipSource:
    """One motion found under SRC.

    source : path relative to SRC, '/'-separated (the clip's identity in the manifest).
    motion : real path of the motion file (inside SRC; a link's target); SRC in object
        storage: its key relative to SRC (a str).
    skeleton : real path of its skeleton (formats that need one, e.g. ``.amc``), or None
        (formats that carry their own, e.g. ``.bvh``, or not found); SRC in object storage:
        its key relative to SRC, or a local path given on the command line.
    skeleton_error : why a needed skeleton is missing (then the clip fails without rendering).
    stem : output base name relative to OUT (``sub/02_01`` → ``sub/02_01.png`` ...).
    settings : the command line and ``kaihara.toml`` options that apply here.
    """

    source: str
    motion: Path | str
    skeleton: Path | str | None
    skeleton_error: str | None
    stem: str
    settings: FolderSettings = field(default_factory=FolderSettings)
    #: SRC in object storage: what the listing says of the motion and the skeleton ("TAG SIZE",
    #: :func:`kaihara_kf.archive.storage.object_tag`) and the motion's size; None on disk.
    motion_id: str | None = None
    skeleton_id: str | None = None
    motion_size: int | None = None

    @property
    def motion_name(self) -> str:
        """The name the user gave the clip (a link's own name, not its target's)."""
        return self.source.rsplit("/", 1)[-1]

    @property
    def skeleton_name(self) -> str | None:
        return None if self.skeleton is None else str(self.skeleton).replace("\\", "/").rsplit("/", 1)[-1]


@dataclass(frozen=True)
class Discovery:
    """clips : sorted by source; notes : one line per thing left out (for stderr)."""

    clips: tuple[ClipSource, ...]
    notes: tuple[str, ...] = ()


class Unreadable(Exception):
    """A file that cannot be read as a clip input; the message is one line naming it."""


def discover(src: str | os.PathLike, exclude: str | os.PathLike | None = None, *, settings: FolderSettings | None = None) -> Discovery:
    """Every motion under ``src`` (see the module docstring); ``exclude`` (OUT) is not walked."""
    root = Path(os.path.realpath(src))
    out = None if exclude is None else Path(os.path.realpath(exclude))
    base = settings or FolderSettings()
    notes: list[str] = []
    hidden: list[str] = []
    found: list[tuple[str, Path, Path, FolderSettings]] = []  # (source, link path, real path, settings)

    # (real folder, its path relative to SRC, its settings, real paths of the folders above)
    stack = [(root, "", folder_settings(base, root, root, ""), frozenset({root}))]
    while stack:
        real_dir, rel_dir, here, above = stack.pop()
        try:
            entries = sorted(os.scandir(real_dir), key=lambda e: e.name)
        except OSError as exc:
            notes.append(f"{rel_dir or '.'}/: cannot list: {exc.strerror or exc}")
            continue
        subdirs = []
        for entry in entries:
            rel = f"{rel_dir}/{entry.name}" if rel_dir else entry.name
            motion = is_motion(entry.name)
            if entry.name.startswith("."):
                if motion or _is_dir(entry):
                    hidden.append(rel + ("/" if _is_dir(entry) else ""))
                continue
            try:
                if entry.is_symlink():
                    target = Path(os.path.realpath(entry.path))
                    if not _inside(target, root):
                        if motion or _is_dir(entry, follow=True):
                            notes.append(f"{rel}: a link to outside SRC: not read")
                        continue
                    if out is not None and _inside(target, out):
                        continue
                    st = os.stat(target)
                else:
                    target = Path(entry.path)
                    st = entry.stat(follow_symlinks=False)
            except OSError as exc:
                if motion:
                    notes.append(f"{rel}: cannot read: {exc.strerror or exc}")
                continue
            if stat.S_ISDIR(st.st_mode):
                if out is not None and target == out:
                    notes.append(f"{rel}/: OUT lies inside SRC: not walked (its clips are not archived)")
                elif target in above:
                    notes.append(f"{rel}/: a link to a folder above it: not walked")
                else:
                    subdirs.append((target, rel, above | {target}))
            elif motion:
                if stat.S_ISREG(st.st_mode):
                    found.append((rel, Path(entry.path), target, here))
                else:
                    notes.append(f"{rel}: {file_kind(st.st_mode) or 'a special file'}, not a regular file: not read")
        for target, rel, chain in reversed(subdirs):  # popped in name order
            stack.append((target, rel, folder_settings(here, target, root, rel), chain))
    if hidden:
        shown = ", ".join(hidden[:5]) + (f" and {len(hidden) - 5} more" if len(hidden) > 5 else "")
        notes.append(f"{len(hidden)} name(s) starting with '.' skipped: {shown} "
                     f"(rename them without the leading '.' to archive them)")

    found.sort(key=lambda t: t[0])
    # Two motions with one stem in one folder (02_01.amc + 02_01.bvh) keep their suffix.
    stems: dict[tuple, int] = {}
    for rel, *_ in found:
        key = (rel.rsplit("/", 1)[0] if "/" in rel else "", os.path.splitext(rel.rsplit("/", 1)[-1])[0].lower())
        stems[key] = stems.get(key, 0) + 1
    clips = []
    for rel, link, real, here in found:
        folder, _, name = rel.rpartition("/")
        stem_name = os.path.splitext(name)[0]
        base_name = name if stems[(folder, stem_name.lower())] > 1 else stem_name
        skeleton, why = None, None
        if format_for(name).needs_skeleton:
            skeleton, why = (here.skeleton, None) if here.skeleton is not None else _safe_companion(link, root)
        clips.append(ClipSource(source=rel, motion=real, skeleton=skeleton, skeleton_error=why,
                                stem=f"{folder}/{base_name}" if folder else base_name, settings=here))
    return Discovery(clips=tuple(clips), notes=tuple(notes))


def _safe_companion(motion: Path, root: Path) -> tuple[Path | None, str | None]:
    """The skeleton a motion needs: io's companion rule, each candidate held to SRC's rules
    (regular file, a link only when it stays inside SRC)."""
    candidates = companion_skeletons(motion)
    for cand in candidates:
        try:
            st = os.lstat(cand)
        except OSError:
            continue
        real = Path(os.path.realpath(cand))
        if stat.S_ISLNK(st.st_mode):
            if not _inside(real, root):
                return None, f"{motion.name}: its skeleton {cand.name} is a link to outside SRC: not read"
            try:
                st = os.stat(real)
            except OSError:
                continue
        if stat.S_ISREG(st.st_mode):
            return real, None
    tried = ", ".join(dict.fromkeys(c.name for c in candidates))
    suffix = format_for(motion).skeleton_suffix
    return None, (f"{motion.name}: no skeleton: tried {tried} beside it (and the folder's only {suffix}: "
                  f"none or several); put one there, or name it ({spelling('skeleton', 'archive')})")


def read_bounded(path: Path, limit: int, shown: str) -> bytes:
    """The bytes of a regular file, at most ``limit`` of them; :class:`Unreadable` otherwise.

    Opened without following a link and without blocking (a FIFO swapped in after
    discovery can neither hang nor feed endless bytes). ``shown`` names the file in
    messages.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise Unreadable(f"{shown}: cannot read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise Unreadable(f"{shown}: {file_kind(st.st_mode) or 'a special file'}, not a regular file: not read")
        if st.st_size > limit:
            raise Unreadable(too_big_message(shown, st.st_size, limit))
        chunks, total = [], 0
        while total <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:  # grew while we read
            raise Unreadable(too_big_message(shown, total, limit))
        return b"".join(chunks)
    except OSError as exc:
        raise Unreadable(f"{shown}: cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def too_big_message(shown: str, size: int, limit: int) -> str:
    mb = 1024 * 1024
    return (f"{shown}: {size / mb:.1f} MB, more than the {limit / mb:g} MB read per file; "
            f"raise the limit ({spelling('max_mb', 'archive')})")


def _is_dir(entry, follow: bool = False) -> bool:
    try:
        return entry.is_dir(follow_symlinks=follow)
    except OSError:
        return False


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


# --- SRC in object storage ------------------------------------------------------------

def discover_objects(src, listing: dict[str, dict], *, exclude: str | None = None,
                     settings: FolderSettings | None = None, limit: int = MAX_FILE_BYTES) -> Discovery:
    """Every motion in a listing of SRC in object storage (:meth:`.storage.Location.list_files`).

    The local rules that apply to a store: names starting with ``.`` are left out (a
    note), so is ``exclude`` (OUT's path below SRC, when OUT lies inside it); each
    folder's ``kaihara.toml`` is read (bounded) and applies below it; a skeleton comes
    from the settings or by the readers' companion rule over the listing. There are
    no links or special files in a store. ``src`` is the :class:`.storage.Location`.
    """
    from .storage import object_tag

    base = settings or FolderSettings()
    notes: list[str] = []
    hidden: list[str] = []
    files: dict[str, dict] = {}
    out_seen = False
    for rel, info in sorted(listing.items()):
        if exclude and (rel == exclude or rel.startswith(exclude + "/")):
            out_seen = True
            continue
        parts = rel.split("/")
        if any(p.startswith(".") for p in parts):
            top = next(i for i, p in enumerate(parts) if p.startswith("."))
            if is_motion(rel) or top < len(parts) - 1:
                hidden.append("/".join(parts[:top + 1]) + ("/" if top < len(parts) - 1 else ""))
            continue
        files[rel] = info
    if out_seen:
        notes.append(f"{exclude}/: OUT lies inside SRC: not walked (its clips are not archived)")
    if hidden:
        hidden = list(dict.fromkeys(hidden))
        shown = ", ".join(hidden[:5]) + (f" and {len(hidden) - 5} more" if len(hidden) > 5 else "")
        notes.append(f"{len(hidden)} name(s) starting with '.' skipped: {shown} "
                     f"(rename them without the leading '.' to archive them)")

    def ident(rel: str) -> str | None:
        """"TAG SIZE" from the listing; None where the store gives no tag (then the bytes are hashed)."""
        info = files[rel]
        tag = object_tag(info)
        return None if tag is None else f"{tag} {info.get('size')}"

    folder_names: dict[str, list[str]] = {}
    for rel in files:
        folder, _, name = rel.rpartition("/")
        folder_names.setdefault(folder, []).append(name)
    cache: dict[str, FolderSettings] = {}

    def settings_of(folder: str) -> FolderSettings:
        if folder not in cache:
            parent = base if folder == "" else settings_of(folder.rpartition("/")[0])
            cache[folder] = _object_folder_settings(src, files, parent, folder, limit)
        return cache[folder]

    motions = [rel for rel in files if is_motion(rel)]
    stems: dict[tuple, int] = {}
    for rel in motions:
        folder, _, name = rel.rpartition("/")
        key = (folder, os.path.splitext(name)[0].lower())
        stems[key] = stems.get(key, 0) + 1
    clips = []
    for rel in motions:
        folder, _, name = rel.rpartition("/")
        here = settings_of(folder)
        stem_name = os.path.splitext(name)[0]
        base_name = name if stems[(folder, stem_name.lower())] > 1 else stem_name
        skeleton: Path | str | None
        skeleton, why, skeleton_id = None, None, None
        if format_for(name).needs_skeleton:
            if here.skeleton is not None:
                skeleton = here.skeleton
                skeleton_id = ident(skeleton) if isinstance(skeleton, str) else None
            else:
                skeleton, why = _object_companion(rel, folder_names.get(folder, []))
                skeleton_id = ident(skeleton) if skeleton else None
        clips.append(ClipSource(source=rel, motion=rel, skeleton=skeleton, skeleton_error=why,
                                stem=f"{folder}/{base_name}" if folder else base_name, settings=here,
                                motion_id=ident(rel), skeleton_id=skeleton_id,
                                motion_size=int(files[rel].get("size") or 0)))
    return Discovery(clips=tuple(clips), notes=tuple(notes))


def _object_companion(rel: str, names: list[str]) -> tuple[str | None, str | None]:
    """The readers' companion rule over a folder's listing."""
    folder = rel.rpartition("/")[0]
    present = set(names)
    candidates = companion_skeletons(Path(rel), names=names)
    for cand in candidates:
        if cand.name in present:
            return (f"{folder}/{cand.name}" if folder else cand.name), None
    tried = ", ".join(dict.fromkeys(c.name for c in candidates))
    suffix = format_for(rel).skeleton_suffix
    name = rel.rsplit("/", 1)[-1]
    return None, (f"{name}: no skeleton: tried {tried} beside it (and the folder's only {suffix}: "
                  f"none or several); put one there, or name it ({spelling('skeleton', 'archive')})")


def _object_folder_settings(src, files: dict, parent: FolderSettings, folder: str, limit: int) -> FolderSettings:
    """``parent`` overlaid with ``folder/kaihara.toml`` in the store, when there is one."""
    import posixpath

    from ..io import FILE_KINDS
    from .settings import (SETTINGS_FILE, check_skeleton_name, mapping_from_bytes, overlay_settings,
                           parse_settings)
    from .storage import StorageUnreadable

    rel = f"{folder}/{SETTINGS_FILE}" if folder else SETTINGS_FILE
    if rel not in files:
        return parent

    def read(key: str, kind: str, label: str) -> bytes:
        bound = FILE_KINDS[kind].max_bytes
        try:
            return src.read(key, bound, label)
        except StorageUnreadable as exc:
            from ..errors import UsageError

            raise UsageError(str(exc)) from None

    def resolve(key: str, value: str, label: str):
        from ..errors import UsageError

        target = posixpath.normpath(posixpath.join(folder, value))
        if target.startswith("../") or target == ".." or posixpath.isabs(value):
            raise UsageError(f"{label}: '{value}' leaves SRC; keep skeletons and mappings inside SRC")
        if target not in files:
            raise UsageError(f"{label}: '{value}': no such object beside {SETTINGS_FILE}", option=key)
        if key == "skeleton":
            return check_skeleton_name(target, label)
        return mapping_from_bytes(read(target, "mapping", target), target)

    data = parse_settings(read(rel, "settings", rel), rel)
    return overlay_settings(parent, data, rel, resolve)
