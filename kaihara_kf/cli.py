"""The ``kaihara-kf`` command line: argument parsing, errors → one line + exit status.

Exit status: 0 ok, 2 bad input or arguments (one line on stderr, no traceback),
3 an archive run where some clips failed, 1 an internal error (a bug: report it;
set ``KAIHARA_KF_DEBUG=1`` for the traceback, with the causes that one-line errors
leave out, before the line), 130 interrupted (Ctrl-C), 143
stopped by SIGTERM (a scheduler, ``timeout``, a container stop): both stop the
same way, with one line saying how far a run got.

Each command is an ``_add_<name>`` (its options) and a ``_cmd_<name>`` (a thin
call into :mod:`kaihara_kf.pipeline` or a shell module). An error's message is
neutral; :func:`kaihara_kf.options.describe` says the option that fixes it as a
flag. The archive, service and thumbnail shells and the rig resolver behind
``inspect`` are imported by their commands (together they would make ``--help`` and
``select`` start a sixth slower); the renderer, Dask and the web stack only where
they are used, inside those modules.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from . import __version__
from .errors import KaiharaError, StopSignals, UsageError, full_traceback
from .io import formats_text, is_motion
from .io.export import write_features, write_positions
from .options import OPTIONS, SETTINGS_GROUPS, check_option, describe, option
from .pipeline import analyze, keyframes_report, load_clip, run_features, run_kinematics, summarize, write_summary
from .render.imagefile import image_suffixes_text
from .resources import assets_dir

PROG = "kaihara-kf"
_IMAGE_TEXT = image_suffixes_text()


# --- shared options -----------------------------------------------------------
#
# The read / selection / render options and the archive's run options come from
# kaihara_kf.options.OPTIONS (the table the service uses too): add_options() turns
# each into a flag whose type is check_option, so ranges, choices and defaults are
# written once.


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``kaihara-kf: error: ...`` and exit 2, no usage dump."""

    def error(self, message):  # noqa: D102 - argparse's hook
        command = self.prog[len(PROG):].strip()
        hint = f" (see {PROG} {command} --help)" if command else f" (see {PROG} --help)"
        raise UsageError(f"{command + ': ' if command else ''}{message}{hint}")


def _option_type(name: str, prog: str):
    def convert(text: str):
        try:
            return check_option(name, text)
        except UsageError as exc:  # said as its flag, with the command's help to look at
            raise UsageError(f"{describe(exc, 'cli')} (see {prog} --help)") from None

    convert.__name__ = name  # argparse names the type in some messages
    return convert


def add_options(parser: argparse.ArgumentParser, groups=(), *, names=(), exclude=()) -> None:
    """Add the :data:`kaihara_kf.options.OPTIONS` of ``groups`` (and the single ``names``) as flags.

    Each flag is the option's :attr:`~kaihara_kf.options.Option.flag`, converted and
    range-checked by :func:`kaihara_kf.options.check_option` (a bad value is a one-line
    :class:`UsageError`, exit 2), defaulting to the option's default; its help reads
    that default from the table.
    """
    for opt in OPTIONS:
        if (opt.group not in groups and opt.name not in names) or opt.name in exclude:
            continue
        if opt.kind == "bool":  # --trails / --no-trails; absent: None (the library's default)
            parser.add_argument(opt.flag, dest=opt.name, action=argparse.BooleanOptionalAction, default=None,
                                help=opt.help_text())
            continue
        kw = {"type": _option_type(opt.name, parser.prog), "default": opt.default, "help": opt.help_text()}
        if opt.minimum is not None and opt.maximum is not None:
            kw["help"] += f"; {opt.minimum:g} to {opt.maximum:g}"
        if opt.kind == "choice":
            kw["metavar"] = "|".join(opt.allowed() or ())
        elif opt.metavar:
            kw["metavar"] = opt.metavar
        parser.add_argument(opt.flag, dest=opt.name, **kw)


