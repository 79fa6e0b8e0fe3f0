"""Many clips against a base: a folder, or a git revision of the checkout (for CI).

``kaihara-kf diff --base BASE [PATHS...]``: each motion named by PATHS (files, folders,
``-`` for paths on standard input; a changed ``.asf`` brings the ``.amc`` clips that use
it) is compared with its version in BASE:

* a **folder**: ``BASE/<path>``, ``<path>`` relative to the current folder;
* a **git revision** (``main``, ``origin/main``, a commit) when BASE is not a folder and
  the current folder is inside a git checkout: the blob ``REV:<path>`` read with
  ``git cat-file --batch`` (one process for the whole run, no network), the skeleton of
  an ``.amc`` found at the revision by the readers' companion rule.

Without PATHS the changed clips are found: ``git diff --name-only REV`` plus untracked
files for a revision; every motion under the current folder or the base for a folder.
Files whose bytes (and skeleton's bytes) equal the base's are counted unchanged without
being read. A clip only in the working tree is *new*, one only in the base *removed*.
A clip that fails to read is reported and the rest go on.

Exit status (:attr:`BatchResult.exit_code`): 0 nothing changed, 1 a clip changed (or is
new, or removed), 3 a clip could not be read; a base that is neither is exit 2 before any work.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence, TextIO

from ..errors import KaiharaError, UsageError
from .model import DEFAULT_TOLERANCE_M, MotionDiff, Version
from .read import ReadSettings, read_version, read_version_bytes

__all__ = ["Base", "BatchItem", "BatchResult", "open_base", "run_batch"]


@dataclass(frozen=True)
class Base:
    """Where the OLD versions come from. ``kind`` is 'folder' or 'git'."""

    kind: str
    spec: str
    folder: Path | None = None
    commit: str | None = None
    toplevel: Path | None = None

    def describe(self) -> str:
        if self.kind == "git":
            return f"{self.spec} ({(self.commit or '')[:10]})"
        return str(self.spec)


@dataclass
class BatchItem:
    """One clip of a batch: ``status`` is same | changed | new | removed | failed."""

    path: str
    status: str
    result: MotionDiff | None = None
    error: str | None = None
    picture: Path | None = None
    version: Version | None = None  # NEW of a new clip (or OLD of a removed one), when read


@dataclass
class BatchResult:
    items: list
    base: Base
    tolerance_m: float
    notes: list = field(default_factory=list)

    def count(self, status: str) -> int:
        return sum(1 for i in self.items if i.status == status)

    @property
    def exit_code(self) -> int:
        if self.count("failed"):
            return 3
        return 1 if any(i.status in ("changed", "new", "removed") for i in self.items) else 0


# --- the base ---------------------------------------------------------------------------------


def _git(args: Sequence[str], cwd: Path) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, timeout=120)
    except FileNotFoundError:
        raise UsageError("a git revision as base needs the git command, which is not installed",
                         option="base") from None


def open_base(spec: str, cwd: Path | None = None) -> Base:
    """A folder if ``spec`` is one, else a git revision of the checkout around ``cwd``."""
    cwd = Path(cwd or os.getcwd())
    folder = cwd / spec
    if folder.is_dir():
        return Base(kind="folder", spec=spec, folder=folder)
    top = _git(["rev-parse", "--show-toplevel"], cwd)
    if top.returncode != 0:
        raise UsageError(f"base '{spec}': not a folder, and {cwd} is not inside a git checkout "
                         f"where it could be a revision", option="base")
    rev = _git(["rev-parse", "--verify", "--quiet", f"{spec}^{{commit}}"], cwd)
    if rev.returncode != 0:
        raise UsageError(f"base '{spec}': neither a folder nor a git revision of this checkout "
                         f"(fetch it first, e.g. git fetch origin {spec})", option="base")
    return Base(kind="git", spec=spec, commit=rev.stdout.decode().strip(),
                toplevel=Path(top.stdout.decode().strip()))


class _GitBlobs:
    """``git cat-file --batch``: blobs of one revision, one process for the whole run."""

    def __init__(self, base: Base):
        self.base = base
        self.proc = subprocess.Popen(["git", "cat-file", "--batch"], cwd=base.toplevel,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)

    def read(self, rel: str) -> bytes | None:
        """The blob at ``<commit>:<rel>`` (``rel`` from the checkout's top, '/'-separated), or None."""
        if "\n" in rel or self.proc.stdin is None or self.proc.stdout is None:
            return None
        self.proc.stdin.write(f"{self.base.commit}:{rel}\n".encode())
        self.proc.stdin.flush()
        header = self.proc.stdout.readline().decode(errors="replace").split()
        if len(header) != 3 or header[1] != "blob":
            return None
        data = self.proc.stdout.read(int(header[2]))
        self.proc.stdout.read(1)  # the newline after each object
        return data

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=30)


