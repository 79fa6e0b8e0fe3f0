"""The archive with SRC and OUT in object storage: a real S3-compatible server (moto) on 127.0.0.1.

The end-to-end test runs the command line with real OSMesa and two local Dask
workers that read the clips from the store and write their files back; it checks
the manifest, sidecars, images and gallery in the bucket, that a rerun renders
nothing, that one changed object renders that clip only, and that no secret given
in the environment or the storage options shows up in any output, log or object.
The lease lock and the mixed cases (SRC in a store, OUT on disk and the reverse)
run with the fake renderer.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from _s3 import TEST_ENV, filesystem, moto_server, s3_env
from conftest import run_cli

pytest.importorskip("s3fs", reason="the s3 extra (fsspec, s3fs) is not installed")

GOOD = {"09": "09_06", "16": "16_35", "02": "02_03"}
MAPPING = '[landmarks]\nlhand = "lhumerus"\nrhand = "rhumerus"\n'


@pytest.fixture
def s3(tmp_path):
    with moto_server(tmp_path / "moto") as endpoint:
        fs = filesystem(endpoint)
        fs.mkdir("mocap")
        yield endpoint, fs


def _upload_tree(fs, cmu: Path, bucket: str = "mocap/src") -> None:
    for subject, trial in GOOD.items():
        fs.pipe_file(f"{bucket}/subjects/{subject}/{subject}.asf", (cmu / f"{subject}.asf").read_bytes())
        fs.pipe_file(f"{bucket}/subjects/{subject}/{trial}.amc", (cmu / f"{trial}.amc").read_bytes())
    # A folder whose kaihara.toml names a skeleton elsewhere in SRC and a mapping beside it.
    fs.pipe_file(f"{bucket}/asf/09.asf", (cmu / "09.asf").read_bytes())
    fs.pipe_file(f"{bucket}/rigs/walk.amc", (cmu / "09_06.amc").read_bytes())
    fs.pipe_file(f"{bucket}/rigs/kaihara.toml", b'skeleton = "../asf/09.asf"\nmapping = "arms.toml"\n')
    fs.pipe_file(f"{bucket}/rigs/arms.toml", MAPPING.encode())
    fs.pipe_file(f"{bucket}/broken/junk.bvh", b"this is not a bvh\n")
    fs.pipe_file(f"{bucket}/.trash/old.amc", b"x")


def _manifest(fs, key: str) -> dict[str, dict]:
    return {r["source"]: r for r in map(json.loads, fs.cat_file(key).decode().splitlines())}


def _everything(fs, prefix: str) -> dict[str, bytes]:
    return {k: fs.cat_file(k) for k in fs.find(prefix)}


def test_archive_in_object_storage_end_to_end(tmp_path, cmu_dir, s3):
    from PIL import Image
    import io

    import kaihara_kf as kk

    endpoint, fs = s3
    _upload_tree(fs, cmu_dir)
    env_secret, option_secret = secrets.token_hex(16), secrets.token_hex(16)
    env = s3_env(endpoint, AWS_SECRET_ACCESS_KEY=env_secret, AWS_SESSION_TOKEN=secrets.token_hex(8))
    args = ("archive", "s3://mocap/src", "s3://mocap/out", "--workers", "2", "--scene", "thumbnail",
            "--storage-option", f"key={TEST_ENV['AWS_ACCESS_KEY_ID']}", "--storage-option", f"secret={option_secret}",
            "--storage-option", "client_kwargs.region_name=us-east-1")
    first = run_cli(*args, env=env, cwd=tmp_path, timeout=600)
    assert first.returncode == 3, first.stderr
    assert first.stdout.strip().splitlines()[-1] == "s3://mocap/out/index.html"
    assert ".trash/ skipped" in first.stderr or "name(s) starting with '.' skipped: .trash/" in first.stderr

    man = _manifest(fs, "mocap/out/manifest.jsonl")
    ok = [f"subjects/{s}/{t}.amc" for s, t in GOOD.items()] + ["rigs/walk.amc"]
    assert sorted(man) == sorted(ok + ["broken/junk.bvh"])
    assert man["broken/junk.bvh"]["status"] == "failed" and man["broken/junk.bvh"]["error"].startswith("junk.bvh:1: ")
    listing = set(k.removeprefix("mocap/out/") for k in fs.find("mocap/out"))
    for source in ok:
        rec = man[source]
        assert rec["status"] == "ok", rec
        assert set(rec["outputs"]) >= {"sheet", "json", "thumb", "card", "preview"}
        assert set(rec["outputs"].values()) <= listing
        side = json.loads(fs.cat_file("mocap/out/" + rec["outputs"]["json"]))
        assert side["source"] == source and side["keyframes"] == rec["keyframes"] and rec["keyframes"]
        with Image.open(io.BytesIO(fs.cat_file("mocap/out/" + rec["outputs"]["sheet"]))) as im:
            im.load()
            assert im.size == (side["image"]["width"], side["image"]["height"])
            assert len(np.unique(np.asarray(im.convert("L")))) > 20  # figures drawn, not a blank page
    # The kaihara.toml's skeleton and mapping reached the workers (parsed, not as paths).
    rigs = man["rigs/walk.amc"]
    assert rigs["skeleton"] == "asf/09.asf" and rigs["options"]["mapping"] == "rigs/arms.toml"
    local = tmp_path / "arms.toml"
    local.write_text(MAPPING)
    mapped = kk.analyze_file(cmu_dir / "09_06.amc", cmu_dir / "09.asf", mapping=local).selection.keyframes
    plain = kk.analyze_file(cmu_dir / "09_06.amc", cmu_dir / "09.asf").selection.keyframes
    assert rigs["keyframes"] == [int(k) for k in mapped] != [int(k) for k in plain]
    # The gallery: an index listing every clip, a page per ok clip, links inside OUT.
    index = fs.cat_file("mocap/out/index.html").decode()
    for source in ok:
        assert json.dumps(source) in index or source in index
        assert man[source]["outputs"]["sheet"].removesuffix(".png") + ".html" in listing
    # Nothing temporary is left: no lock, no journal parts, no part files.
    assert not [k for k in listing if k.startswith(".") or k.endswith(".part")], listing

    # No secret in anything the run printed or wrote.
    everything = _everything(fs, "mocap/out")
    for secret in (env_secret, option_secret, env["AWS_SESSION_TOKEN"]):
        assert secret not in first.stdout + first.stderr
        assert not [k for k, v in everything.items() if secret.encode() in v]

    # A rerun over the unchanged store renders nothing; one changed object renders that clip only.
    again = run_cli(*args, env=env, cwd=tmp_path, timeout=600)
    assert again.returncode == 3 and ", 0 to render" in again.stderr, again.stderr
    assert {r["status"] for s, r in _manifest(fs, "mocap/out/manifest.jsonl").items() if s in ok} == {"skipped"}
    fs.pipe_file("mocap/src/subjects/16/16_35.amc", (cmu_dir / "16_35.amc").read_bytes() + b"\n")
    third = run_cli(*args, env=env, cwd=tmp_path, timeout=600)
    assert third.returncode == 3 and ", 1 to render" in third.stderr, third.stderr
    man = _manifest(fs, "mocap/out/manifest.jsonl")
    assert man["subjects/16/16_35.amc"]["status"] == "ok"
    assert {man[s]["status"] for s in ok if s != "subjects/16/16_35.amc"} == {"skipped"}
    for run in (again, third):
        for secret in (env_secret, option_secret):
            assert secret not in run.stdout + run.stderr


def _api(src, out, endpoint, **kw):
    from kaihara_kf import archive

    return archive.run_archive(src, out, workers=1, backend="fake", progress=False,
                               storage_options={"endpoint_url": endpoint, "key": TEST_ENV["AWS_ACCESS_KEY_ID"],
                                                "secret": TEST_ENV["AWS_SECRET_ACCESS_KEY"]}, **kw)


def test_store_to_disk_and_disk_to_store(tmp_path, cmu_dir, s3, monkeypatch):
    endpoint, fs = s3
    for k, v in s3_env(endpoint).items():
        monkeypatch.setenv(k, v)  # the local workers inherit the endpoint
    _upload_tree(fs, cmu_dir)
    res = _api("s3://mocap/src", tmp_path / "out", endpoint)
    assert res.exit_code == 3 and res.count("ok") == 4
    for rec in res.records:
        if rec.status == "ok":
            assert all((tmp_path / "out" / p).is_file() for p in rec.outputs.values())
    assert (tmp_path / "out" / "index.html").is_file() and res.index == tmp_path / "out" / "index.html"

    src = tmp_path / "src"
    (src / "09").mkdir(parents=True)
    shutil.copyfile(cmu_dir / "09.asf", src / "09" / "09.asf")
    shutil.copyfile(cmu_dir / "09_06.amc", src / "09" / "09_06.amc")
    res = _api(src, "s3://mocap/from-disk", endpoint)
    assert res.exit_code == 0 and res.index == "s3://mocap/from-disk/index.html"
    rec = res.records[0]
    assert all(fs.exists("mocap/from-disk/" + p) for p in rec.outputs.values())
    assert _api(src, "s3://mocap/from-disk", endpoint).count("skipped") == 1


def test_lease_lock_holds_is_taken_over_when_ended_and_notices_a_takeover(s3):
    from kaihara_kf.archive.objects import LeaseLock
    from kaihara_kf.archive.storage import parse_location
    from kaihara_kf.errors import OutputError, UsageError

    endpoint, fs = s3
    out = parse_location("s3://mocap/locked", {"endpoint_url": endpoint, **_creds()})
    with LeaseLock(out, renew_s=3600) as held:
        with pytest.raises(UsageError, match="another archive run is writing this OUT"):
            LeaseLock(out).__enter__()
        body = json.loads(fs.cat_file("mocap/locked/.archive.lock"))
        assert body["owner"] == held.owner and body["pid"] == os.getpid()
    assert not fs.exists("mocap/locked/.archive.lock")  # released

    def stale(**fields):
        fs.pipe_file("mocap/locked/.archive.lock", json.dumps({"owner": "x", "expires": time.time() + 600,
                                                               **fields}).encode())

    stale(host=socket.gethostname(), pid=_dead_pid())  # a killed run on this host: taken over at once
    with LeaseLock(out, renew_s=3600):
        pass
    stale(host="elsewhere", pid=1, expires=time.time() - 60)  # another host's lease ended a minute ago
    with LeaseLock(out, renew_s=3600):
        pass
    stale(host="elsewhere", pid=1)  # another host, lease running: refused, saying how long to wait
    with pytest.raises(UsageError, match=r"lease to end \(in \d+ s"):
        LeaseLock(out).__enter__()

    fs.rm("mocap/locked/.archive.lock")
    lock = LeaseLock(out, renew_s=3600).__enter__()
    stale(host="elsewhere", pid=1)  # someone took it over while this run stalled
    lock.renew()
    with pytest.raises(OutputError, match="another archive run took this OUT over"):
        lock.check()
    lock.__exit__(None, None, None)
    assert json.loads(fs.cat_file("mocap/locked/.archive.lock"))["owner"] == "x"  # not removed: not ours


def _creds() -> dict:
    return {"key": TEST_ENV["AWS_ACCESS_KEY_ID"], "secret": TEST_ENV["AWS_SECRET_ACCESS_KEY"]}


def _dead_pid() -> int:
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_file_group_that_cannot_be_written_names_the_url(s3):
    from kaihara_kf.archive.objects import put_clip_files
    from kaihara_kf.archive.storage import parse_location
    from kaihara_kf.errors import OutputError

    endpoint, _ = s3
    out = parse_location("s3://no-such-bucket/out", {"endpoint_url": endpoint, **_creds()})
    with pytest.raises(OutputError, match=r"cannot write s3://no-such-bucket/out/a\.(png|json)"):
        put_clip_files(out, {"a.png": b"png", "a.json": b"{}"}, "a.json")


def test_without_the_protocol_package_one_line_says_what_to_install(tmp_path):
    blocked = tmp_path / "blocked" / "s3fs"
    blocked.mkdir(parents=True)
    (blocked / "__init__.py").write_text("raise ImportError(\"No module named 's3fs'\", name='s3fs')\n")
    run = run_cli("archive", "s3://bucket/src", str(tmp_path / "out"),
                  env={"PYTHONPATH": f"{blocked.parent}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"})
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == ["kaihara-kf: error: s3:// URLs need s3fs: pip install 'kaihara_kf[s3]'"]


def test_messages_about_storage_never_carry_a_secret(monkeypatch):
    from kaihara_kf.archive.storage import Location, parse_location, parse_storage_options, redact

    token = secrets.token_hex(12)
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", token)
    where = parse_location("s3://bucket/prefix", {"secret": "opt-" + token[:8], "client_kwargs": {"k": "v" * 6}})
    assert isinstance(where, Location)
    assert repr(where) == "Location('s3://bucket/prefix')" and str(where) == "s3://bucket/prefix"
    text = redact(f"denied for {token} with opt-{token[:8]} and {'v' * 6}", where)
    assert token not in text and "opt-" + token[:8] not in text and "v" * 6 not in text
    assert parse_storage_options(["a.b=1", "c=text", "d=true"]) == {"a": {"b": 1}, "c": "text", "d": True}
    with pytest.raises(Exception, match="credentials in the URL"):
        parse_location("s3://AKIA:hunter2@bucket/x")


def test_discovery_in_a_store_follows_the_disk_rules(cmu_dir):
    """A listing: hidden names noted, OUT inside SRC not walked, companions found, settings kept inside SRC."""
    import fsspec

    from kaihara_kf.archive.discover import discover_objects
    from kaihara_kf.archive.storage import parse_location
    from kaihara_kf.errors import UsageError

    fs = fsspec.filesystem("memory")
    root = f"/kk-{secrets.token_hex(4)}"
    fs.pipe_file(f"{root}/src/09/09.asf", (cmu_dir / "09.asf").read_bytes())
    fs.pipe_file(f"{root}/src/09/09_06.amc", b"amc")
    fs.pipe_file(f"{root}/src/lonely/77_01.amc", b"amc")
    fs.pipe_file(f"{root}/src/.cache/x.amc", b"amc")
    fs.pipe_file(f"{root}/src/out/old/01_01.amc", b"amc")  # OUT inside SRC
    src = parse_location(f"memory://{root}/src")
    found = discover_objects(src, src.list_files(), exclude="out")
    by = {c.source: c for c in found.clips}
    assert sorted(by) == ["09/09_06.amc", "lonely/77_01.amc"]
    assert by["09/09_06.amc"].skeleton == "09/09.asf"
    assert by["09/09_06.amc"].motion_id is None  # no ETag in this store: the client hashes the bytes
    assert by["lonely/77_01.amc"].skeleton is None
    assert by["lonely/77_01.amc"].skeleton_error.startswith("77_01.amc: no skeleton: tried 77_01.asf, 77.asf")
    assert any("OUT lies inside SRC" in n for n in found.notes)
    assert any("'.' skipped: .cache/" in n for n in found.notes)

    fs.pipe_file(f"{root}/src/09/kaihara.toml", b'mapping = "../../elsewhere.toml"\n')
    with pytest.raises(UsageError, match=r"09/kaihara.toml: mapping: '../../elsewhere.toml' leaves SRC"):
        discover_objects(src, src.list_files(), exclude="out")
    fs.pipe_file(f"{root}/src/09/kaihara.toml", b'mapping = "m.toml"\nfps = 60\n')
    fs.pipe_file(f"{root}/src/09/m.toml", MAPPING.encode())
    clip = next(c for c in discover_objects(src, src.list_files(), exclude="out").clips if c.source.startswith("09"))
    assert clip.settings.options.fps == 60 and clip.settings.options.mapping.landmarks["lhand"] == ("lhumerus",)
    assert clip.settings.options.mapping.path == "09/m.toml"
    fs.rm(root, recursive=True)
