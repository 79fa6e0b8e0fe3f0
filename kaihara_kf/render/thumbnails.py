"""Thumbnails for CI: many clips in, one small strip per clip and a Markdown table out.

``kaihara-kf thumbnail INPUT... -o OUT [--markdown FILE]`` where each INPUT is

* a motion file (``.amc``, ``.bvh``),
* a folder (every motion under it, hidden entries skipped), or
* ``-``: paths on standard input, one per line (e.g. ``git diff --name-only``).
  Paths from standard input that are not motion files or no longer exist (a
  deleted file in a diff) are skipped with one note on stderr; a changed
  ``.asf`` brings the ``.amc`` clips beside it that use it.

One input file with ``-o THUMB.png`` writes that file (the old single-clip
form; ``.jpg``/``.jpeg`` and ``.webp`` write JPEG and WebP, another image suffix
such as ``.tiff`` is refused). Otherwise ``-o`` names a folder, and each clip's image goes to
``OUT/<path>.png``, ``<path>`` being the clip's path relative to the inputs'
common folder (so two ``02_01.amc`` in different folders do not collide).

``--markdown FILE`` writes a summary table — image, clip, frames, duration,
keyframes, warnings — and a table of failed clips with their one-line
messages, ready for ``$GITHUB_STEP_SUMMARY`` or a merge-request note. Image
links are relative to FILE's folder unless ``--image-url BASE`` gives where
OUT will be served (then ``BASE/<path>.png``).

Failures are reported like the archive: one ``kaihara-kf: failed: MESSAGE``
line per bad clip, the others still rendered, exit status 3. Exit 2 when no
input is usable (paths that do not exist, files that are not motions) or for
bad options; a renderer that cannot start (no OpenGL) stops the run (exit 2).
"""

from __future__ import annotations

import html
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import TextIO
from urllib.parse import quote

from ..errors import KaiharaError, RenderBackendError, UsageError
from ..io import motion_suffixes, motions_using, skeleton_suffixes
from ..options import describe, names

__all__ = ["ThumbItem", "ThumbResult", "collect_inputs", "run_thumbnails", "markdown_summary"]

PROG = "kaihara-kf"


@dataclass
class ThumbItem:
    """One clip: where it came from, where its image went, what the summary says."""

    motion: Path
    name: str  # path relative to the inputs' common folder, '/'-separated (the table's "clip")
    image: Path | None = None
    status: str = "pending"  # ok | failed
    error: str | None = None
    frames: int | None = None
    duration_s: float | None = None
    keyframes: int | None = None
    warnings: list = field(default_factory=list)


@dataclass
class ThumbResult:
    items: list
    notes: list
    markdown: Path | None = None

    def __repr__(self) -> str:
        ok = sum(1 for i in self.items if i.status == "ok")
        return (f"ThumbResult({len(self.items)} clip{'' if len(self.items) == 1 else 's'}: {ok} ok, "
                f"{len(self.failed)} failed, {len(self.notes)} notes)")

    @property
    def failed(self) -> list:
        return [i for i in self.items if i.status == "failed"]

    @property
    def exit_code(self) -> int:
        return 3 if self.failed else 0


# --- inputs ----------------------------------------------------------------------------

def _motion_suffixes() -> tuple[str, ...]:
    return motion_suffixes()


def _walk(folder: Path) -> list[Path]:
    suffixes = _motion_suffixes()
    found = []
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for name in sorted(filenames):
            if not name.startswith(".") and Path(name).suffix.lower() in suffixes:
                found.append(Path(dirpath) / name)
    return found


def _clips_using(skeleton: Path) -> list[Path]:
    """The motions beside a skeleton file whose skeleton it is (the reader's companion rule)."""
    return motions_using(skeleton)


