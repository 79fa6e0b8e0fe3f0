"""One vocabulary (issue 21): one request type checked against the option table, errors that
name options and shells that say them their way, one count cap per meaning, one backend list,
one view grammar, and no command-line flag in a message the library writes.

The formats half (a toy format registered at test time reaching every shell) is
``test_formats.py``.
"""

from __future__ import annotations

import inspect
import io
import re
import tokenize
from dataclasses import fields
from pathlib import Path

import pytest

from kaihara_kf import archive, options, pipeline, selection
from kaihara_kf.cli import build_parser
from kaihara_kf.errors import BvhError, MappingError, NumericError, UsageError
from kaihara_kf.inspection import inspect_file
from kaihara_kf.io import ReadOptions
from kaihara_kf.options import (ARCHIVE_MAX_BYTES, ARCHIVE_MAX_FRAMES, ARCHIVE_TIMEOUT_S, MAX_ADAPTIVE_COUNT,
                                MAX_REQUEST_COUNT, OPTIONS, VIEW_PATTERN, RequestOptions, check_option, describe,
                                names, parse_view)
from kaihara_kf.render import backend as render_backend
from kaihara_kf.render.thumbnails import run_thumbnails
from kaihara_kf.service import config as service_config
from kaihara_kf.service import options as service_options
from kaihara_kf.service.apierror import ApiError

PACKAGE = Path(__file__).resolve().parent.parent / "kaihara_kf"


# --- one request type -------------------------------------------------------------------

def test_the_request_type_is_the_option_table():
    request = [f.name for f in fields(RequestOptions)]
    assert request == list(names("read", "select", "render"))
    # The reader's options: the read group less the skeleton (bytes beside the motion), plus limits.
    assert {f.name for f in fields(ReadOptions)} == set(names("read")) - {"skeleton"} | {"max_bytes", "max_frames"}
    # The archive: its per-clip options are one request's; kaihara.toml keys are the read and select names.
    assert archive.ClipOptions is RequestOptions
    assert archive.settings.KEYS == names("read", "select")
    # The service: the same type plus the answer's format; it offers what the table says it offers.
    assert [f.name for f in fields(service_options.JobOptions)] == request + ["format"]
    offered = {o.name for o in OPTIONS if o.group in ("read", "select", "render") and "service" in o.shells}
    assert set(service_options.option_names("summary")) == offered | {"format"}
    assert {"mapping", "skeleton", "backend"}.isdisjoint(offered)


def test_request_options_check_and_group_their_values():
    opts = RequestOptions.checked({"fps": "30", "count": "5"}, method="COVER")
    assert (opts.fps, opts.count, opts.method) == (30.0, 5, "cover")
    assert opts.of("select") == {"method": "cover", "count": 5, "delta": None, "gamma": None}
    # Render options left unset take the table's defaults (what the render calls expect).
    assert opts.of("render") == {"scene": "default", "layout": None, "view": "auto", "backend": None,
                                 "trails": None, "ghosts": None}
    assert opts.to_dict() == {"fps": 30.0, "method": "cover", "count": 5}
    with pytest.raises(UsageError, match="unknown option"):
        RequestOptions.checked(colour="red")
    with pytest.raises(UsageError, match="^count: ") as info:
        RequestOptions.checked(count="0")
    assert info.value.option == "count"


def _keywords(fn, drop=()) -> list[str]:
    return [p.name for p in inspect.signature(fn).parameters.values()
            if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD) and p.name not in drop]


def test_the_public_calls_take_the_table_names():
    """The library keeps typed keywords; each call's option keywords are exactly the table's names."""
    read, select, render = names("read"), names("select"), names("render")
    assert _keywords(pipeline.load_clip, ("motion",)) == list(read)
    assert _keywords(pipeline.analyze, ("clip", "max_count")) == ["count", "delta", "gamma", "method"]
    assert set(_keywords(pipeline.analyze, ("clip", "max_count"))) == set(select)
    assert _keywords(pipeline.analyze_file, ("motion",)) == list(read)
    assert set(_keywords(pipeline.summarize, ("motion", "renderer"))) == set(read + select + render)
    assert set(_keywords(pipeline.render_analysis, ("analysis", "renderer"))) == set(render)
    assert _keywords(inspect_file, ("motion",)) == list(read)
    thumbs = set(_keywords(run_thumbnails))
    assert set(read + select) | {"view", "backend"} <= thumbs


