"""The HTTP service, tested against real uvicorn servers on loopback.

Each server runs in its own process on a socket this test binds first (port 0, so no
race for a free port) and hands over by file descriptor. The servers are built with
``test_hooks=True`` so that a request may crash or stall its worker; the CLI never
builds such an app.
"""

import asyncio
import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _service_util import stop, wait_ready

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")

PY = sys.executable
KB, MB = 1024, 1024 * 1024

# The main test server's limits: small enough that the limit cases are quick to build.
MAIN_LIMITS = {"workers": 2, "max_upload_bytes": 4 * MB, "max_frames": 2000, "timeout_s": 120.0}

_LAUNCH = """
import json, socket, sys
from kaihara_kf.service import serve
sock = socket.socket(fileno=int(sys.argv[1]))
serve(sock=sock, log_level="warning", test_hooks=True, **json.loads(sys.argv[2]))
"""


class Server:
    def __init__(self, proc, port, tmpdir):
        self.proc, self.port, self.tmpdir = proc, port, tmpdir
        self.url = f"http://127.0.0.1:{port}"

    def client(self, **kw) -> "httpx.Client":
        return httpx.Client(base_url=self.url, timeout=kw.pop("timeout", 120), **kw)

    def health(self) -> dict:
        with self.client(timeout=10) as c:
            r = c.get("/healthz")
        assert r.status_code == 200, r.text
        return r.json()