def collect_inputs(inputs: Sequence[str], stdin: TextIO | None = None) -> tuple[list[Path], list[str]]:
    """Motion files named by ``inputs`` (files, folders, ``-``), in order, without repeats.

    Returns ``(motions, notes)``; raises :class:`UsageError` when nothing usable
    was named (every explicit path missing or not a motion, and standard input
    gave none either — an empty diff is not an error: it returns no motions).
    """
    suffixes = _motion_suffixes()
    motions: list[Path] = []
    seen: set = set()
    notes: list[str] = []
    bad: list[str] = []
    skipped_missing: list[str] = []
    skipped_other: list[str] = []
    used_stdin = False

    def add(p: Path) -> None:
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            motions.append(p)

    for arg in inputs:
        if arg == "-":
            if used_stdin:
                continue
            used_stdin = True
            stream = stdin if stdin is not None else sys.stdin
            for line in stream.read().splitlines():
                text = line.strip()
                if not text:
                    continue
                p = Path(text)
                suffix = p.suffix.lower()
                if p.is_dir():
                    for m in _walk(p):
                        add(m)
                elif suffix in suffixes or suffix in skeleton_suffixes():
                    if not p.is_file():
                        skipped_missing.append(text)
                    elif suffix in skeleton_suffixes():
                        for m in _clips_using(p):
                            add(m)
                    else:
                        add(p)
                else:
                    skipped_other.append(text)
            continue
        p = Path(arg)
        if p.is_dir():
            found = _walk(p)
            if not found:
                bad.append(f"{arg}: no motion files ({', '.join(suffixes)}) under this folder")
            for m in found:
                add(m)
        elif not p.exists():
            bad.append(f"{arg}: no such file or folder")
        elif p.suffix.lower() not in suffixes:
            bad.append(f"{arg}: not a motion file (expected {', '.join(suffixes)}, a folder or - for standard input)")
        else:
            add(p)

    if skipped_other:
        notes.append(f"ignored {len(skipped_other)} path(s) from standard input that are not motion files: "
                     + _some(skipped_other))
    if skipped_missing:
        notes.append(f"ignored {len(skipped_missing)} motion path(s) from standard input that do not exist "
                     f"(deleted?): " + _some(skipped_missing))
    for msg in bad:
        notes.append(f"ignored {msg}")
    if not motions and bad:
        raise UsageError(bad[0] if len(bad) == 1 else f"{bad[0]} (and {len(bad) - 1} more unusable inputs)")
    return motions, notes


def _some(paths, limit: int = 5) -> str:
    shown = ", ".join(paths[:limit])
    return shown + (f", ... ({len(paths) - limit} more)" if len(paths) > limit else "")


def _names(motions: list[Path]) -> list[str]:
    """Each motion's path relative to their common folder, '/'-separated, suffix kept."""
    if not motions:
        return []
    absolute = [os.path.abspath(m) for m in motions]
    base = os.path.commonpath([os.path.dirname(a) for a in absolute])
    return [Path(os.path.relpath(a, base)).as_posix() for a in absolute]


def _names_image(out: Path) -> bool:
    """Whether ``out`` names one image (a suffix written here) rather than a folder.

    A suffix of another image format (``.tiff``, ``.gif``) is refused, not taken for a folder.
    """
    from .imagefile import IMAGE_SUFFIXES, image_format

    suffix = out.suffix.lower()
    if out.is_dir() or not suffix:
        return False
    if suffix in IMAGE_SUFFIXES:
        return True
    from PIL import Image

    if suffix in Image.registered_extensions():
        image_format(out)  # raises: names the suffixes written
    return False


def _image_rel(name: str, names: list[str]) -> str:
    """``sub/02_01.amc`` → ``sub/02_01.png``; keeps the motion suffix when two share a stem."""
    stem = name.rsplit(".", 1)[0]
    clash = sum(1 for n in names if n.rsplit(".", 1)[0].lower() == stem.lower()) > 1
    return (name if clash else stem) + ".png"


# --- the run ---------------------------------------------------------------------------

