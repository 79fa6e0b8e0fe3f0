"""Render presets: defaults equal default.toml, every preset loads, bad files are named."""

from __future__ import annotations

import json
import tomllib

import pytest

from kaihara_kf.errors import SceneError
from kaihara_kf.render.scenes import SCENES_DIR, Scene, load_scene, resolve_scene, scene_from_mapping, scene_names


pytestmark = pytest.mark.wheel  # what the installed package ships (make wheel-check)

def test_dataclass_defaults_equal_default_toml():
    assert load_scene("default") == Scene()


def test_default_toml_spells_out_every_key():
    data = tomllib.loads((SCENES_DIR / "default.toml").read_text())
    for table, cls in (("sheet", Scene().sheet), ("tile", Scene().tile), ("figure", Scene().figure),
                       ("lights", Scene().lights), ("floor", Scene().floor), ("camera", Scene().camera),
                       ("labels", Scene().labels)):
        assert set(data[table]) == set(vars(cls)), table


def test_presets_load_and_differ_as_documented():
    assert {"default", "thumbnail", "paper"} <= set(scene_names())
    thumb, paper = load_scene("thumbnail"), load_scene("paper")
    assert thumb.sheet.plot is False and thumb.sheet.layout == "strip"
    assert thumb.tile.width * thumb.tile.height < Scene().tile.width * Scene().tile.height / 3
    assert paper.sheet.background == (255, 255, 255) and paper.tile.background == (255, 255, 255)
    # gray figures, left and right still told apart by lightness
    for rgb in (paper.figure.left, paper.figure.right, paper.figure.centre):
        assert max(rgb) - min(rgb) <= 8
    assert paper.figure.left != paper.figure.right
    assert paper.sheet.uniform_row and paper.sheet.columns == 0  # two rows, like the paper


def test_resolve_accepts_scene_name_and_path():
    s = Scene(name="mine")
    assert resolve_scene(s) is s
    assert resolve_scene("paper") == load_scene(SCENES_DIR / "paper.toml")
    assert resolve_scene(None) == Scene()


def test_to_dict_is_json_with_hex_colours():
    d = load_scene("paper").to_dict()
    json.dumps(d)
    assert d["sheet"]["background"] == "#ffffff" and d["name"] == "paper"


@pytest.mark.parametrize("body, key, words", [
    ("[figure]\nradus = 0.1\n", "figure.radus", "unknown key"),
    ("[lighting]\nkey = 1\n", "lighting", "unknown table"),
    ("[tile]\nwidth = 'wide'\n", "tile.width", "whole number"),
    ("[tile]\nwidth = 3\n", "tile.width", "between"),
    ("[sheet]\nheader = 1\n", "sheet.header", "true or false"),
    ("[figure]\nleft = 'blue'\n", "figure.left", "colour"),
    ("[floor]\nkind = 'carpet'\n", "floor.kind", "one of"),
    ("[floor]\nopacity = nan\n", "floor.opacity", "between"),
    ("[camera]\nelevation = 120.0\n", "camera.elevation", "between"),
    ("[sheet]\nlayout = 'mosaic'\n", "sheet.layout", "grid"),
    ("sheet = 3\n", "sheet", "table"),
])
def test_bad_values_name_file_and_key(tmp_path, body, key, words):
    path = tmp_path / "broken.toml"
    path.write_text(body)
    with pytest.raises(SceneError) as err:
        load_scene(path)
    msg = str(err.value)
    assert "broken.toml" in msg and f"'{key}'" in msg and words in msg
    assert err.value.key == key and "\n" not in msg


def test_invalid_toml_and_missing_file_and_unknown_name(tmp_path):
    bad = tmp_path / "syntax.toml"
    bad.write_text("[sheet\nlayout = 1\n")
    with pytest.raises(SceneError, match=r"syntax\.toml: not valid TOML"):
        load_scene(bad)
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "absent.toml")
    with pytest.raises(SceneError, match="no scene named 'nope'.*default"):
        load_scene("nope")


def test_partial_file_takes_defaults():
    s = scene_from_mapping({"tile": {"width": 100}}, name="x")
    assert s.tile.width == 100 and s.tile.height == Scene().tile.height and s.sheet == Scene().sheet