# --- which clips ------------------------------------------------------------------------------


def _suffixes() -> tuple[str, ...]:
    from ..io import MOTION_SUFFIXES

    return MOTION_SUFFIXES


def _walk(folder: Path, skip: Sequence[Path] = ()) -> list[Path]:
    skip_real = {os.path.realpath(s) for s in skip}
    out = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".")
                             and os.path.realpath(os.path.join(dirpath, d)) not in skip_real)
        out += [Path(dirpath) / n for n in sorted(filenames)
                if not n.startswith(".") and Path(n).suffix.lower() in _suffixes()]
    return out


def _clips_using(asf: Path) -> list[Path]:
    """The ``.amc`` files beside ``asf`` whose skeleton is that file (the readers' rule)."""
    from ..io import find_skeleton

    out = []
    for amc in sorted(p for p in asf.parent.iterdir() if p.suffix.lower() == ".amc"):
        try:
            if find_skeleton(amc).resolve() == asf.resolve():
                out.append(amc)
        except KaiharaError:
            continue
    return out


def _changed_in_git(base: Base, cwd: Path) -> list[str]:
    diff = _git(["diff", "--name-only", "--no-renames", "--relative", base.commit or base.spec, "--"], cwd)
    untracked = _git(["ls-files", "--others", "--exclude-standard"], cwd)
    names = diff.stdout.decode(errors="replace").splitlines() + untracked.stdout.decode(errors="replace").splitlines()
    return [n for n in dict.fromkeys(names) if Path(n).suffix.lower() in (*_suffixes(), ".asf")]


def _expand(paths: Sequence[str], base: Base, cwd: Path, stdin: TextIO | None, skip: Sequence[Path]) -> list[str]:
    """Motion paths (relative to ``cwd``, '/'-separated) named by ``paths``, in order, once each."""
    if not paths:
        if base.kind == "git":
            args = _changed_in_git(base, cwd)
        else:
            folder = base.folder or cwd
            args = [p.relative_to(cwd).as_posix() for p in _walk(cwd, [folder, *skip])]
            args += [p.relative_to(folder).as_posix() for p in _walk(folder, skip)]
    else:
        args = []
        for arg in paths:
            if arg == "-":
                args += [line.strip() for line in (stdin or sys.stdin).read().splitlines() if line.strip()]
            else:
                args.append(arg)
    out: list[str] = []
    for arg in args:
        p = cwd / arg
        if p.is_dir():
            out += [os.path.relpath(m, cwd) for m in _walk(p, skip)]
        elif p.suffix.lower() == ".asf" and p.is_file():
            out += [os.path.relpath(m, cwd) for m in _clips_using(p)]
        else:
            out.append(arg)
    keep = [Path(x).as_posix() for x in out if Path(x).suffix.lower() in _suffixes()]
    return list(dict.fromkeys(keep))


# --- one clip ---------------------------------------------------------------------------------


def _new_skeleton_bytes(path: Path) -> bytes | None:
    from ..io import format_for, find_skeleton

    if not format_for(path).needs_skeleton:
        return None
    try:
        return find_skeleton(path).read_bytes()
    except (KaiharaError, OSError):
        return None