def run_thumbnails(inputs: Sequence[str], output: str | PathLike, *, markdown: str | PathLike | None = None,
                   image_url: str | None = None, skeleton: str | PathLike | None = None, fps: float | None = None,
                   unit: str | float | None = None, up: str | None = None, mapping: str | None = None,
                   count: int | None = None, delta: float | None = None, gamma: float | None = None,
                   method: str | None = None,
                   view: str = "auto", backend: str | None = None, json_sidecar: bool = False,
                   stdin: TextIO | None = None, stream: TextIO | None = None) -> ThumbResult:
    """Render one thumbnail per clip named by ``inputs``; see the module docstring."""
    from .camera import parse_view

    stream = stream or sys.stderr
    if isinstance(view, str):
        parse_view(view)  # a bad --view is exit 2 before any work
    motions, notes = collect_inputs(inputs, stdin=stdin)
    out = Path(output)
    single = (len(inputs) == 1 and inputs[0] != "-" and len(motions) == 1 and Path(inputs[0]).is_file()
              and _names_image(out))
    if skeleton is not None and len(motions) > 1:
        raise UsageError("skeleton: one skeleton goes with a single motion input "
                         "(several clips find theirs beside them)", option="skeleton")
    if not single:
        if out.exists() and not out.is_dir():
            raise UsageError(f"-o {output}: with several clips (or a folder or -) -o names a folder, "
                             f"and this is a file")
    for note in notes:
        print(f"{PROG}: note: {note}", file=stream)
    names = _names(motions)
    items = []
    for m, name in zip(motions, names):
        image = out if single else out / _image_rel(name, names)
        items.append(ThumbItem(motion=m, name=name, image=image))

    renderer = scene = None
    if items:
        from .backend import get_renderer
        from .scenes import load_scene

        scene = load_scene("thumbnail")

        renderer = get_renderer(backend)  # RenderBackendError: no GL at all, stop here (exit 2)
    for item in items:
        try:
            _render_one(item, renderer=renderer, scene=scene, skeleton=skeleton, fps=fps, unit=unit, up=up,
                        mapping=mapping, count=count, delta=delta, gamma=gamma, method=method, view=view,
                        json_sidecar=json_sidecar)
        except RenderBackendError:
            raise
        except KaiharaError as exc:
            if single:
                raise  # the one-clip form keeps its old behaviour: error, exit 2
            item.status, item.error, item.image = "failed", describe(exc, "cli"), None
        except MemoryError:
            item.status, item.error, item.image = "failed", f"{item.motion.name}: out of memory", None
        except Exception as exc:  # a bug on one clip must not stop the others (as in the archive)
            if single or os.environ.get("KAIHARA_KF_DEBUG"):
                raise
            item.status, item.image = "failed", None
            item.error = " ".join(f"{item.motion.name}: internal error: {type(exc).__name__}: {exc}".split())
        if item.status == "failed":
            print(f"{PROG}: failed: {item.error}", file=stream)
    result = ThumbResult(items=items, notes=notes)
    if markdown is not None:
        from ..io.fsutil import atomic_write_text

        md = Path(markdown)
        atomic_write_text(md, markdown_summary(items, md.parent, notes=notes, image_url=image_url,
                                               image_root=out if not single else out.parent))
        result.markdown = md
    return result


def _render_one(item: ThumbItem, *, renderer, scene, skeleton, view, json_sidecar, **select) -> None:
    from ..pipeline import analyze_file, render_analysis, write_summary

    read = {k: select.pop(k) for k in names("read") if k in select}
    analysis = analyze_file(item.motion, skeleton, **read, **select)
    summary = render_analysis(analysis, scene=scene, layout="strip", view=view, renderer=renderer)
    image = item.image
    assert image is not None  # run_thumbnails names every item's image before rendering
    write_summary(summary, image, image.with_suffix(".json") if json_sidecar else None)
    side = summary.sidecar
    item.status = "ok"
    item.frames = int(side["frames"])
    item.duration_s = float(side["duration_s"])
    item.keyframes = len(side["keyframes"])
    item.warnings = [str(w) for w in side.get("warnings", [])]


# --- markdown ----------------------------------------------------------------------------

def _md(text) -> str:
    """Text for a GFM table cell: HTML-escaped, Markdown specials and pipes backslashed, one line."""
    s = " ".join(str(text).split())
    s = html.escape(s, quote=False)
    return "".join("\\" + c if c in "\\`*_[]#|~!" else c for c in s)


def markdown_summary(items: Sequence[ThumbItem], md_dir: str | PathLike[str], *, notes: Sequence[str] = (),
                     image_url: str | None = None, image_root: str | PathLike[str] | None = None) -> str:
    """The Markdown summary of a run (pure apart from path arithmetic)."""
    ok = [i for i in items if i.status == "ok"]
    bad = [i for i in items if i.status == "failed"]
    lines = [f"### Keyframe thumbnails: {len(ok)} clip{'s' if len(ok) != 1 else ''}"
             + (f", {len(bad)} failed" if bad else ""), ""]
    if not items:
        lines.append("No motion files among the inputs.")
    if ok:
        lines += ["| keyframes | clip | frames | duration | count | warnings |",
                  "|---|---|---:|---:|---:|---|"]
        for i in ok:
            assert i.image is not None  # a clip that rendered has its image
            if image_url:
                rel = os.path.relpath(i.image, image_root) if image_root is not None else i.image.name
                src = image_url.rstrip("/") + "/" + quote(Path(rel).as_posix())
            else:
                src = quote(Path(os.path.relpath(i.image, md_dir)).as_posix())
            alt = _md(Path(i.name).stem)
            warn = "<br>".join(_md(w) for w in i.warnings) if i.warnings else "—"
            lines.append(f"| ![{alt}]({src}) | {_md(i.name)} | {i.frames} | {i.duration_s:.2f} s | "
                         f"{i.keyframes} | {warn} |")
    if bad:
        lines += ["", f"**Failed ({len(bad)})**", "", "| clip | message |", "|---|---|"]
        for i in bad:
            lines.append(f"| {_md(i.name)} | {_md(i.error)} |")
    if notes:
        lines += [""] + [f"- {_md(n)}" for n in notes]
    return "\n".join(lines) + "\n"
