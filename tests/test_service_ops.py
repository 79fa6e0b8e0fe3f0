"""The service as operators meet it: request ids, access logs, /metrics, HEAD, draining on SIGTERM,
and the options table shared with the CLI. Real servers on 127.0.0.1."""

import json
import os
import re
import signal
import threading
import time

import pytest

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")
pytest.importorskip("prometheus_client")

from _service_util import files, start_server, stop


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = start_server(tmp_path_factory.mktemp("ops"), workers=2, log_level="info", log_format="json")
    yield srv
    stop(srv.proc)


def _metric(text: str, name: str, **labels) -> float:
    """One sample of a Prometheus text exposition (0 when absent)."""
    from prometheus_client.parser import text_string_to_metric_families

    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == name and all(sample.labels.get(k) == v for k, v in labels.items()):
                return sample.value
    return 0.0


# --- request ids and the access log -------------------------------------------------------------

def test_every_answer_has_a_request_id(server, walk_upload):
    with server.client() as c:
        ok = c.get("/healthz")
        missing = c.get("/nope")
        bad = c.post("/v1/keyframes", files=files(walk_upload), params={"scene": "x"})
    ids = [r.headers.get("x-request-id") for r in (ok, missing, bad)]
    assert all(i and re.fullmatch(r"[0-9a-f]{32}", i) for i in ids) and len(set(ids)) == 3, ids
    assert missing.status_code == 404 and missing.json()["request_id"] == ids[1]
    assert bad.status_code == 422 and bad.json()["request_id"] == ids[2]


def test_incoming_request_id_honoured_only_when_sane(server, walk_upload):
    with server.client() as c:
        mine = c.post("/v1/keyframes", files=files(walk_upload), params={"count": 3},
                      headers={"X-Request-ID": "proxy-7f3a.42"})
        forged = c.get("/healthz", headers={"X-Request-ID": "a b\"} injected"})
        long = c.get("/healthz", headers={"X-Request-ID": "x" * 500})
    assert mine.status_code == 200 and mine.headers["x-request-id"] == "proxy-7f3a.42"
    for r in (forged, long):
        assert re.fullmatch(r"[0-9a-f]{32}", r.headers["x-request-id"]), r.headers["x-request-id"]
    # The JSON access log names the same id, one object per line.
    end = time.monotonic() + 10
    while time.monotonic() < end and "proxy-7f3a.42" not in server.log():
        time.sleep(0.1)
    lines = [json.loads(line) for line in server.log().splitlines() if line.startswith("{")]
    entry = [e for e in lines if e["request_id"] == "proxy-7f3a.42"]
    assert len(entry) == 1 and entry[0]["path"] == "/v1/keyframes" and entry[0]["status"] == 200, entry
    assert entry[0]["duration_ms"] > 0 and entry[0]["method"] == "POST"


def test_text_access_log_has_the_id(tmp_path, walk_upload):
    srv = start_server(tmp_path, workers=1, log_level="info")
    try:
        with srv.client() as c:
            rid = c.get("/healthz").headers["x-request-id"]
        srv.wait_for_log(rid)
    finally:
        stop(srv.proc)
    line = srv.log_line(rid)
    assert '"GET /healthz HTTP/1.1" 200' in line and f"id={rid}" in line


def test_head_healthz(server):
    with server.client() as c:
        r = c.head("/healthz")
    assert r.status_code == 200 and r.content == b"" and r.headers["x-request-id"]


# --- metrics ------------------------------------------------------------------------------------

def test_metrics_move_after_requests(server, walk_upload):
    with server.client() as c:
        before = c.get("/metrics")
        assert before.status_code == 200 and before.headers["content-type"].startswith("text/plain")
        r = c.post("/v1/keyframes", files=files(walk_upload), params={"count": 4})
        assert r.status_code == 200
        r = c.post("/v1/summaries", files=files(walk_upload), params={"count": 3, "scene": "thumbnail"})
        assert r.status_code == 200
        r = c.post("/v1/keyframes", files=files({"motion": walk_upload["motion"]}))
        assert r.status_code == 422
        after = c.get("/metrics")
    b, a = before.text, after.text
    key = dict(endpoint="/v1/keyframes", status="200")
    assert _metric(a, "kaihara_kf_requests_total", **key) == _metric(b, "kaihara_kf_requests_total", **key) + 1
    key = dict(endpoint="/v1/keyframes", status="422")
    assert _metric(a, "kaihara_kf_requests_total", **key) == _metric(b, "kaihara_kf_requests_total", **key) + 1
    for op in ("keyframes", "summary"):
        assert _metric(a, "kaihara_kf_render_seconds_count", op=op) == \
            _metric(b, "kaihara_kf_render_seconds_count", op=op) + 1
    assert _metric(a, "kaihara_kf_render_seconds_sum", op="summary") > _metric(b, "kaihara_kf_render_seconds_sum",
                                                                                op="summary")
    assert _metric(a, "kaihara_kf_rejected_uploads_total", reason="missing_field") == \
        _metric(b, "kaihara_kf_rejected_uploads_total", reason="missing_field") + 1
    assert _metric(a, "kaihara_kf_jobs_total") == _metric(b, "kaihara_kf_jobs_total") + 2
    assert _metric(a, "kaihara_kf_pool_size") == 2 and _metric(a, "kaihara_kf_workers_alive") == 2
    assert _metric(a, "kaihara_kf_workers_busy") == 0 and _metric(a, "kaihara_kf_queue_length") == 0
    assert "kaihara_kf_worker_restarts_total" in a