def test_help_reads_defaults_from_the_constants():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    archive_flags = {a.dest: a for a in sub.choices["archive"]._actions}
    for dest, value, shown in (("timeout", ARCHIVE_TIMEOUT_S, "default 600"),
                               ("max_mb", ARCHIVE_MAX_BYTES / 2**20, "default 256"),
                               ("max_frames", ARCHIVE_MAX_FRAMES, "default 1,000,000")):
        assert archive_flags[dest].default == value and shown in archive_flags[dest].help, dest
    assert archive.DEFAULT_TIMEOUT_S == ARCHIVE_TIMEOUT_S and archive.MAX_FILE_BYTES == ARCHIVE_MAX_BYTES
    serve = {a.dest: a for a in sub.choices["serve"]._actions}
    assert serve["timeout"].default == service_config.DEFAULT_TIMEOUT_S
    assert f"default {service_config.DEFAULT_TIMEOUT_S:g}" in serve["timeout"].help
    assert f"default {service_config.DEFAULT_MAX_FRAMES:,}" in serve["max_frames"].help
    assert serve["grace"].default == service_config.ServiceConfig.grace_s == service_config.DEFAULT_GRACE_S


# --- errors name options; shells say them -----------------------------------------------

def test_an_error_names_its_option_and_each_shell_says_it_its_way():
    err = BvhError("clips/x.bvh", 3, "Frame Time: 0; give the frame rate", option="fps")
    assert str(err) == "x.bvh:3: Frame Time: 0; give the frame rate" and err.option == "fps"
    assert describe(err, "cli") == "x.bvh:3: Frame Time: 0; give the frame rate (--fps)"
    assert describe(err, "service") == "x.bvh:3: Frame Time: 0; give the frame rate (fps=)"
    assert describe(err, "archive") == "x.bvh:3: Frame Time: 0; give the frame rate (--fps or 'fps = ...' in kaihara.toml)"
    # The service has no mapping option: its clients get the neutral message.
    mapping = MappingError("x.bvh", None, "give a landmark mapping file", option="mapping")
    assert describe(mapping, "service") == str(mapping) and describe(mapping, "cli").endswith("(--mapping)")
    # The archive takes no layout; the service no timeout of the archive's.
    assert describe(UsageError("layout: 'spiral' is not one of grid", option="layout"), "archive") == \
        "layout: 'spiral' is not one of grid"
    timeout = UsageError("raise the limit", option="timeout")
    assert describe(timeout, "service") == "raise the limit" and describe(timeout, "cli") == "raise the limit (--timeout)"
    # No option: the message as it is.
    assert describe(NumericError("x.amc", "features", 3, "not finite"), "cli") == "x.amc: features: not finite"


def test_a_value_error_starts_with_the_option_said_the_shells_way():
    with pytest.raises(UsageError) as info:
        check_option("max_frames", "0")
    err = info.value
    assert str(err) == "max_frames: must be at least 1, got 0" and err.option == "max_frames"
    assert describe(err, "cli") == "--max-frames: must be at least 1, got 0"
    assert describe(err, "service") == str(err)  # not offered there: neutral
    with pytest.raises(UsageError) as info:
        check_option("delta", "0")
    assert describe(info.value, "service") == "delta: must be from 0.5 to 100000, got 0"
    # A caller's own label (a settings file's key) already says where to fix it: no option then.
    with pytest.raises(UsageError) as info:
        check_option("fps", "0", label="sub/kaihara.toml: fps")
    assert info.value.option is None and describe(info.value, "cli") == str(info.value)


