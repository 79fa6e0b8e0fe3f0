"""Hostile paths (issue 30): every file the tool reads goes through the bounded reader.

For every option whose value is a path (``options.OPTIONS``: ``skeleton``, ``mapping``,
``scene``, and any added later), and for ``kaihara.toml`` and the paths it names, the CLI
is run as a subprocess with a 1 GiB address-space limit on ``/dev/zero``, a FIFO nobody
writes, a folder and a sparse file over the kind's bound (``io.FILE_KINDS``). Each must
answer with exit 2 and one line saying what the path is: an unbounded read of /dev/zero
would hit the memory limit (exit 1), a blocking open of the FIFO the generous timeout.
The families and the rule are in ``tests/_hostile.py``.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

import pytest

import _hostile as H
from kaihara_kf.errors import SceneError, UsageError
from kaihara_kf.io import FILE_KINDS, PathError, ReadLimitError, check_path, read_bounded

_MEMORY = 1 << 30
_TIMEOUT_S = 60.0
PATH_OPTIONS = H.path_options()


def _archive_flags() -> set[str]:
    from kaihara_kf.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {s for a in sub.choices["archive"]._actions for s in a.option_strings}


def test_the_path_options_are_found_and_each_has_a_file_kind():
    names = {o.name for o in PATH_OPTIONS}
    assert {"skeleton", "mapping", "scene"} <= names
    for name in names:  # a new path option needs its row (bound, suffix, name) in FILE_KINDS
        assert FILE_KINDS[H.file_kind_of(name)].max_bytes is not None, name


@pytest.mark.parametrize("how", sorted(H.HOSTILE_PATHS))
@pytest.mark.parametrize("name", [o.name for o in PATH_OPTIONS])
def test_hostile_path_for_an_option_is_one_line_exit_2(name, how, tmp_path):
    option = next(o for o in PATH_OPTIONS if o.name == name)
    value = H.hostile_path(how, tmp_path, H.file_kind_of(name))
    argv = H.option_argv(option, value, tmp_path)
    code, out, err = H.run_child(argv, timeout_s=_TIMEOUT_S, memory_bytes=_MEMORY)
    assert H.path_verdict(code, out, err, H.HOSTILE_PATHS[how]) is None, (argv, code, err)


def _src(tmp_path: Path) -> Path:
    src = tmp_path / "src"
    src.mkdir()
    for name in ("sample.asf", "sample_01.amc"):
        shutil.copy(H.REPO / "assets" / name, src / name)
    return src


@pytest.mark.parametrize("how", sorted(H.HOSTILE_PATHS))
@pytest.mark.parametrize("name", [o.name for o in PATH_OPTIONS if f"--{o.name}" in _archive_flags()])
def test_hostile_path_for_an_archive_option_stops_the_run_at_once(name, how, tmp_path):
    value = H.hostile_path(how, tmp_path, H.file_kind_of(name))
    code, out, err = H.run_child(["archive", str(_src(tmp_path)), str(tmp_path / "out"), f"--{name}", str(value)],
                                 timeout_s=_TIMEOUT_S, memory_bytes=_MEMORY)
    assert H.path_verdict(code, out, err, H.HOSTILE_PATHS[how]) is None, (code, err)
    assert not (tmp_path / "out").exists()  # refused before anything was written


def test_every_path_option_is_an_archive_option_or_a_render_only_one():
    # So the archive cases above leave out no path option the archive should take: it
    # takes every reader and selection option, and the render options it takes by name.
    flags = _archive_flags()
    for option in PATH_OPTIONS:
        assert f"--{option.name}" in flags or option.group == "render", option.name


@pytest.mark.parametrize("how", sorted(H.HOSTILE_PATHS))
def test_hostile_kaihara_toml_stops_the_archive(how, tmp_path):
    src = _src(tmp_path)
    if how == "dev-zero":
        (src / "kaihara.toml").symlink_to("/dev/zero")
        expected = "a link to outside SRC"  # the archive reads nothing outside SRC
    else:
        made = H.hostile_path(how, src, "settings")
        made.rename(src / "kaihara.toml")
        expected = H.HOSTILE_PATHS[how]
    code, out, err = H.run_child(["archive", str(src), str(tmp_path / "out")], timeout_s=_TIMEOUT_S,
                                 memory_bytes=_MEMORY)
    assert H.path_verdict(code, out, err, expected) is None, (code, err)
    assert "kaihara.toml" in err[0]


@pytest.mark.parametrize("how", ["fifo", "folder", "oversized"])
@pytest.mark.parametrize("key", ["skeleton", "mapping"])
def test_hostile_path_named_in_kaihara_toml_stops_the_archive(key, how, tmp_path):
    src = _src(tmp_path)
    made = H.hostile_path(how, src, key)
    (src / "kaihara.toml").write_text(f'{key} = "{made.name}"\n')
    code, out, err = H.run_child(["archive", str(src), str(tmp_path / "out")], timeout_s=_TIMEOUT_S,
                                 memory_bytes=_MEMORY)
    assert H.path_verdict(code, out, err, H.HOSTILE_PATHS[how]) is None, (code, err)
    assert err[0].startswith(f"kaihara-kf: error: kaihara.toml: {key}: '{made.name}': ")


# --- the reader itself ------------------------------------------------------------------

def test_check_path_says_what_is_wrong_in_order(tmp_path):
    with pytest.raises(PathError, match=r"nope\.toml: no such file$") as info:
        check_path(tmp_path / "nope.toml", "scene")
    assert info.value.option == "scene" and isinstance(info.value, UsageError)
    os.mkfifo(tmp_path / "p")
    # The kind of file comes before the suffix: a FIFO is not "a wrong suffix".
    with pytest.raises(PathError, match=r"p: is a FIFO \(named pipe\), not a regular file; "
                                        r"give a scene file \(\.toml\)"):
        check_path(tmp_path / "p", "scene")
    (tmp_path / "s.txt").write_text("[sheet]\n")
    with pytest.raises(PathError, match=r"s\.txt: a scene file ends in \.toml; this one ends in '\.txt'$"):
        check_path(tmp_path / "s.txt", "scene")
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (FILE_KINDS["scene"].max_bytes + 1))
    with pytest.raises(ReadLimitError, match=r"over the read limit of 65536 bytes for a scene file$") as info:
        check_path(big, "scene")
    assert info.value.option == "scene" and info.value.exit_code == 2


def test_the_smaller_bound_wins_and_the_message_says_whose(tmp_path):
    f = tmp_path / "m.toml"
    f.write_bytes(b"x" * 2000)
    with pytest.raises(ReadLimitError, match=r"2000 bytes is over the read limit of 1000 bytes$"):
        read_bounded(f, "mapping", max_bytes=1000)  # the caller's limit: no kind named
    assert read_bounded(f, "mapping", max_bytes=10 << 20) == b"x" * 2000  # the kind's 1 MiB holds
    assert read_bounded(f, "motion") == b"x" * 2000  # motions: only the caller's limit


def test_a_fifo_skeleton_is_named_as_a_fifo_not_as_a_suffix_rule(tmp_path):
    from kaihara_kf.io import read_motion

    os.mkfifo(tmp_path / "skel")
    with pytest.raises(PathError, match=r"skel: is a FIFO \(named pipe\), not a regular file; give a skeleton file$"):
        read_motion(H.REPO / "assets" / "sample_01.amc", tmp_path / "skel")
    shutil.copy(H.REPO / "assets" / "sample.asf", tmp_path / "sample.txt")
    with pytest.raises(UsageError, match=r"sample\.txt: a \.amc motion needs a \.asf skeleton"):
        read_motion(H.REPO / "assets" / "sample_01.amc", tmp_path / "sample.txt")  # a regular file: the suffix


def test_scene_name_that_is_no_preset_but_a_path_on_disk_is_read_as_that_path(tmp_path, monkeypatch):
    from kaihara_kf.render.scenes import load_scene

    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine").mkdir()
    with pytest.raises(SceneError, match=r"^mine: cannot read scene file: is a directory, not a regular file; "
                                         r"give a scene file \(\.toml\)$") as info:
        load_scene("mine")
    assert info.value.option == "scene"
    (tmp_path / "small").write_text("[tile]\nwidth = 99\n")
    with pytest.raises(SceneError, match=r"small: cannot read scene file: a scene file ends in \.toml; "
                                         r"this one has no suffix$"):
        load_scene("small")
    (tmp_path / "small.toml").write_text("[tile]\nwidth = 99\n")
    assert load_scene("small.toml").tile.width == 99
    assert load_scene("paper").name == "paper"  # presets still win