def test_metrics_count_restarts_and_busy_workers(tmp_path, walk_upload):
    srv = start_server(tmp_path, workers=1, timeout_s=60)
    try:
        with srv.client() as c:
            assert _metric(c.get("/metrics").text, "kaihara_kf_worker_restarts_total") == 0
            done = {}
            t = threading.Thread(target=lambda: done.setdefault("r", httpx.post(
                f"{srv.url}/v1/keyframes", files=files(walk_upload), params={"_hook": "sleep:3"}, timeout=60)))
            t.start()
            busy = 0
            for _ in range(100):  # until the stalled job holds the worker
                busy = _metric(c.get("/metrics").text, "kaihara_kf_workers_busy")
                if busy:
                    break
                time.sleep(0.05)
            t.join(60)
            assert busy == 1 and done["r"].status_code == 200
            assert c.post("/v1/keyframes", files=files(walk_upload), params={"_hook": "exit"}).status_code == 500
            text = c.get("/metrics").text
    finally:
        stop(srv.proc)
    assert _metric(text, "kaihara_kf_worker_restarts_total") == 1
    assert _metric(text, "kaihara_kf_rejected_uploads_total", reason="worker_crashed") == 1


# --- one option table with the CLI --------------------------------------------------------------

def test_unit_and_method_as_the_cli_accepts(server, cmu_bvh_dir):
    from kaihara_kf.selection import METHODS

    data = (cmu_bvh_dir / "02_01.bvh").read_bytes()
    with server.client() as c:
        for unit in ("cmu", "dm", "in", "0.0254"):
            r = c.post("/v1/keyframes", files={"motion": ("walk.bvh", data)}, params={"count": 4, "unit": unit})
            assert r.status_code == 200, (unit, r.text)
        r = c.post("/v1/keyframes", files={"motion": ("walk.bvh", data)}, data={"method": METHODS[0], "count": "3"})
        assert r.status_code == 200 and r.json()["params"]["method"] == METHODS[0], r.text
        r = c.post("/v1/keyframes", files={"motion": ("walk.bvh", data)}, params={"method": "bogus"})
        assert r.status_code == 422 and r.json()["error"] == "invalid_option" and "method" in r.json()["detail"]


@pytest.mark.parametrize("name, value", [("fps", "1e-200"), ("fps", "1e9"), ("delta", "1e300"),
                                         ("gamma", "0.01"), ("delta", "inf"), ("unit", "1e-30")])
def test_numeric_ranges_from_the_table(server, walk_upload, name, value):
    with server.client() as c:
        r = c.post("/v1/keyframes", files=files(walk_upload), params={name: value})
    body = r.json()
    assert r.status_code == 422 and body["error"] == "invalid_option", r.text
    assert body["detail"].startswith(f"{name}:") or body["detail"].startswith(f"{name} "), body
    others = {"fps", "delta", "gamma", "unit"} - {name}
    assert not any(o in body["detail"] for o in others), body  # an fps error talks about fps


def test_openapi_is_the_option_table(server):
    from kaihara_kf.options import FPS_RANGE, LAYOUTS, WIDTH_RANGE, option
    from kaihara_kf.selection import METHODS

    with server.client() as c:
        doc = c.get("/openapi.json").json()
    props = doc["paths"]["/v1/summaries"]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"][
        "properties"]
    assert props["method"]["enum"] == list(METHODS)
    assert props["layout"]["enum"] == list(LAYOUTS)
    assert (props["fps"]["minimum"], props["fps"]["maximum"]) == FPS_RANGE
    assert (props["delta"]["minimum"], props["delta"]["maximum"]) == WIDTH_RANGE
    assert props["delta"]["description"] == option("delta").help
    for unit in ("cmu", "dm", "0.01"):
        assert re.fullmatch(props["unit"]["pattern"], unit)
    assert "mapping" not in props and "backend" not in props and "skeleton" in props
    assert "/metrics" in doc["paths"] and "head" in doc["paths"]["/healthz"]


# --- SIGTERM ----------------------------------------------------------------------------------