def _message_strings(path: Path):
    """String literals of a module that are not docstrings (messages, help, formats)."""
    toks = list(tokenize.tokenize(io.BytesIO(path.read_bytes()).readline))
    for i, t in enumerate(toks):
        kinds = (tokenize.STRING,) + ((tokenize.FSTRING_MIDDLE,) if hasattr(tokenize, "FSTRING_MIDDLE") else ())
        if t.type not in kinds or t.string.lstrip("rbuf").startswith(('"""', "'''")):
            continue
        yield t.start[0], t.string


def _our_flags() -> set[str]:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return {s for p in sub.choices.values() for a in p._actions for s in a.option_strings if s.startswith("--")}


def test_no_command_line_flag_in_a_library_message():
    """Only the CLI spells its flags; every other module's messages are neutral (the shells add the spelling)."""
    ours = _our_flags()
    assert {"--fps", "--mapping", "--timeout", "--max-mb", "--port"} <= ours
    flag = re.compile(r"--[a-z][a-z-]+")
    # The modules that build the command line itself: cli.py, the serve command's
    # access/TLS flags kept beside the service settings they fill, and the diff and search
    # commands' arguments beside their shells.
    command_line = {PACKAGE / "cli.py", PACKAGE / "service" / "flags.py", PACKAGE / "diff" / "command.py",
                    PACKAGE / "content" / "command.py"}
    found = [f"{p.relative_to(PACKAGE.parent)}:{line}: {text.strip()[:80]}"
             for p in sorted(PACKAGE.rglob("*.py")) if p not in command_line
             for line, text in _message_strings(p) if set(flag.findall(text)) & ours
             and not re.fullmatch(r"""(['"])--[a-z-]+\1""", text)]  # a lone flag: another program's argv (git)
    assert found == []


# --- one name per thing -----------------------------------------------------------------

def test_one_count_cap_per_meaning():
    assert selection.MAX_COUNT == MAX_ADAPTIVE_COUNT  # the adaptive count's cap (selection's name kept)
    assert service_config.MAX_COUNT == MAX_REQUEST_COUNT  # the most one request may ask for
    assert MAX_ADAPTIVE_COUNT < MAX_REQUEST_COUNT
    schema = service_options.form_schema("summary", ("default",))
    assert schema["properties"]["count"]["maximum"] == MAX_REQUEST_COUNT
    with pytest.raises(ApiError, match=f"at most {MAX_REQUEST_COUNT}"):
        service_options.parse_options("summary", {"count": str(MAX_REQUEST_COUNT + 1)}, ("default",))


def test_one_backend_list():
    assert render_backend.BACKENDS is options.BACKENDS
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for command in ("render", "archive", "demo", "thumbnail"):
        flag = next(a for a in sub.choices[command]._actions if a.dest == "backend")
        assert flag.metavar == "|".join(options.OFFERED_BACKENDS), command
    with pytest.raises(UsageError) as info:
        render_backend.get_renderer("vulkan")
    assert info.value.option == "backend" and describe(info.value, "cli").startswith("--backend 'vulkan'")


@pytest.mark.parametrize("view", ["auto", " Side ", "90,15", "-45.5,0", "1e1 , 5", "10,95", "nan,10",
                                  "diagonal", "90", "1,2,3", "../../etc", "inf,0"])
def test_one_view_grammar(view):
    """The camera and the service accept exactly the same views, and the schema publishes the grammar."""
    try:
        parse_view(view)
        accepted = True
    except UsageError as exc:
        accepted, message = False, str(exc)
    try:
        got = service_options.parse_options("summary", {"view": view}, ("default",))
    except ApiError as exc:
        assert not accepted and exc.detail == message
    else:
        assert accepted and got.view == view.strip().lower()
    assert service_options.form_schema("summary", ("default",))["properties"]["view"]["pattern"] == VIEW_PATTERN
    if accepted and "," in view:  # the pattern admits every number pair the parser does
        assert re.match(VIEW_PATTERN, view.strip().lower())
