"""The command line as an experienced user expects it: help everywhere, -o everywhere, quiet runs.

Descriptions on every subcommand, help with its default on every option, ``archive
SRC -o OUT`` beside ``archive SRC OUT``, ``--quiet`` where progress is printed, hints
that point at the subcommand's help, "1 clip" not "1 clips", and with
``KAIHARA_KF_DEBUG=1`` the cause a one-line error leaves out.
"""

from __future__ import annotations

import argparse
import shutil

import pytest

from conftest import run_cli
from kaihara_kf import cli
from kaihara_kf.selection import DEFAULT_METHOD


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _main(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err.splitlines()


def test_every_subcommand_has_a_description_and_every_option_help_with_its_default():
    commands = _subparsers()
    assert set(commands) == set(cli._COMMANDS)
    for name, p in commands.items():
        assert p.description and len(p.description) > 40, name
        for action in p._actions:
            if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
                continue
            where = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, f"{where}: no help"
            takes_value = action.nargs != 0
            if action.option_strings and takes_value and not action.required:
                assert "default" in action.help or "required" in action.help, f"{where}: no default in {action.help!r}"


def test_the_defaults_said_are_the_defaults_used():
    commands = _subparsers()
    method = next(a for a in commands["select"]._actions if a.dest == "method")
    assert f"(default {DEFAULT_METHOD})" in method.help
    demo_out = next(a for a in commands["demo"]._actions if a.dest == "output")
    assert f"(default {demo_out.default})" in demo_out.help
    assert "-o" in commands["render"].format_help() and ".jpg" in commands["render"].format_help()


def test_archive_takes_out_as_o_or_second_argument():
    parse = cli.build_parser().parse_args
    assert parse(["archive", "src", "out"]).out == "out"
    args = parse(["archive", "src", "-o", "out", "-q"])
    assert args.output == "out" and args.out is None and args.quiet


@pytest.mark.parametrize("args, fragments", [
    (["archive", "src"], ["give OUT once", "-o OUT", "(see kaihara-kf archive --help)"]),
    (["archive", "src", "a", "-o", "b"], ["give OUT once", "(see kaihara-kf archive --help)"]),
    (["archive", "src", "out", "--workers", "0"], ["--workers: must be at least 1", "(see kaihara-kf archive --help)"]),
    (["select", "x.amc", "--count", "0"], ["--count: must be from 1", "(see kaihara-kf select --help)"]),
    (["render", "x.amc", "-o", "x.png", "--layout", "mosaic"], ["--layout", "(see kaihara-kf render --help)"]),
])
def test_usage_errors_point_at_the_subcommands_help(args, fragments, capsys):
    code, out, err = _main(capsys, *args)
    assert code == 2 and out == "" and len(err) == 1, err
    assert err[0].startswith("kaihara-kf: error: ")
    for f in fragments:
        assert f in err[0], (f, err[0])


def test_archive_with_o_quiet_and_one_clip(assets_dir, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("sample.asf", "sample_02.amc"):
        shutil.copy(assets_dir / name, src / name)
    out = tmp_path / "out"
    r = run_cli("archive", src, out, "--workers", "1", "--scene", "thumbnail")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    assert any(line.startswith("archive: 1 clip under ") for line in lines), lines
    assert any(line.startswith("archive: 1 clip: 1 rendered") for line in lines), lines
    assert " 1 clips" not in r.stderr
    # The same archive again with -o and --quiet: up to date, nothing on stderr, the index on stdout.
    r = run_cli("archive", src, "-o", out, "--workers", "1", "--scene", "thumbnail", "--quiet")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert r.stdout.strip() == str(out / "index.html") and (out / "index.html").is_file()


def test_plural():
    assert [cli._plural(n, "keyframe") for n in (0, 1, 2)] == ["0 keyframes", "1 keyframe", "2 keyframes"]


def test_debug_shows_the_cause_of_a_one_line_error(walk_path, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    target = blocker / "p.npz"  # a folder that is a file: NotADirectoryError, raised on as an OutputError
    plain = run_cli("positions", walk_path, "-o", target, env={"KAIHARA_KF_DEBUG": None})
    assert plain.returncode == 2 and len(plain.stderr.splitlines()) == 1
    debug = run_cli("positions", walk_path, "-o", target, env={"KAIHARA_KF_DEBUG": "1"})
    assert debug.returncode == 2
    assert "Traceback" in debug.stderr and "NotADirectoryError" in debug.stderr
    assert debug.stderr.splitlines()[-1] == plain.stderr.strip()
