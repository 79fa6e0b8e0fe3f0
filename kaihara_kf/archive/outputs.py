"""A clip's files in OUT, written as one group; the sweep of temporary files a killed run left.

Order of :func:`write_clip_files`, chosen so that a kill at any instant leaves no
new sheet beside an old sidecar:

1. every file to a temporary sibling (``.NAME.<random>.part``), fsynced;
2. the old sidecar removed — from here on the clip counts as incomplete;
3. thumbnail and sheet renamed into place;
4. the sidecar renamed into place last: its presence means the group is complete.

A record counts a clip done only when all its outputs exist (see the runner), and
the journal line is written after step 4. Temporary files of a killed run are
removed by :func:`sweep_parts` at the start of the next run: only names this
runner makes (``.<output name>.<random>.part``), only in OUT's output folders,
never inside SRC.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from ..errors import OutputError
from ..io.fsutil import write_temp

__all__ = ["write_clip_files", "sweep_parts", "clip_outputs", "add_to_sidecar"]


def clip_outputs(stem: str, has_thumb: bool) -> dict[str, str]:
    """``{'sheet', 'json', 'thumb'}`` -> path relative to OUT for a clip whose stem is ``stem``."""
    outputs = {"sheet": f"{stem}.png", "json": f"{stem}.json"}
    outputs["thumb"] = f"{stem}.thumb.jpg" if has_thumb else outputs["sheet"]
    return outputs


def write_clip_files(out: Path, files: dict[str, bytes], sidecar: str) -> None:
    """Write ``files`` (relative path -> bytes) and ``sidecar`` (path -> text) as one group.

    ``sidecar`` is the key in ``files`` of the sidecar; it goes last. Raises
    :class:`~kaihara_kf.errors.OutputError` naming the path that could not be
    written; temporary files are removed then.
    """
    temps: dict[str, str] = {}
    try:
        for rel, data in files.items():
            temps[rel] = write_temp(out / rel, data)
        side = out / sidecar
        try:
            os.unlink(side)
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise _named(exc, side) from exc
        for rel in [r for r in files if r != sidecar] + [sidecar]:
            try:
                os.replace(temps[rel], out / rel)
            except OSError as exc:
                raise _named(exc, out / rel) from exc
            del temps[rel]
    finally:
        for tmp in temps.values():
            try:
                os.unlink(tmp)
            except OSError:
                pass


def add_to_sidecar(out: Path, rel: str, key: str, value) -> bool:
    """Set ``key`` in the sidecar ``OUT/rel`` (rewritten atomically, as the worker formats it).

    Returns False, changing nothing, when the sidecar cannot be read or is not a JSON
    object; raises :class:`~kaihara_kf.errors.OutputError` when it cannot be written.
    """
    import json

    from ..io.fsutil import atomic_write_text
    from ..pipeline import sidecar_json

    path = out / rel
    try:
        side = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    if not isinstance(side, dict):
        return False
    side[key] = value
    atomic_write_text(path, sidecar_json(side))
    return True


def _named(exc: OSError, path: Path) -> OutputError:
    return OutputError(path, exc.strerror or exc)


#: ``.NAME.<mkstemp's 8 characters>.part`` (fsutil and this module both make these).
_PART = re.compile(r"^\.(?P<name>.+)\.[A-Za-z0-9_]{8}\.part$")


def sweep_parts(out: Path, names_by_folder: dict[str, set[str]], src: Path | None = None) -> int:
    """Remove temporary files of killed runs; returns how many.

    names_by_folder : folder relative to OUT ('' for OUT itself) -> the output file
        names this runner writes there; only ``.NAME.<random>.part`` for those NAMEs go.
    src : SRC's real path; nothing inside it is touched (SRC may lie inside OUT).
    """
    removed = 0
    for folder, names in names_by_folder.items():
        d = out / folder if folder else out
        real = Path(os.path.realpath(d))
        if src is not None and (real == src or src in real.parents):
            continue
        if real != out and out not in real.parents:  # a link out of OUT
            continue
        try:
            entries = list(os.scandir(d))
        except OSError:
            continue
        for entry in entries:
            m = _PART.match(entry.name)
            if not m or m.group("name") not in names:
                continue
            try:
                if entry.is_file(follow_symlinks=False):
                    os.unlink(entry.path)
                    removed += 1
            except OSError:
                pass
    return removed