def _start_server(tmp_path_factory, **limits) -> Server:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    sock.listen(128)
    port = sock.getsockname()[1]
    tmpdir = tmp_path_factory.mktemp("server-tmp")
    env = dict(os.environ, TMPDIR=str(tmpdir))  # the per-request folders land here
    proc = subprocess.Popen([PY, "-c", _LAUNCH, str(sock.fileno()), json.dumps(limits)], pass_fds=[sock.fileno()],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    sock.close()
    server = Server(proc, port, tmpdir)
    try:
        wait_ready(server.url, proc, limits.get("workers", 1))
    except Exception:
        stop(proc)
        raise
    return server


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = _start_server(tmp_path_factory, **MAIN_LIMITS)
    yield srv
    stop(srv.proc)


@pytest.fixture(scope="module")
def strict_server(tmp_path_factory):
    """One worker, a 3 s time limit, no queue: for the 504 and 503 cases."""
    srv = _start_server(tmp_path_factory, workers=1, timeout_s=3.0, max_queue=0)
    yield srv
    stop(srv.proc)


@pytest.fixture(scope="module")
def analyse_walk(walk_clip):
    """``analyse_walk(**options)`` -> the library's :class:`Analysis` of the walk."""
    from kaihara_kf.pipeline import analyze

    return lambda **kw: analyze(walk_clip, **kw)


def _files(upload: dict) -> dict:
    return {k: (name, data, "application/octet-stream") for k, (name, data) in upload.items()}


def _assert_error(r, status: int, error: str | None = None) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/json")
    body = r.json()
    assert set(body) >= {"error", "detail"} and isinstance(body["detail"], str) and body["detail"]
    assert "\n" not in body["detail"]
    assert "kaihara-kf-req-" not in body["detail"], "a server temp path leaked into the message"
    if error is not None:
        assert body["error"] == error, body
    return body


# --- round trips ------------------------------------------------------------------

def test_keyframes_round_trip(server, walk_upload, analyse_walk):
    from kaihara_kf.pipeline import keyframes_report

    with server.client() as c:
        r = c.post("/v1/keyframes", files=_files(walk_upload), params={"count": 7})
    assert r.status_code == 200, r.text
    got = r.json()
    want = keyframes_report(analyse_walk(count=7))
    assert got["keyframes"] == want["keyframes"] and len(got["keyframes"]) == 7
    name = walk_upload["motion"][0]
    assert got["frames"] == analyse_walk().clip.n_frames and got["fps"] == 120.0
    assert got["clip"] == name[:-4] and got["source"] == name  # the client's name, not the temp file


def test_summary_png_round_trip(server, walk_upload, analyse_walk):
    from PIL import Image

    with server.client() as c:
        r = c.post("/v1/summaries", files=_files(walk_upload), data={"count": "6", "scene": "thumbnail"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    image = Image.open(io.BytesIO(r.content))
    image.load()
    assert image.width > image.height > 0  # a strip of six poses
    want = [int(k) for k in analyse_walk(count=6).selection.keyframes]
    assert r.headers["x-keyframes"] == ",".join(map(str, want))
    # The clip's content tags, as the library computes them (a walk: steps, travels)
    from kaihara_kf.content import describe

    tags = describe(analyse_walk(count=6)).tags.names
    assert r.headers["x-tags"] == ",".join(tags) and "travels" in tags
    # Not a blank canvas: the figures are drawn.
    extrema = image.convert("L").getextrema()
    assert extrema[1] - extrema[0] > 50


def test_summary_png_matches_library(server, walk_upload, walk_path):
    """The served PNG is the library's PNG for the same options (real OSMesa both sides)."""
    from kaihara_kf.pipeline import summarize

    local = summarize(walk_path, count=5, scene="thumbnail")
    with server.client() as c:
        r = c.post("/v1/summaries", files=_files(walk_upload), params={"count": 5, "scene": "thumbnail"})
    assert r.status_code == 200, r.text
    assert r.content == local.png


def test_summary_json_round_trip(server, walk_upload, analyse_walk):
    with server.client() as c:
        r = c.post("/v1/summaries", files=_files(walk_upload), params={"format": "json", "count": 4, "view": "side"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/json")
    body = r.json()
    want = [int(k) for k in analyse_walk(count=4).selection.keyframes]
    assert body["keyframes"] == want
    assert body["source"] == walk_upload["motion"][0] and body["view"] == "side"
    feats = body["features"]["features"]
    assert len(feats) == 17
    assert all(f["min"] <= f["mean"] <= f["max"] for f in feats.values())
    assert body["camera"], "the JSON carries the camera the sheet was drawn with"
    assert "kaihara-kf-req-" not in json.dumps(body)
    # content: the tags and measures the archive's gallery shows, and the search descriptor
    from kaihara_kf.content import describe

    local = describe(analyse_walk(count=4))
    assert body["content"]["tags"] == list(local.tags.names) and body["content"]["steps"] == local.tags.measures["steps"]
    assert len(body["content"]["descriptor"]) == local.descriptor.size


def test_summary_takes_the_motion_cue_options(server, walk_upload, walk_path):
    from kaihara_kf.pipeline import summarize

    local = summarize(walk_path, count=4, method="kaihara", trails=True, ghosts=1)
    with server.client() as c:
        params = {"count": 4, "method": "kaihara", "trails": "true", "ghosts": 1}
        r = c.post("/v1/summaries", files=_files(walk_upload), params=params)
        assert r.status_code == 200, r.text
        assert r.content == local.png
        r = c.post("/v1/summaries", files=_files(walk_upload), params={**params, "format": "json"})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["motion"]["trails"] is True and body["motion"]["ghosts"] == 1
        assert all("trails" in t and len(t["ghosts"]) <= 1 for t in body["tiles"])
        r = c.post("/v1/summaries", files=_files(walk_upload), params={"trails": "perhaps"})
        assert r.status_code == 422 and "trails" in r.text


def test_bvh_round_trip(server, cmu_bvh_dir):
    data = (cmu_bvh_dir / "02_01.bvh").read_bytes()
    with server.client() as c:
        r = c.post("/v1/keyframes", files={"motion": ("walk.BVH", data)}, params={"count": 5})
    assert r.status_code == 200, r.text
    assert len(r.json()["keyframes"]) == 5 and r.json()["source"] == "walk.BVH"


def test_scenes_health_and_openapi(server):
    with server.client() as c:
        scenes = c.get("/v1/scenes").json()
        doc = c.get("/openapi.json").json()
    assert {"default", "thumbnail"} <= set(scenes["scenes"])
    assert {"/v1/summaries", "/v1/keyframes", "/v1/scenes", "/healthz"} <= set(doc["paths"])
    form = doc["paths"]["/v1/summaries"]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert form["required"] == ["motion"] and set(form["properties"]["scene"]["enum"]) == set(scenes["scenes"])
    health = server.health()
    assert health["status"] == "ok" and health["workers"]["alive"] == MAIN_LIMITS["workers"]


# --- bad input ----------------------------------------------------------------------

def _break_line(data: bytes, line: int, text: bytes) -> bytes:
    lines = data.split(b"\n")
    lines[line - 1] = text
    return b"\n".join(lines)


def test_malformed_amc_names_client_file_and_line(server, walk_upload):
    bad = _break_line(walk_upload["motion"][1], 20, b"lfemur not-a-number 1 2")
    with server.client() as c:
        r = c.post("/v1/keyframes",
                   files=_files({"motion": ("../../x/walk.amc", bad), "skeleton": walk_upload["skeleton"]}))
    body = _assert_error(r, 422, "malformed_file")
    assert re.match(r"walk\.amc:20: ", body["detail"]), body


def test_malformed_asf_names_client_file(server, walk_upload):
    asf = walk_upload["skeleton"][1].replace(b"dof rx ry rz", b"dof rx qq rz", 1)
    with server.client() as c:
        r = c.post("/v1/summaries", files=_files({"motion": walk_upload["motion"], "skeleton": ("my.asf", asf)}))
    body = _assert_error(r, 422, "malformed_file")
    assert re.match(r"my\.asf:\d+: .*'qq'", body["detail"]), body


def test_errors_name_the_field_that_fixes_them(server, cmu_bvh_dir):
    """A client hears of a field it can send (fps=), never of a flag, nor of an option it lacks (mapping)."""
    data = re.sub(rb"Frame Time:[ \t]*[0-9.eE+-]+", b"Frame Time: 0", (cmu_bvh_dir / "16_15.bvh").read_bytes())
    flat = (b"HIERARCHY\nROOT Thing\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
            b"Zrotation Xrotation Yrotation\n End Site\n {\n  OFFSET 0 1 0\n }\n}\n"
            b"MOTION\nFrames: 2\nFrame Time: 0.0333\n0 0 0 0 0 0\n0 0 0 0 0 0\n")
    with server.client() as c:
        no_rate = _assert_error(c.post("/v1/keyframes", files=_files({"motion": ("walk.bvh", data)})), 422)
        no_body = _assert_error(c.post("/v1/keyframes", files=_files({"motion": ("odd.bvh", flat)})), 422)
        bad_value = _assert_error(c.post("/v1/keyframes", files=_files({"motion": ("walk.bvh", data)}),
                                         params={"fps": "0"}), 422, "invalid_option")
    assert no_rate["detail"].endswith("Frame Time: 0; give the frame rate (fps=)"), no_rate
    assert "mapping file" in no_body["detail"] and "mapping=" not in no_body["detail"], no_body
    assert bad_value["detail"] == "fps: must be from 1 to 10000, got 0"
    for body in (no_rate, no_body, bad_value):
        assert "--" not in body["detail"], body


@pytest.mark.parametrize("params, error", [
    ({"scene": "nope"}, "unknown_scene"),
    ({"scene": "../scenes/default"}, "unknown_scene"),
    ({"scene": "/etc/passwd"}, "unknown_scene"),
    ({"count": "0"}, "invalid_option"),
    ({"count": "abc"}, "invalid_option"),
    ({"count": "100000"}, "invalid_option"),
    ({"delta": "-1"}, "invalid_option"),
    ({"fps": "nan"}, "invalid_option"),
    ({"layout": "spiral"}, "invalid_option"),
    ({"view": "../../etc"}, "invalid_option"),
    ({"format": "gif"}, "invalid_option"),
    ({"mapping": "/etc/passwd"}, "unknown_option"),
    ({"skeleton_path": "/work/shared/data/cmu/02.asf"}, "unknown_option"),
])
def test_bad_options_are_422(server, walk_upload, params, error):
    with server.client() as c:
        r = c.post("/v1/summaries", files=_files(walk_upload), params=params)
        _assert_error(r, 422, error)
        r = c.post("/v1/summaries", files=_files(walk_upload), data=params)  # the same as a form field
        _assert_error(r, 422, error)


def test_render_options_are_not_keyframes_options(server, walk_upload):
    with server.client() as c:
        r = c.post("/v1/keyframes", files=_files(walk_upload), params={"scene": "default"})
        _assert_error(r, 422, "unknown_option")


def test_conflicting_query_and_form(server, walk_upload):
    with server.client() as c:
        r = c.post("/v1/keyframes", files=_files(walk_upload), params={"count": 3}, data={"count": "4"})
    _assert_error(r, 422, "duplicate_field")


@pytest.mark.parametrize("case", ["no-motion", "amc-without-asf", "unknown-suffix", "no-filename",
                                  "bvh-with-asf", "skeleton-not-asf", "extra-file"])
def test_bad_uploads_are_422(server, walk_upload, case):
    motion, skeleton = walk_upload["motion"], walk_upload["skeleton"]
    files = {
        "no-motion": {"skeleton": skeleton},
        "amc-without-asf": {"motion": motion},
        "unknown-suffix": {"motion": ("walk.txt", motion[1]), "skeleton": skeleton},
        "no-filename": {"motion": ("", motion[1]), "skeleton": skeleton},
        "bvh-with-asf": {"motion": ("walk.bvh", b"HIERARCHY\n"), "skeleton": skeleton},
        "skeleton-not-asf": {"motion": motion, "skeleton": ("02.txt", skeleton[1])},
        "extra-file": {"motion": motion, "skeleton": skeleton, "mapping": ("m.toml", b"x")},
    }[case]
    with server.client() as c:
        _assert_error(c.post("/v1/keyframes", files=_files(files)), 422)


def test_not_multipart_is_415(server):
    with server.client() as c:
        _assert_error(c.post("/v1/keyframes", json={"motion": "/work/shared/data/cmu/02_01.amc"}), 415)


def test_truncated_multipart_is_400(server, walk_upload):
    req = httpx.Request("POST", f"{server.url}/v1/keyframes", files=_files(walk_upload))
    body = req.read()
    cut = body[: len(body) // 2]
    headers = {"content-type": req.headers["content-type"]}
    with server.client() as c:
        _assert_error(c.post("/v1/keyframes", content=cut, headers=headers), 400, "bad_multipart")


def test_too_many_frames_is_413(server, walk_upload):
    head, _, frames = walk_upload["motion"][1].replace(b"\r\n", b"\n").partition(b"\n1\n")
    blocks = re.split(rb"\n\d+\n", b"\n1\n" + frames)[1:]  # frame bodies, numbering dropped
    long = head + b"".join(b"\n%d\n" % (i + 1) + blocks[i % len(blocks)].rstrip(b"\n") for i in range(2100)) + b"\n"
    assert len(long) < MAIN_LIMITS["max_upload_bytes"]
    with server.client() as c:
        r = c.post("/v1/keyframes",
                   files=_files({"motion": ("long.amc", long), "skeleton": walk_upload["skeleton"]}))
    body = _assert_error(r, 413, "over_limit")
    # Stopped while parsing, at the first frame over the limit (not after reading all 2100).
    assert re.match(r"long\.amc:\d+: frame 2001: over the limit of 2000 frames", body["detail"]), body


def _raw_post(port: int, headers: list[str], chunks, *, chunked: bool) -> tuple[int, bytes, int]:
    """Send a request by hand; stop sending as soon as the server answers.

    Returns (status, response bytes, body bytes sent).
    """
    import select

    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    sock.sendall(("\r\n".join(["POST /v1/summaries HTTP/1.1", "Host: 127.0.0.1", *headers]) + "\r\n\r\n").encode())
    sent = 0
    answer = b""
    try:
        for i, chunk in enumerate(chunks):
            # Every 1 MB give the server a moment: its answer should stop the client.
            readable, _, _ = select.select([sock], [], [], 0.02 if i % 16 == 0 else 0)
            if readable:
                break
            frame = b"%x\r\n%s\r\n" % (len(chunk), chunk) if chunked else chunk
            try:
                sock.sendall(frame)
            except (BrokenPipeError, ConnectionResetError):
                break
            sent += len(chunk)
        sock.settimeout(30)
        while True:
            head, _, body = answer.partition(b"\r\n\r\n")
            length = re.search(rb"(?i)content-length: *(\d+)", head)
            if length and len(body) >= int(length.group(1)):
                break
            data = sock.recv(65536)
            if not data:
                break
            answer += data
    finally:
        sock.close()
    status = int(answer.split(b" ", 2)[1]) if answer.startswith(b"HTTP/1.1 ") else 0
    return status, answer, sent


def test_oversized_upload_is_413_before_reading_it(server):
    # Content-Length says 1 GB and only 1 kB follows: the answer must not wait for the rest.
    status, answer, sent = _raw_post(
        server.port, ["Content-Type: multipart/form-data; boundary=xyz", f"Content-Length: {1024 * MB}"],
        [b"--xyz\r\n" + b"x" * KB], chunked=False)
    assert status == 413, answer
    assert b'"upload_too_large"' in answer


def test_oversized_chunked_upload_is_cut_off(server):
    # No Content-Length: the server counts as it reads and answers once past the limit.
    limit = MAIN_LIMITS["max_upload_bytes"]
    part = b"--xyz\r\nContent-Disposition: form-data; name=\"motion\"; filename=\"big.amc\"\r\n\r\n"
    chunks = [part] + [b"0" * (64 * KB)] * (16 * limit // (64 * KB))
    status, answer, sent = _raw_post(
        server.port, ["Content-Type: multipart/form-data; boundary=xyz", "Transfer-Encoding: chunked"],
        chunks, chunked=True)
    assert status == 413 and b'"upload_too_large"' in answer, answer
    # What the kernel buffers on both ends hold (a few MB) may get through, not the rest.
    assert sent < 4 * limit, f"the client could send {sent} bytes before the server refused"


# --- crashes, time limits, load -----------------------------------------------------------

@pytest.mark.parametrize("hook", ["exit", "segv"])
def test_worker_crash_is_one_failed_request(server, walk_upload, hook):
    before = server.health()["workers"]["restarts"]
    with server.client() as c:
        r = c.post("/v1/keyframes", files=_files(walk_upload), params={"_hook": hook})
        body = _assert_error(r, 500, "worker_crashed")
        assert walk_upload["motion"][0] in body["detail"]
        again = c.post("/v1/keyframes", files=_files(walk_upload), params={"count": 3})
    assert again.status_code == 200 and len(again.json()["keyframes"]) == 3
    health = server.health()["workers"]
    assert health["restarts"] == before + 1 and health["alive"] == MAIN_LIMITS["workers"]


def test_time_limit_is_504_and_worker_replaced(strict_server, walk_upload):
    before = strict_server.health()["workers"]["restarts"]  # the module's server: other tests restart it too
    with strict_server.client() as c:
        t0 = time.monotonic()
        r = c.post("/v1/keyframes", files=_files(walk_upload), params={"_hook": "sleep:60"})
        _assert_error(r, 504, "timeout")
        assert time.monotonic() - t0 < 30
        r = c.post("/v1/keyframes", files=_files(walk_upload), params={"count": 2})
    assert r.status_code == 200, r.text
    assert strict_server.health()["workers"]["restarts"] == before + 1


def test_busy_is_503(strict_server, walk_upload):
    async def scenario():
        async with httpx.AsyncClient(base_url=strict_server.url, timeout=60) as c:
            stall = asyncio.create_task(
                c.post("/v1/keyframes", files=_files(walk_upload), params={"_hook": "sleep:60"}))
            for _ in range(100):  # until the stalled job holds the only worker
                if (await c.get("/healthz")).json()["workers"]["busy"] == 1:
                    break
                await asyncio.sleep(0.05)
            busy = await c.post("/v1/keyframes", files=_files(walk_upload))
            return busy, await stall

    busy, stalled = asyncio.run(scenario())
    assert _assert_error(busy, 503, "busy") and busy.headers.get("retry-after")
    _assert_error(stalled, 504, "timeout")


def test_32_concurrent_requests(server, walk_upload, analyse_walk):
    from kaihara_kf.pipeline import keyframes_report

    counts = [1 + i % 12 for i in range(32)]
    expect = {n: keyframes_report(analyse_walk(count=n))["keyframes"] for n in set(counts)}

    async def one(c, i, n):
        if i % 4 == 3:  # every fourth renders a thumbnail
            r = await c.post("/v1/summaries", files=_files(walk_upload), params={"count": n, "scene": "thumbnail"})
            return r, "png"
        return await c.post("/v1/keyframes", files=_files(walk_upload), params={"count": n}), "json"

    async def run():
        limits = httpx.Limits(max_connections=32)
        async with httpx.AsyncClient(base_url=server.url, timeout=300, limits=limits) as c:
            return await asyncio.gather(*(one(c, i, n) for i, n in enumerate(counts)))

    answers = asyncio.run(run())
    for (r, kind), n in zip(answers, counts):
        assert r.status_code == 200, r.text
        if kind == "png":
            assert r.content.startswith(b"\x89PNG\r\n\x1a\n")
            assert r.headers["x-keyframes"] == ",".join(map(str, expect[n]))
        else:
            assert r.json()["keyframes"] == expect[n]
    health = server.health()["workers"]
    assert health["alive"] == MAIN_LIMITS["workers"] and health["busy"] == 0 and health["waiting"] == 0


# --- property-based ------------------------------------------------------------------------

@pytest.mark.slow
def test_mutated_files_never_5xx(server, walk_upload):
    """Real files with one line broken: the readers answer 200 or a 4xx line, never a 5xx."""
    hypothesis = pytest.importorskip("hypothesis")
    from hypothesis import strategies as st

    junk = st.sampled_from([b"", b"nan", b"1e999", b"-", b"\x00\xff", b"root", b":bonedata", b"begin", b"end",
                            b"dof rx ry", b"1 2 3", b"limits (-inf inf)", b"\xe3\x81\x82"])

    @hypothesis.settings(max_examples=40, deadline=None, derandomize=True,
                         suppress_health_check=list(hypothesis.HealthCheck))
    @hypothesis.given(which=st.sampled_from(["motion", "skeleton"]), where=st.floats(0, 1),
                      how=st.sampled_from(["replace", "delete", "truncate", "token"]), text=junk)
    def check(which, where, how, text):
        name, data = walk_upload[which]
        lines = data.split(b"\n")
        i = int(where * (len(lines) - 1))
        if how == "replace":
            lines[i] = text
        elif how == "delete":
            del lines[i]
        elif how == "truncate":
            lines = lines[: i + 1]
        else:
            tokens = lines[i].split()
            if tokens:
                tokens[int(where * 97) % len(tokens)] = text
            lines[i] = b" ".join(tokens)
        upload = dict(walk_upload, **{which: (name, b"\n".join(lines))})
        r = client.post("/v1/keyframes", files=_files(upload))
        assert r.status_code < 500, r.text
        if r.status_code != 200:
            _assert_error(r, r.status_code)

    with server.client() as client:
        check()


@pytest.mark.slow
def test_openapi_fuzz_no_5xx(server):
    """schemathesis, from the server's own OpenAPI document: no 5xx, answers as documented."""
    schemathesis = pytest.importorskip("schemathesis")
    from hypothesis import HealthCheck, given, settings
    from schemathesis.checks import not_a_server_error
    from schemathesis.specs.openapi.checks import (content_type_conformance, response_schema_conformance,
                                                   status_code_conformance)

    schema = schemathesis.openapi.from_url(f"{server.url}/openapi.json")
    checks = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
    seen = []
    for operation in schema.get_all_operations():
        op = operation.ok()

        @settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
        @given(case=op.as_strategy())
        def fuzz(case):
            response = case.call_and_validate(checks=checks, timeout=120)
            seen.append(response.status_code)

        fuzz()
    assert seen and max(seen) < 500


# --- the server afterwards, and the CLI ------------------------------------------------------

def test_server_healthy_and_clean_afterwards(server):
    health = server.health()
    assert health["status"] == "ok"
    assert health["workers"]["alive"] == MAIN_LIMITS["workers"] and health["workers"]["busy"] == 0
    # Uploads go to the readers as bytes: nothing of them is ever written to disk.
    leftovers = [p.name for p in Path(server.tmpdir).iterdir()]
    assert leftovers == [], f"the server wrote {leftovers} to its temp folder"


@pytest.mark.wheel
def test_cli_serve_binds_loopback_by_default(tmp_path):
    psutil = pytest.importorskip("psutil")
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # a tiny window for another process to take the port; the test then fails loudly
    proc = subprocess.Popen([PY, "-m", "kaihara_kf", "serve", "--port", str(port), "--workers", "1",
                             "--log-level", "warning"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        wait_ready(f"http://127.0.0.1:{port}", proc, 1)
        me = psutil.Process(proc.pid)
        listening = [c.laddr for c in me.net_connections("inet") if c.status == psutil.CONN_LISTEN]
        assert [(a.ip, a.port) for a in listening] == [("127.0.0.1", port)]
        # (spawn also starts multiprocessing's resource tracker: not a worker)
        workers = [p for p in me.children() if "spawn_main" in " ".join(p.cmdline())]
        assert len(workers) == 1
        # A second server on the same port: one line, exit status 2.
        clash = subprocess.run([PY, "-m", "kaihara_kf", "serve", "--port", str(port)], capture_output=True,
                               text=True, timeout=60)
        assert clash.returncode == 2
        assert clash.stderr.strip().count("\n") == 0 and f"cannot listen on 127.0.0.1:{port}" in clash.stderr
    finally:
        stop(proc)
    assert proc.returncode == 0, proc.stderr.read().decode()[-2000:]
    assert not any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers)


@pytest.mark.wheel
def test_import_does_not_load_the_web_stack():
    code = ("import sys, kaihara_kf, kaihara_kf.service, kaihara_kf.cli; "
            "print(sorted(m for m in ('fastapi', 'uvicorn', 'starlette', 'multipart', 'python_multipart', 'h11', "
            "'fastapi_offline', 'prometheus_client') "
            "if m in sys.modules))")
    out = subprocess.run([PY, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
