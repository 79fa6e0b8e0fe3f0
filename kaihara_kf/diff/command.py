"""``kaihara-kf diff``: the command-line shell over :mod:`kaihara_kf.diff` (its arguments and its run).

::

    kaihara-kf diff OLD NEW [-o DIR] [--markdown FILE] [--json] [--tolerance M]
    kaihara-kf diff --base DIR|REV [PATHS...] [-o DIR] [--markdown FILE] [--json] [--tolerance M]

Two versions: stdout gets the verdict line (``--json``: the report as one JSON object);
``-o DIR`` writes ``DIR/<NEW>.png`` (the picture) and ``DIR/<NEW>.json`` (the report);
``--markdown FILE`` the block for a pull-request comment, its picture linked relative to
FILE (or under ``--image-url``). Exit status like ``diff``: 0 the same motion within the
tolerance, 1 different, 2 bad input.

``--base``: every clip named (or every changed one) against its version in a folder or a
git revision (:mod:`kaihara_kf.diff.batch`); one line per changed, new, removed or failed
clip on stdout, ``-o DIR`` a picture per changed clip (``DIR/<path>.png``), ``--markdown``
one summary; exit 0 nothing changed, 1 a clip changed, 3 a clip could not be read.

Outputs are written atomically (:mod:`kaihara_kf.io.fsutil`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["add_diff_arguments", "run_diff"]

PROG = "kaihara-kf"


def add_diff_arguments(p, add_options) -> None:
    """The command's arguments on parser ``p``; ``add_options``: the CLI's builder of table options."""
    p.add_argument("paths", nargs="*", metavar="OLD NEW | PATHS",
                   help="two motion files; with --base: clips, folders or - (paths on standard input), "
                        "default every changed clip")
    add_options(p, ("diff",))
    p.add_argument("-o", "--output", metavar="DIR", help="write the picture and the JSON report here "
                                                         "(default: none written)")
    p.add_argument("--markdown", metavar="FILE", help="write the Markdown for a pull-request comment "
                                                      "(default: none)")
    p.add_argument("--image-url", metavar="BASE", help="in the Markdown, link pictures as BASE/<path>.png "
                                                       "(default: relative to FILE)")
    p.add_argument("--json", action="store_true", help="the report as one JSON object on stdout")
    add_options(p, ("read",), exclude=("skeleton",))
    add_options(p, names=("view", "backend"))


def _settings(args):
    from .read import ReadSettings

    return ReadSettings(fps=args.fps, unit=args.unit, up=args.up, mapping=args.mapping)


def _picture(result, image: Path, *, view, renderer, name: str) -> Path:
    """Render ``result``'s sheet (with NEW's keyframes) and write it atomically to ``image``."""
    from ..io.fsutil import atomic_write_bytes
    from ..pipeline import analyze
    from .picture import render_diff

    keyframes = analyze(result.new.clip).selection.keyframes
    pic = render_diff(result, keyframes=keyframes, view=view, renderer=renderer, name=name)
    atomic_write_bytes(image, pic.png)
    return image


def _link(picture: Path | None, markdown: str | None, image_url: str | None, root: Path | None) -> str | None:
    from .report import picture_link

    if picture is None or markdown is None:
        return None
    return picture_link(picture, Path(markdown).parent, image_url=image_url, image_root=root)


def _pair(args) -> int:
    from ..errors import UsageError
    from ..io.fsutil import atomic_write_text
    from .compare import compare
    from .read import read_version
    from .report import diff_report, markdown_block, verdict_line

    if len(args.paths) != 2:
        raise UsageError(f"diff: give OLD and NEW (two motion files), or a base to compare with; "
                         f"got {len(args.paths)} path(s)", option="base")
    old_path, new_path = args.paths
    settings = _settings(args)
    old = read_version(old_path, None, settings)
    new = read_version(new_path, None, settings)
    for v in (old, new):
        for w in v.clip.warnings[:10]:
            print(f"{PROG}: warning: {w}", file=sys.stderr)
    result = compare(old, new, tolerance=args.tolerance)
    name = Path(new_path).name
    picture = None
    if args.output:
        out = Path(args.output)
        from ..render.backend import get_renderer

        picture = _picture(result, out / (Path(new_path).stem + ".png"), view=args.view,
                           renderer=get_renderer(args.backend), name=name)
        report = diff_report(result, picture=picture.name)
        atomic_write_text(out / (Path(new_path).stem + ".json"), json.dumps(report, indent=1) + "\n")
    if args.markdown:
        link = _link(picture, args.markdown, args.image_url, picture.parent if picture else None)
        atomic_write_text(args.markdown, markdown_block(result, name=name, picture=link))
    if args.json:
        print(json.dumps(diff_report(result, picture=str(picture) if picture else None)))
    else:
        print(verdict_line(result, name))
    return result.exit_status


def _batch(args) -> int:
    from ..io.fsutil import atomic_write_text
    from .batch import run_batch
    from .report import batch_markdown, batch_report, verdict_line

    out = Path(args.output) if args.output else None
    renderer = None

    def picture(result, rel):
        nonlocal renderer
        if renderer is None:
            from ..render.backend import get_renderer

            renderer = get_renderer(args.backend)  # no GL at all: the run stops (exit 2)
        return _picture(result, out / (rel.rsplit(".", 1)[0] + ".png"), view=args.view, renderer=renderer,
                        name=rel)

    def report(item):
        if item.status == "failed":
            print(f"{PROG}: failed: {item.error}", file=sys.stderr)
        elif item.status == "changed" and not args.json:
            print(verdict_line(item.result, item.path))
        elif item.status in ("new", "removed") and not args.json:
            print(f"{item.path}: {item.status} clip")

    result = run_batch(args.base, args.paths, tolerance=args.tolerance, settings=_settings(args),
                       picture=picture if out is not None else None, skip=[out] if out is not None else (),
                       on_item=report)
    if args.markdown:
        md = Path(args.markdown)
        atomic_write_text(md, batch_markdown(result, md.parent, image_url=args.image_url, image_root=out))
    if args.json:
        print(json.dumps(batch_report(result, pictures_relative_to=out)))
    else:
        print(f"{result.count('changed')} changed, {result.count('new')} new, {result.count('removed')} removed, "
              f"{result.count('same')} unchanged, {result.count('failed')} failed "
              f"(against {result.base.describe()})")
    return result.exit_code


def run_diff(args) -> int:
    """Run ``kaihara-kf diff`` for parsed ``args``; returns the exit status."""
    return _batch(args) if args.base is not None else _pair(args)