def option_values(args, groups=(), *, names=()) -> dict:
    """``{name: value}`` of the options of ``groups`` (and ``names``) present on ``args``."""
    return {o.name: getattr(args, o.name) for o in OPTIONS
            if (o.group in groups or o.name in names) and hasattr(args, o.name)}


def _command(sub, name: str, summary: str, description: str = "") -> argparse.ArgumentParser:
    """A subcommand: ``summary`` in the command list, and atop its ``--help`` with ``description``."""
    text = summary[0].upper() + summary[1:] + "." + (" " + description if description else "")
    return sub.add_parser(name, help=summary, description=text)


def _plural(count: int, noun: str) -> str:
    """``1 clip``, ``2 clips``."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _add_motion_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("motion", metavar="MOTION", help=f"motion file ({formats_text()})")
    add_options(p, ("read",))


def _add_selection_args(p: argparse.ArgumentParser) -> None:
    add_options(p, ("select",))


def _load(args):
    return load_clip(args.motion, **option_values(args, ("read",)))


def _analyse(args):
    return analyze(_load(args), **option_values(args, ("select",)))


def _warn(clip, limit: int = 10) -> None:
    """The clip's warnings, at most ``limit`` lines (an ASF with 10,000 bones missing from the AMC
    once printed 10,000)."""
    warnings = list(clip.warnings)
    for w in warnings[:limit]:
        print(f"{PROG}: warning: {w}", file=sys.stderr)
    if len(warnings) > limit:
        print(f"{PROG}: warning: ... and {_plural(len(warnings) - limit, 'more warning')} like these",
              file=sys.stderr)


# --- core commands ------------------------------------------------------------

def _add_select(sub) -> None:
    p = _command(sub, "select", "print the logical keyframes of a clip",
                 "One line per keyframe (frame, time), or with --json one object with the frames, "
                 "times, the selection's parameters and the clip's warnings.")
    _add_motion_args(p)
    _add_selection_args(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _cmd_select(args) -> int:
    analysis = _analyse(args)
    _warn(analysis.clip)
    report = keyframes_report(analysis)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{report['clip']}: {report['frames']} frames at {report['fps']:g} fps, "
              f"{_plural(report['params']['count'], 'keyframe')}")
        for k, t in zip(report["keyframes"], report["times_s"]):
            print(f"{k:6d}  {t:8.3f} s")
    return 0


def _add_positions(sub) -> None:
    p = _command(sub, "positions", "write point positions (metres, +y up)",
                 "Every joint and end point per frame, after forward kinematics.")
    _add_motion_args(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="the file to write (required): .csv, a table with one row per frame; any other "
                        "suffix, .npz with joint_names, positions (F, P, 3) and fps")


def _cmd_positions(args) -> int:
    clip = _load(args)
    _warn(clip)
    write_positions(run_kinematics(clip), args.output)
    return 0


def _add_features(sub) -> None:
    p = _command(sub, "features", "write the 17 logical features per frame (CSV, metres)",
                 "The relational features of Kaihara et al. (2007) the selection reads, one row per frame.")
    _add_motion_args(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT.csv", help="the CSV file to write (required)")


def _cmd_features(args) -> int:
    clip = _load(args)
    _warn(clip)
    write_features(run_features(run_kinematics(clip)), args.output, clip.fps)
    return 0


# --- rendering commands (render, thumbnail, demo) ------------------------------

def _add_render(sub) -> None:
    p = _command(sub, "render", "render a contact sheet of the keyframes",
                 "The keyframes drawn headless (OpenGL), with the clip's facts in a header and the "
                 "selection score below.")
    _add_motion_args(p)
    _add_selection_args(p)
    p.add_argument("-o", "--output", required=True, metavar="SHEET",
                   help=f"the image to write (required): {_IMAGE_TEXT}; the format follows the suffix")
    add_options(p, ("render",))
    p.add_argument("--json", action="store_true", help="also write SHEET.json beside the image")


def _cmd_render(args) -> int:
    from .render.imagefile import image_format

    image_format(args.output)  # a suffix not written: exit 2 before any work
    summary = summarize(args.motion, **option_values(args, ("read", "select", "render")))
    _warn(summary.analysis.clip)
    out = Path(args.output)
    write_summary(summary, out, out.with_suffix(".json") if args.json else None)
    return 0


def _add_thumbnail(sub) -> None:
    p = _command(sub, "thumbnail", "small strip images of the keyframes, one per clip, and a Markdown summary "
                                   "(for CI)",
                 "Clips that fail are listed and the others still rendered (exit 3); see the README's "
                 "CI section for a workflow that posts the summary.")
    p.add_argument("inputs", nargs="+", metavar="MOTION|DIR|-",
                   help=f"motion files ({formats_text()}), folders, or - for paths on standard input "
                        "(e.g. git diff --name-only; other and deleted paths are skipped with a note)")
    add_options(p, ("read",))  # --skeleton: for a single .amc input
    _add_selection_args(p)
    p.add_argument("-o", "--output", required=True, metavar="THUMB.png|DIR",
                   help=f"(required) for one input file, the image ({_IMAGE_TEXT}: the format follows the "
                        "suffix); otherwise a folder, OUT/<path>.png per clip")
    p.add_argument("--markdown", metavar="FILE", help="also write a Markdown summary table (image, clip, frames, "
                                                      "duration, keyframes, warnings; failures) (default: none)")
    p.add_argument("--image-url", metavar="BASE", help="in the Markdown, link images as BASE/<path>.png "
                                                       "(default: relative to FILE)")
    add_options(p, names=("view", "backend"))
    p.add_argument("--json", action="store_true", help="also write the sidecar JSON beside each image")


def _cmd_thumbnail(args) -> int:
    from .render.thumbnails import run_thumbnails  # a shell of its own: see the module docstring

    result = run_thumbnails(args.inputs, args.output, markdown=args.markdown, image_url=args.image_url,
                            **option_values(args, ("read", "select"), names=("view", "backend")),
                            json_sidecar=args.json)
    for item in result.items:
        if item.status == "ok":
            for w in item.warnings:
                print(f"{PROG}: warning: {w}", file=sys.stderr)
    return result.exit_code


def _add_demo(sub) -> None:
    p = _command(sub, "demo", "the archive runner over the built-in sample (ends with index.html)",
                 "Summarises the sample clips shipped with the package into DIR and prints the path of "
                 "the gallery's index.html.")
    p.add_argument("-o", "--output", default="demo-out", metavar="DIR", help="output folder (default demo-out)")
    add_options(p, names=("workers", "backend"))
    p.add_argument("--force", action="store_true", help="re-render even if DIR is up to date")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr (errors still)")
    p.add_argument("--assets", metavar="DIR", help=argparse.SUPPRESS)  # tests point it at other samples


def _cmd_demo(args) -> int:
    from .archive import ArchiveInterrupted, run_archive  # the archive shell: see the module docstring

    assets = Path(args.assets) if args.assets else assets_dir()
    if not assets.is_dir() or not any(is_motion(p) for p in assets.rglob("*")):
        raise UsageError(f"no sample clips ({formats_text()}) in {assets}: "
                         f"reinstall kaihara_kf (pip install --force-reinstall kaihara_kf)")
    try:
        result = run_archive(assets, args.output, workers=args.workers, force=args.force, backend=args.backend,
                             progress=not args.quiet)
    except ArchiveInterrupted as exc:
        return _interrupted(args, f"interrupted {exc}")
    _report_failures(result)
    print(result.index)
    return result.exit_code


# --- archive ------------------------------------------------------------------

def _add_archive(sub) -> None:
    p = _command(sub, "archive", "summarise every clip under SRC into OUT (resumable, parallel)",
                 "The reader and selection options apply to every clip; a kaihara.toml in a folder of "
                 "SRC sets them (same names, e.g. unit = \"cm\") for that folder and below, the nearest "
                 "file winning. OUT ends with a browsable index.html. SRC and OUT may be URLs of object "
                 "storage (s3://bucket/prefix, with the s3 extra).")
    p.add_argument("src", metavar="SRC", help="the folder of motion files to walk (or an object-storage URL)")
    p.add_argument("out", metavar="OUT", nargs="?", help="the output folder (or give it as -o OUT)")
    p.add_argument("-o", "--output", metavar="OUT", help="the output folder (required, here or as the second "
                                                         "argument)")
    p.add_argument("--force", action="store_true", help="redo clips that are up to date")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr (failures still)")
    # The run's own flags (workers, scheduler, limits), the scene and backend, then the
    # reader and selection options for every clip (kaihara.toml overrides them per folder).
    add_options(p, ("run",), names=("scene", "backend"), exclude=("storage_option",))
    add_options(p, SETTINGS_GROUPS)
    store = option("storage_option")  # repeatable, so not through add_options
    p.add_argument(store.flag, dest=store.name, action="append", default=[], metavar=store.metavar,
                   help=store.help_text())


def _cmd_archive(args) -> int:
    from .archive import ArchiveInterrupted, run_archive  # the archive shell: see the module docstring
    from .archive.storage import parse_storage_options

    out = args.output if args.output is not None else args.out
    if out is None or args.out not in (None, out):
        raise UsageError(f"archive: give OUT once, as the second argument or as -o OUT (see {PROG} archive --help)")
    try:
        result = run_archive(args.src, out, workers=args.workers, scheduler=args.scheduler,
                             scene=args.scene, force=args.force, backend=args.backend,
                             options=option_values(args, SETTINGS_GROUPS), timeout_s=args.timeout,
                             max_bytes=int(args.max_mb * 1024 * 1024), max_frames=args.max_frames,
                             progress=not args.quiet, storage_options=parse_storage_options(args.storage_option))
    except ArchiveInterrupted as exc:
        return _interrupted(args, f"interrupted {exc}")
    _report_failures(result)
    print(result.index)
    return result.exit_code


def _report_failures(result, limit: int = 20) -> None:
    failed = [r for r in result.records if r.status == "failed"]
    for rec in failed[:limit]:
        print(f"{PROG}: failed: {rec.error}", file=sys.stderr)
    if len(failed) > limit:
        print(f"{PROG}: ... and {_plural(len(failed) - limit, 'more failed clip')} (see {result.manifest})",
              file=sys.stderr)


# --- service ------------------------------------------------------------------

def _add_serve(sub) -> None:
    from .service.flags import add_access_flags, add_server_flags  # the service's settings, beside it

    p = _command(sub, "serve", "run the HTTP service (needs the 'service' extra)",
                 "POST /v1/summary and /v1/keyframes take a motion upload; / is an upload page and "
                 "/docs the API. Stops on SIGTERM or Ctrl-C after the requests in flight (--grace).")
    add_server_flags(p)
    add_access_flags(p)


def _cmd_serve(args) -> int:
    from .service import ServiceConfig, serve  # the service shell: see the module docstring
    from .service.flags import access_settings

    config = ServiceConfig(workers=args.workers, max_upload_bytes=int(args.max_upload_mb * 1024 * 1024),
                           max_frames=args.max_frames, timeout_s=args.timeout, grace_s=args.grace,
                           log_format=args.log_format, **access_settings(args))
    return serve(args.host, args.port, config, log_level=args.log_level, root_path=args.root_path)


def _add_inspect(sub) -> None:
    p = _command(sub, "inspect", "show what was resolved: landmarks, unit, up axis, fps, calibration, body",
                 "What the reader made of a file, for a rig that renders wrong or a guess to check.")
    _add_motion_args(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _cmd_inspect(args) -> int:
    from .inspection import format_inspection, inspect_file  # the rig resolver: see the module docstring

    info = inspect_file(args.motion, **option_values(args, ("read",)))
    print(json.dumps(info.to_dict()) if args.json else format_inspection(info))
    return 0


# --- diff -----------------------------------------------------------------------

def _add_diff(sub) -> None:
    from .diff.command import add_diff_arguments  # light; the diff stack loads when the command runs

    p = _command(sub, "diff", "what changed between two versions of a motion (exit 0 same, 1 different)",
                 "Compare two versions of a motion (any formats the readers take; skeletons are found beside "
                 "each motion), or with --base every changed clip against its version in a folder or a git "
                 "revision. Exit 0 the same motion within the tolerance, 1 different, 2 bad input; with "
                 "--base 3 when a clip could not be read.")
    add_diff_arguments(p, add_options)


def _cmd_diff(args) -> int:
    from .diff.command import run_diff  # the diff shell: kaihara_kf/diff/command.py

    return run_diff(args)


# --- search (kaihara_kf.content.command) -----------------------------------------

def _add_search(sub) -> None:
    from .content.command import add_search_arguments  # light; the index loads when the command runs

    p = _command(sub, "search", "rank an archive's clips by similarity to one of them, filtered by tags",
                 "Rank the clips of an archive run's output folder by how alike their motion is to one "
                 "clip's (the clip itself left out), keeping only clips with every --tag given. Without "
                 "--like: list the clips with the tags.")
    add_search_arguments(p)


def _cmd_search(args) -> int:
    from .content.command import run_search

    return run_search(args.out, like=args.like, tags=args.tag, limit=args.limit, as_json=args.json)


# --- entry point --------------------------------------------------------------

_COMMANDS = ("select", "positions", "features", "render", "thumbnail", "demo", "archive", "serve", "inspect",
             "diff", "search")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Logical keyframes of motion-capture clips (Kaihara et al. 2007), rendered headless.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    module = sys.modules[__name__]
    for name in _COMMANDS:
        getattr(module, f"_add_{name}")(sub)
    return parser


def _interrupted(args, line: str) -> int:
    print(f"{PROG}: {line}", file=sys.stderr)
    stop = getattr(args, "_stop", None)
    return stop.exit_code if stop is not None else 130


#: Exit status of an internal error (a bug): 1, except for ``diff``, whose 1 means "different"
#: (as ``diff``'s does): there a bug exits 70 (sysexits' EX_SOFTWARE), so CI tells them apart.
INTERNAL_ERROR = 1
INTERNAL_ERROR_DIFF = 70


def main(argv=None) -> int:
    stop = StopSignals()
    command = None
    try:
        args = build_parser().parse_args(argv)
        command = args.command
        if args.command == "serve":
            return int(_cmd_serve(args) or 0)
        with stop:
            args._stop = stop
            return int(getattr(sys.modules[__name__], f"_cmd_{args.command}")(args) or 0)
    except KaiharaError as exc:
        if os.environ.get("KAIHARA_KF_DEBUG"):
            print(full_traceback(exc), end="", file=sys.stderr)
        print(f"{PROG}: error: {describe(exc, 'cli')}", file=sys.stderr)
        return exc.exit_code
    except SystemExit as exc:  # --help, --version: argparse's own exit
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return stop.exit_code
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug, not bad input: still one line unless debugging
        if os.environ.get("KAIHARA_KF_DEBUG"):
            print(full_traceback(exc), end="", file=sys.stderr)
        print(f"{PROG}: internal error: {type(exc).__name__}: {exc} "
              f"(set KAIHARA_KF_DEBUG=1 for the traceback and please report it)", file=sys.stderr)
        return INTERNAL_ERROR_DIFF if command == "diff" else INTERNAL_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
