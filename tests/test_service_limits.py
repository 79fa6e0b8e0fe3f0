"""Per-client limits (issue 29): requests per second and jobs in flight, by token or by address,
and who a client is behind a trusted proxy. Real servers on 127.0.0.1; every loop is bounded
in count and time, and every client is on loopback (127.0.0.1 and 127.0.0.2)."""

import asyncio
import os
import secrets
import threading
import time

import pytest

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")

from _service_util import files, start_server, stop

FLOOD, CALM = secrets.token_urlsafe(24), secrets.token_urlsafe(24)


def _bearer(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


def _tokens(tmp_path) -> str:
    path = tmp_path / "tokens"
    path.write_text(f"flood: {FLOOD}\ncalm: {CALM}\n")
    os.chmod(path, 0o600)
    return str(path)


def _client(srv, source: str = "127.0.0.1", **kw) -> httpx.Client:
    """A client whose connections come from ``source`` (any 127.x address is this machine)."""
    return httpx.Client(base_url=srv.url, timeout=60, transport=httpx.HTTPTransport(local_address=source), **kw)


def _assert_429(r, error: str) -> int:
    assert r.status_code == 429, r.text
    body = r.json()
    assert body["error"] == error and body["request_id"] == r.headers["x-request-id"] and "\n" not in body["detail"]
    wait = int(r.headers["retry-after"])
    assert wait >= 1
    return wait


def _until_limited(c, path="/v1/scenes", limit: int = 200, **kw):
    """Requests until the first 429 (at most ``limit``): (the 429, how many got through)."""
    for n in range(limit):
        r = c.get(path, **kw)
        if r.status_code == 429:
            return r, n
        assert r.status_code == 200, r.text
    raise AssertionError(f"{limit} requests in a row were not limited")


# --- requests per second --------------------------------------------------------------------

def test_rate_limit_is_per_token(tmp_path):
    srv = start_server(tmp_path, workers=1, tokens_file=_tokens(tmp_path), rate=2, burst=4)
    try:
        with srv.client() as c:
            r, passed = _until_limited(c, headers=_bearer(FLOOD))
            wait = _assert_429(r, "rate_limited")
            assert passed >= 4  # the burst went through
            # The other token has its own bucket; operators' probes have none.
            assert c.get("/v1/scenes", headers=_bearer(CALM)).status_code == 200
            assert c.get("/healthz").status_code == 200
            time.sleep(wait)  # what Retry-After said: the bucket has a token again
            assert c.get("/v1/scenes", headers=_bearer(FLOOD)).status_code == 200
            metrics = c.get("/metrics").text
    finally:
        stop(srv.proc)
    assert 'kaihara_kf_refused_total{reason="rate_limited",token="flood"}' in metrics


def test_wrong_tokens_are_rate_limited_by_address(tmp_path):
    # A slow refill (one request per 5 s), so the bucket stays empty while the test runs.
    srv = start_server(tmp_path, workers=1, tokens_file=_tokens(tmp_path), rate=0.2, burst=3)
    try:
        with _client(srv, "127.0.0.2") as guesser, _client(srv, "127.0.0.1") as other:
            for _ in range(3):
                assert guesser.get("/v1/scenes", headers=_bearer("x" * 30)).status_code == 401
            _assert_429(guesser.get("/v1/scenes", headers=_bearer("y" * 30)), "rate_limited")
            assert other.get("/v1/scenes", headers=_bearer(CALM)).status_code == 200
    finally:
        stop(srv.proc)


def test_rate_limit_is_per_address_without_tokens(tmp_path):
    srv = start_server(tmp_path, workers=1, rate=2, burst=3, trusted_proxies=[])
    try:
        with _client(srv, "127.0.0.2") as a, _client(srv, "127.0.0.3") as b:
            _assert_429(_until_limited(a)[0], "rate_limited")
            assert b.get("/v1/scenes").status_code == 200
    finally:
        stop(srv.proc)


def test_forwarded_for_is_believed_from_a_trusted_proxy_only(tmp_path):
    """Behind the proxy (on this machine, 127.0.0.1) each X-Forwarded-For client has its own
    bucket; a client that is not the proxy cannot choose its identity by writing the header."""
    srv = start_server(tmp_path, workers=1, rate=0.2, burst=2, trusted_proxies=["127.0.0.1"], log_level="info")
    try:
        with _client(srv, "127.0.0.1") as proxy, _client(srv, "127.0.0.2") as direct:
            one = {"X-Forwarded-For": "198.51.100.7"}
            _assert_429(_until_limited(proxy, headers=one)[0], "rate_limited")
            assert proxy.get("/v1/scenes", headers={"X-Forwarded-For": "198.51.100.8"}).status_code == 200
            # The rightmost address the proxy did not add itself is the client; what the client
            # wrote further left is not believed.
            spoof = {"X-Forwarded-For": "203.0.113.50, 198.51.100.7"}
            _assert_429(proxy.get("/v1/scenes", headers=spoof), "rate_limited")
            statuses = [direct.get("/v1/scenes", headers={"X-Forwarded-For": f"192.0.2.{i}"}).status_code
                        for i in range(6)]
            assert 429 in statuses, statuses
            rid = proxy.get("/healthz", headers={"X-Forwarded-For": "198.51.100.9"}).headers["x-request-id"]
        srv.wait_for_log(rid)
    finally:
        stop(srv.proc)
    line = srv.log_line(rid)
    assert line.split()[1] == "198.51.100.9", line  # the access log names the proxy's client


# --- jobs in flight ---------------------------------------------------------------------------

def test_one_client_flooding_does_not_starve_another(tmp_path, walk_upload):
    """A client firing 12 slow uploads at a time, three times over, against two workers and a
    one-place queue: without a per-client limit its jobs fill the workers and the queue and the
    other client gets 503s; with one job each, the other client's uploads all answer."""
    srv = start_server(tmp_path, workers=2, max_queue=1, timeout_s=60, per_client=1,
                       tokens_file=_tokens(tmp_path))
    upload = files(walk_upload)

    async def flood():
        limits = httpx.Limits(max_connections=12)
        async with httpx.AsyncClient(base_url=srv.url, timeout=60, limits=limits, headers=_bearer(FLOOD)) as c:
            answers = []
            for _ in range(3):
                answers += await asyncio.gather(*(
                    c.post("/v1/keyframes", files=upload, params={"_hook": "sleep:1"}) for _ in range(12)))
            return answers

    flooded: dict = {}
    flooder = threading.Thread(target=lambda: flooded.setdefault("answers", asyncio.run(flood())))
    calm = []
    try:
        flooder.start()
        with srv.client(timeout=60, headers=_bearer(CALM)) as c:
            for _ in range(200):  # until the flood holds a worker
                if srv.health()["workers"]["busy"]:
                    break
                time.sleep(0.02)
            for count in (2, 3, 4, 5):
                calm.append(c.post("/v1/keyframes", files=upload, params={"count": count}))
        flooder.join(120)
        with srv.client() as c:
            metrics = c.get("/metrics").text
    finally:
        stop(srv.proc)
    assert not flooder.is_alive()
    for count, r in zip((2, 3, 4, 5), calm):
        assert r.status_code == 200 and len(r.json()["keyframes"]) == count, r.text
    statuses = [r.status_code for r in flooded["answers"]]
    assert set(statuses) <= {200, 429} and statuses.count(200) >= 3, statuses
    _assert_429(next(r for r in flooded["answers"] if r.status_code == 429), "too_many_jobs")
    assert 'kaihara_kf_refused_total{reason="too_many_jobs",token="flood"}' in metrics


def test_jobs_per_address_without_tokens(tmp_path, walk_upload):
    srv = start_server(tmp_path, workers=2, timeout_s=60, per_client=1)
    answer = {}
    try:
        with _client(srv, "127.0.0.2") as a, _client(srv, "127.0.0.3") as b:
            slow = threading.Thread(target=lambda: answer.setdefault("r", a.post(
                "/v1/keyframes", files=files(walk_upload), params={"_hook": "sleep:3"})))
            slow.start()
            for _ in range(200):
                if srv.health()["workers"]["busy"]:
                    break
                time.sleep(0.02)
            with _client(srv, "127.0.0.2") as a2:
                _assert_429(a2.post("/v1/keyframes", files=files(walk_upload)), "too_many_jobs")
                assert a2.get("/v1/scenes").status_code == 200  # only jobs are counted
            assert b.post("/v1/keyframes", files=files(walk_upload), params={"count": 3}).status_code == 200
            slow.join(60)
    finally:
        stop(srv.proc)
    assert answer["r"].status_code == 200


# --- the limiters themselves (a fake clock) ---------------------------------------------------------

def test_token_bucket_refills_at_its_rate():
    from kaihara_kf.service.limits import RateLimiter, default_burst

    now = [100.0]
    rl = RateLimiter(2.0, 3, clock=lambda: now[0])
    assert [rl.take("a") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert rl.take("a") == pytest.approx(0.5)
    assert rl.take("b") == 0.0
    now[0] += 0.5
    assert rl.take("a") == 0.0 and rl.take("a") == pytest.approx(0.5)
    now[0] += 60
    assert [rl.take("a") for _ in range(4)][-1] > 0  # refilled to the burst, no further
    assert default_burst(1) == 10 and default_burst(40) == 80


def test_limiter_memory_is_bounded():
    from kaihara_kf.service.limits import RateLimiter

    now = [0.0]
    rl = RateLimiter(1.0, 2, max_clients=100, clock=lambda: now[0])
    for i in range(1000):
        rl.take(f"client-{i}")
        now[0] += 0.001
    assert len(rl._buckets) <= 100


def test_trusted_proxy_rules():
    from kaihara_kf.service.limits import TrustedProxies

    def scope(peer, xff=None):
        return {"client": (peer, 1234), "headers": [(b"x-forwarded-for", xff.encode())] if xff else []}

    t = TrustedProxies(["127.0.0.1", "10.0.0.0/8"])
    assert t.client_address(scope("127.0.0.1", "198.51.100.1")) == "198.51.100.1"
    assert t.client_address(scope("127.0.0.1", "198.51.100.1, 10.1.2.3")) == "198.51.100.1"  # two proxies
    assert t.client_address(scope("127.0.0.1", "evil, 198.51.100.1")) == "198.51.100.1"
    assert t.client_address(scope("127.0.0.1", "198.51.100.1, not-an-ip")) == "127.0.0.1"
    assert t.client_address(scope("192.0.2.9", "198.51.100.1")) == "192.0.2.9"  # not a proxy: its own address
    assert t.client_address(scope("::ffff:127.0.0.1", "198.51.100.1")) == "198.51.100.1"
    assert TrustedProxies().client_address(scope("127.0.0.1", "198.51.100.1")) == "127.0.0.1"


def test_the_queue_bound_holds_for_a_burst_at_idle_workers(tmp_path, walk_upload):
    """Eight uploads at once at one idle worker and a one-place queue: one runs, one waits, six
    get 503 (the pool used to let a whole burst queue while its worker was still idle)."""
    srv = start_server(tmp_path, workers=1, max_queue=1, timeout_s=60)
    upload = files(walk_upload)

    async def burst():
        async with httpx.AsyncClient(base_url=srv.url, timeout=60, limits=httpx.Limits(max_connections=8)) as c:
            # 3 s per job: far longer than eight uploads take to arrive, so nothing is done early.
            return await asyncio.gather(*(c.post("/v1/keyframes", files=upload, params={"_hook": "sleep:3"})
                                          for _ in range(8)))

    try:
        answers = asyncio.run(burst())
    finally:
        stop(srv.proc)
    statuses = sorted(r.status_code for r in answers)
    assert statuses == [200, 200] + [503] * 6, statuses