def _old_from_git(blobs: _GitBlobs, base: Base, cwd: Path, rel: str, settings):
    """(motion bytes or None, skeleton bytes or None, a reader of the OLD version)."""
    from ..io import companion_skeletons, format_for

    top = base.toplevel or cwd
    top_rel = Path(os.path.relpath(cwd / rel, top)).as_posix()
    data = blobs.read(top_rel)
    if data is None:
        return None, None, None
    label = f"{base.spec}:{top_rel}"
    skeleton = skeleton_name = None
    if format_for(rel).needs_skeleton:
        tried = []
        for cand in companion_skeletons(top / top_rel):
            cand_rel = Path(os.path.relpath(cand, top)).as_posix()
            tried.append(cand_rel)
            skeleton = blobs.read(cand_rel)
            if skeleton is not None:
                skeleton_name = cand_rel
                break
        if skeleton is None:
            def missing():
                raise UsageError(f"{label}: no skeleton at {base.spec} (tried {', '.join(tried)})")
            return data, None, missing
    return data, skeleton, lambda: read_version_bytes(data, top_rel, skeleton=skeleton, skeleton_name=skeleton_name,
                                                      settings=settings, label=label)


def _old_from_folder(base: Base, rel: str, settings):
    path = (base.folder or Path(base.spec)) / rel
    if not path.is_file():
        return None, None, None
    return path.read_bytes(), _new_skeleton_bytes(path), lambda: read_version(path, None, settings,
                                                                              label=str(Path(base.spec) / rel))


def _one(rel: str, base: Base, blobs, cwd: Path, settings, tolerance, picture) -> BatchItem:
    from .compare import compare

    new_path = cwd / rel
    if base.kind == "git":
        old_bytes, old_skel, read_old = _old_from_git(blobs, base, cwd, rel, settings)
    else:
        old_bytes, old_skel, read_old = _old_from_folder(base, rel, settings)
    here = new_path.is_file()
    if read_old is None and not here:
        return BatchItem(path=rel, status="failed", error=f"{rel}: neither in the working tree nor in the base")
    try:
        if read_old is None:
            return BatchItem(path=rel, status="new", version=read_version(new_path, None, settings, label=rel))
        if not here:
            return BatchItem(path=rel, status="removed", version=read_old())
        if old_bytes == new_path.read_bytes() and old_skel == _new_skeleton_bytes(new_path):
            return BatchItem(path=rel, status="same")
        result = compare(read_old(), read_version(new_path, None, settings, label=rel), tolerance=tolerance)
    except KaiharaError as exc:
        return BatchItem(path=rel, status="failed", error=str(exc))
    except MemoryError:
        return BatchItem(path=rel, status="failed", error=f"{rel}: out of memory")
    item = BatchItem(path=rel, status="same" if result.same else "changed", result=result)
    if picture is not None and not result.same:
        item.picture = picture(result, rel)
    return item


def run_batch(base_spec: str, paths: Sequence[str] = (), *, tolerance: float = DEFAULT_TOLERANCE_M,
              settings: ReadSettings | None = None, picture: Callable[[MotionDiff, str], Path] | None = None,
              cwd: Path | None = None, stdin: TextIO | None = None, skip: Sequence[Path] = (),
              on_item: Callable[[BatchItem], None] | None = None) -> BatchResult:
    """Compare every clip named by ``paths`` (or every changed clip) with its version in the base.

    ``picture(result, path) -> image path`` draws a changed clip (None: no pictures);
    ``skip``: folders never searched (the run's own output); ``on_item`` sees each item
    as it is done (the shell reports failures as they happen).
    """
    cwd = Path(cwd or os.getcwd())
    base = open_base(base_spec, cwd)
    names = _expand(paths, base, cwd, stdin, skip)
    blobs = _GitBlobs(base) if base.kind == "git" else None
    items = []
    try:
        for rel in names:
            try:
                item = _one(rel, base, blobs, cwd, settings, tolerance, picture)
            except KaiharaError as exc:  # a picture that cannot be written, a bad path
                item = BatchItem(path=rel, status="failed", error=str(exc))
            items.append(item)
            if on_item is not None:
                on_item(item)
    finally:
        if blobs is not None:
            blobs.close()
    return BatchResult(items=items, base=base, tolerance_m=float(tolerance))