@pytest.mark.parametrize("target", ["server", "process group"])
def test_sigterm_finishes_the_request_in_flight_then_exits_0(tmp_path, walk_upload, target):
    # systemd and many supervisors signal the whole group: the workers must not die of it.
    srv = start_server(tmp_path, workers=1, grace_s=30, new_session=target == "process group")
    answer = {}

    def slow():
        answer["r"] = httpx.post(f"{srv.url}/v1/keyframes", files=files(walk_upload),
                                 params={"count": 5, "_hook": "sleep:3"}, timeout=60)

    t = threading.Thread(target=slow)
    t.start()
    try:
        for _ in range(200):
            if srv.health()["workers"]["busy"] == 1:
                break
            time.sleep(0.05)
        if target == "server":
            srv.proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(srv.proc.pid, signal.SIGTERM)
        # Stops accepting: a new connection is refused (or closed unanswered) well before
        # the request in flight ends.
        refused = None
        for _ in range(100):
            try:
                httpx.get(f"{srv.url}/healthz", timeout=1)
            except httpx.HTTPError as exc:
                refused = exc
                break
            time.sleep(0.02)
        t.join(60)
        code = srv.proc.wait(timeout=60)
    finally:
        stop(srv.proc)
    assert refused is not None, "the server kept accepting after SIGTERM"
    r = answer["r"]
    assert r.status_code == 200 and len(r.json()["keyframes"]) == 5, r.text
    assert code == 0, srv.log()[-2000:]


def test_sigterm_grace_period_bounds_the_wait(tmp_path, walk_upload):
    srv = start_server(tmp_path, workers=1, grace_s=1, timeout_s=120)
    answer = {}

    def stuck():
        try:
            answer["r"] = httpx.post(f"{srv.url}/v1/keyframes", files=files(walk_upload), params={"_hook": "sleep:300"},
                                     timeout=120)
        except httpx.HTTPError as exc:
            answer["r"] = exc

    t = threading.Thread(target=stuck)
    t.start()
    try:
        for _ in range(200):
            if srv.health()["workers"]["busy"] == 1:
                break
            time.sleep(0.05)
        srv.proc.send_signal(signal.SIGTERM)
        code = srv.proc.wait(timeout=60)  # not the 300 s of the stuck job
        t.join(60)
    finally:
        stop(srv.proc)
    assert code == 0, srv.log()[-2000:]
    assert not t.is_alive()


def test_behind_a_prefix_stripping_proxy(tmp_path):
    """``--root-path /kf``: what a proxy serving the service under /kf/ (prefix stripped) needs."""
    srv = start_server(tmp_path, workers=1, root_path="/kf")
    try:
        with srv.client() as c:
            docs = c.get("/docs")  # the proxy has stripped /kf
            doc = c.get("/openapi.json").json()
            health = c.get("/healthz")
    finally:
        stop(srv.proc)
    assert docs.status_code == 200 and "'/kf/openapi.json'" in docs.text and "/kf/static-offline-docs/" in docs.text
    assert docs.headers["content-security-policy"].startswith("default-src 'self'")
    assert doc["servers"] == [{"url": "/kf"}]
    assert health.status_code == 200 and health.headers["x-request-id"]


def test_in_flight_cap_answers_503_json_and_spares_healthz(tmp_path, walk_upload):
    srv = start_server(tmp_path, workers=1, max_concurrency=1, timeout_s=60)
    answer = {}
    t = threading.Thread(target=lambda: answer.setdefault("r", httpx.post(
        f"{srv.url}/v1/keyframes", files=files(walk_upload), params={"_hook": "sleep:3"}, timeout=60)))
    t.start()
    try:
        for _ in range(200):
            if srv.health()["workers"]["busy"] == 1:
                break
            time.sleep(0.05)
        with srv.client() as c:
            over = c.post("/v1/keyframes", files=files(walk_upload))
            health = c.get("/healthz")
            scrape = c.get("/metrics")
        t.join(60)
    finally:
        stop(srv.proc)
    assert over.status_code == 503 and over.json()["error"] == "busy" and over.headers["retry-after"]
    assert over.json()["request_id"] == over.headers["x-request-id"]
    assert health.status_code == 200 and scrape.status_code == 200
    assert answer["r"].status_code == 200


def test_openapi_has_one_operation_id_each_and_no_warning(tmp_path):
    """GET and HEAD /healthz used to share one id: FastAPI warned 'Duplicate Operation ID' on stderr."""
    srv = start_server(tmp_path, workers=1, log_level="info")
    try:
        with srv.client() as c:
            doc = c.get("/openapi.json").json()
            assert c.head("/healthz").status_code == 200 and c.get("/healthz").status_code == 200
    finally:
        stop(srv.proc)
    ids = [op["operationId"] for ops in doc["paths"].values() for op in ops.values()]
    assert len(ids) == len(set(ids)), ids
    assert {"healthz_get", "healthz_head"} <= set(ids)
    log = srv.log()
    assert "Application startup complete" in log  # the log is the server's stderr, and it was read
    assert "Duplicate Operation ID" not in log and "Warning" not in log, log[-2000:]
