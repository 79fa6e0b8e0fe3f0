"""Formats live in one table (issue 21): a format registered at run time — one module and one
``FORMATS`` entry, nothing else — is read by the CLI, found by the archive's discovery (with its
skeleton by the table's companion rule), taken by the thumbnails' inputs and offered by the
service's schema and upload form.

The toy formats reuse real readers under other suffixes: ``.toy`` is a BVH by another name,
``.tam`` an Acclaim motion whose skeleton is a ``.tsk``.
"""

from __future__ import annotations

import io
import json
import shutil
import sys
import types

import pytest

from kaihara_kf import cli
from kaihara_kf.archive import discover
from kaihara_kf.archive.settings import root_settings
from kaihara_kf.inspection import inspect_file
from kaihara_kf.io import FORMATS, Format, asfamc, bvh, companion_skeletons, read_motion
from kaihara_kf.render.thumbnails import collect_inputs
from kaihara_kf.service import app as service_app
from kaihara_kf.service.options import form_schema, upload_fields
from kaihara_kf.service.pages import form_page
from kaihara_kf.service.upload import UploadedFile, check_files


def _module(name: str, reader) -> types.ModuleType:
    mod = types.ModuleType(name)
    mod.read_bytes = reader
    return mod


@pytest.fixture
def toy_formats(monkeypatch):
    """Register ``.toy`` and ``.tam`` (+ ``.tsk``): per format, one module and one table entry."""
    monkeypatch.setitem(sys.modules, "toy_bvh", _module("toy_bvh", bvh.read_bytes))
    monkeypatch.setitem(sys.modules, "toy_acclaim", _module("toy_acclaim", asfamc.read_bytes))
    monkeypatch.setitem(FORMATS, ".toy", Format(".toy", "Toy hierarchy", "toy_bvh", "TOY"))
    monkeypatch.setitem(FORMATS, ".tam", Format(".tam", "Toy motion (with a .tsk skeleton)", "toy_acclaim", "TAM",
                                                skeleton_suffix=".tsk", companions=FORMATS[".amc"].companions))


@pytest.fixture
def toy_tree(tmp_path, cmu_bvh_dir, assets_dir):
    src = tmp_path / "src"
    (src / "bvh").mkdir(parents=True)
    (src / "acclaim").mkdir()
    shutil.copyfile(cmu_bvh_dir / "02_01.bvh", src / "bvh" / "walk.toy")
    shutil.copyfile(assets_dir / "sample.asf", src / "acclaim" / "sample.tsk")
    shutil.copyfile(assets_dir / "sample_01.amc", src / "acclaim" / "sample_01.tam")
    return src


def test_a_registered_format_is_read_like_its_reader(toy_formats, toy_tree, cmu_bvh_dir, assets_dir):
    toy = read_motion(toy_tree / "bvh" / "walk.toy")
    assert (toy.values == read_motion(cmu_bvh_dir / "02_01.bvh").values).all()
    assert [p.name for p in companion_skeletons(toy_tree / "acclaim" / "sample_01.tam")][:2] == \
        ["sample_01.tsk", "sample.tsk"]
    tam = read_motion(toy_tree / "acclaim" / "sample_01.tam")  # found its .tsk by the table's rule
    assert (tam.values == read_motion(assets_dir / "sample_01.amc").values).all()
    assert inspect_file(toy_tree / "acclaim" / "sample_01.tam").format == "TAM"


def test_the_cli_reads_and_names_a_registered_format(toy_formats, toy_tree, capsys):
    for clip in (toy_tree / "bvh" / "walk.toy", toy_tree / "acclaim" / "sample_01.tam"):
        assert cli.main(["select", str(clip), "--json"]) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["source"] == str(clip) and report["keyframes"]
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    motion = next(a for a in sub.choices["select"]._actions if a.dest == "motion")
    assert ".toy" in motion.help and ".tam" in motion.help
    (toy_tree / "acclaim" / "sample.tsk").unlink()
    assert cli.main(["select", str(toy_tree / "acclaim" / "sample_01.tam")]) == 2
    err = capsys.readouterr().err
    assert "no .tsk file" in err and err.rstrip().endswith("name its .tsk skeleton (--skeleton)"), err


def test_archive_discovery_finds_a_registered_format_and_its_skeleton(toy_formats, toy_tree):
    found = discover(toy_tree)
    clips = {c.source: c for c in found.clips}
    assert set(clips) == {"acclaim/sample_01.tam", "bvh/walk.toy"} and not found.notes
    assert clips["acclaim/sample_01.tam"].skeleton.name == "sample.tsk"
    assert clips["bvh/walk.toy"].skeleton is None and clips["bvh/walk.toy"].skeleton_error is None
    # A skeleton given for the whole run is one of the table's skeleton suffixes.
    assert root_settings({"skeleton": str(toy_tree / "acclaim" / "sample.tsk")}).skeleton.name == "sample.tsk"


def test_thumbnail_inputs_take_a_registered_format(toy_formats, toy_tree, monkeypatch):
    motions, notes = collect_inputs([str(toy_tree)])
    assert sorted(p.name for p in motions) == ["sample_01.tam", "walk.toy"] and notes == []
    # A changed skeleton (a diff on standard input) brings the motions that use it.
    monkeypatch.chdir(toy_tree)
    motions, _ = collect_inputs(["-"], stdin=io.StringIO("acclaim/sample.tsk\nREADME.md\n"))
    assert [p.name for p in motions] == ["sample_01.tam"]


def test_the_service_offers_a_registered_format(toy_formats, toy_tree):
    schema = form_schema("summary", ("default",))["properties"]
    assert ".toy" in schema["motion"]["description"] and ".tam" in schema["motion"]["description"]
    assert ".tsk" in schema["skeleton"]["description"]
    fields = upload_fields()
    assert fields["motion_accept"].split(",") == [".amc", ".bvh", ".toy", ".tam"]
    assert fields["skeleton_accept"].split(",") == [".asf", ".tsk"]
    page = form_page(service_app._page_choices(("default",)), "")
    assert 'accept=".amc,.bvh,.toy,.tam"' in page and 'accept=".asf,.tsk"' in page
    assert ".tam (+ .tsk)" in service_app._formats_description()
    motion = UploadedFile("walk.tam", (toy_tree / "acclaim" / "sample_01.tam").read_bytes())
    skeleton = UploadedFile("walk.tsk", (toy_tree / "acclaim" / "sample.tsk").read_bytes())
    assert check_files({"motion": motion, "skeleton": skeleton}) == (motion, skeleton)
    assert check_files({"motion": UploadedFile("w.toy", b"")}) == (UploadedFile("w.toy", b""), None)
