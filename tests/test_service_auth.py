"""Bearer tokens against real servers on 127.0.0.1 (issue 29): no token, a wrong one, the right
one (plain and hashed), the metrics token, the browser's login and session cookie, revocation
by SIGHUP, and what a 401 may say. Also the tokens file's errors at start (CLI, exit 2)."""

import hashlib
import json
import os
import re
import secrets
import signal
import subprocess
import sys
import threading
import time

import pytest

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")

from _service_util import files, start_server, stop

PY = sys.executable
CI, ARCHIVE, PROM = (secrets.token_urlsafe(24) for _ in range(3))


def _write_tokens(path, text: str) -> None:
    tmp = f"{path}.new"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)  # as an editor or a deploy tool does: the server never reads half a file


def _bearer(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def tokens_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("tokens") / "tokens"
    _write_tokens(path, f"# clients of this server\nci: {CI}\n\n"
                        f"archive: sha256:{hashlib.sha256(ARCHIVE.encode()).hexdigest()}\nprom:{PROM}\n")
    return path


@pytest.fixture(scope="module")
def server(tmp_path_factory, tokens_path):
    srv = start_server(tmp_path_factory.mktemp("auth"), workers=1, tokens_file=str(tokens_path),
                       metrics_token="prom", log_level="info", log_format="json")
    yield srv
    stop(srv.proc)


def _assert_401(r, hint: str | None = None) -> dict:
    assert r.status_code == 401, r.text
    assert r.headers["content-type"].startswith("application/json")
    challenge = r.headers["www-authenticate"]
    assert challenge.startswith("Bearer "), challenge
    if hint:
        assert f'error="{hint}"' in challenge, challenge
    body = r.json()
    assert set(body) == {"error", "detail", "request_id"} and body["request_id"] == r.headers["x-request-id"]
    # Nothing of the inside: no stack, no module or file, no token, no server path.
    text = r.text
    for leak in ("Traceback", 'File "', "kaihara_kf", ".py", CI, ARCHIVE, PROM, "tokens file", "/tmp", "sha256"):
        assert leak not in text, (leak, text)
    assert "\n" not in body["detail"] and len(text) < 300
    return body


ROUTES = [("GET", "/v1/scenes"), ("POST", "/v1/keyframes"), ("GET", "/openapi.json"), ("GET", "/docs"),
          ("GET", "/redoc"), ("GET", "/"), ("POST", "/"), ("GET", "/static-offline-docs/swagger-ui.css"),
          ("GET", "/no-such-route")]


def test_no_token_and_wrong_token_are_401_everywhere(server, walk_upload):
    with server.client() as c:
        for method, path in ROUTES:
            kw = {"files": files(walk_upload)} if method == "POST" else {}
            _assert_401(c.request(method, path, **kw))
            _assert_401(c.request(method, path, headers=_bearer(CI + "x"), **kw), "invalid_token")
            _assert_401(c.request(method, path, headers={"Authorization": f"Basic {CI}"}, **kw), "invalid_request")
            # The metrics token opens /metrics only.
            _assert_401(c.request(method, path, headers=_bearer(PROM), **kw), "invalid_token")


def test_right_token_plain_and_hashed(server, walk_upload):
    with server.client() as c:
        for token in (CI, ARCHIVE):
            r = c.post("/v1/keyframes", files=files(walk_upload), params={"count": 4}, headers=_bearer(token))
            assert r.status_code == 200 and len(r.json()["keyframes"]) == 4, r.text
            assert c.get("/v1/scenes", headers=_bearer(token)).status_code == 200
            assert c.get("/docs", headers=_bearer(token)).status_code == 200
            doc = c.get("/openapi.json", headers=_bearer(token)).json()
    assert doc["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
    assert doc["security"] == [{"bearer": []}] and doc["paths"]["/healthz"]["get"]["security"] == []
    assert "401" in doc["paths"]["/v1/summaries"]["post"]["responses"]


def test_healthz_open_metrics_behind_its_own_token(server):
    with server.client() as c:
        assert c.get("/healthz").status_code == 200 and c.head("/healthz").status_code == 200
        _assert_401(c.get("/metrics"))
        _assert_401(c.get("/metrics", headers=_bearer(CI)), "invalid_token")
        assert c.get("/v1/scenes", headers=_bearer(CI)).status_code == 200
        r = c.get("/metrics", headers=_bearer(PROM))
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    # Names as labels, never the tokens.
    assert re.search(r'kaihara_kf_token_requests_total\{status="200",token="ci"\} [1-9]', r.text), r.text[-2000:]
    assert 'kaihara_kf_refused_total{reason="unauthorized",token="-"}' in r.text
    assert CI not in r.text and PROM not in r.text and ARCHIVE not in r.text


def test_access_log_names_the_token_never_its_value(server):
    with server.client() as c:
        rid = c.get("/v1/scenes", headers=_bearer(ARCHIVE)).headers["x-request-id"]
        stranger = c.get("/v1/scenes").headers["x-request-id"]
    end = time.monotonic() + 10
    while time.monotonic() < end and stranger not in server.log():
        time.sleep(0.1)
    entries = {e["request_id"]: e for e in map(json.loads, (ln for ln in server.log().splitlines() if ln[:1] == "{"))}
    assert entries[rid]["token"] == "archive" and entries[rid]["status"] == 200
    assert entries[stranger]["token"] is None and entries[stranger]["status"] == 401
    log = server.log()
    assert CI not in log and ARCHIVE not in log and PROM not in log


# --- the browser's way in -------------------------------------------------------------------------

def _login(c, server, token, next_path="/", origin=None):
    return c.post("/login", data={"token": token, "next": next_path}, headers={"Origin": origin or server.url})


def test_page_without_session_is_a_login_form(server):
    with server.client() as c:
        r = c.get("/docs", headers={"Accept": "text/html,application/xhtml+xml"})
    assert r.status_code == 401 and r.headers["content-type"].startswith("text/html")
    assert r.headers["www-authenticate"].startswith("Bearer")
    assert '<form class="login" method="post" action="/login">' in r.text
    assert 'name="next" value="/docs"' in r.text and "<script" not in r.text
    assert r.headers["content-security-policy"].startswith("default-src 'none'")


def test_login_sets_a_strict_httponly_session_that_works_without_javascript(server, cmu_dir):
    upload = files({"motion": ("02_01.amc", (cmu_dir / "02_01.amc").read_bytes()),
                    "skeleton": ("02.asf", (cmu_dir / "02.asf").read_bytes())})
    with server.client() as c:
        wrong = _login(c, server, CI[::-1], "/docs")
        assert wrong.status_code == 401 and "not accepted" in wrong.text and "set-cookie" not in wrong.headers
        r = _login(c, server, CI, "/docs")
        assert r.status_code == 303 and r.headers["location"] == "/docs"
        cookie = r.headers["set-cookie"]
        attrs = {a.strip().split("=")[0].lower() for a in cookie.split(";")}
        assert {"httponly", "samesite", "path", "max-age"} <= attrs and "SameSite=Strict" in cookie
        assert "secure" not in attrs  # plain HTTP here; over HTTPS it is (test_service_tls)
        value = c.cookies["kaihara_kf_session"]
        assert CI not in value and value.startswith("ci.")
        assert c.get("/", headers={"Accept": "text/html"}).status_code == 200  # the upload form
        assert c.get("/docs").status_code == 200
        # The upload form posted as a browser without scripts posts it: Origin is this site.
        page = c.post("/", files=upload, data={"scene": "thumbnail", "count": "4"}, headers={"Origin": server.url})
        assert page.status_code == 200 and "data:image/png;base64," in page.text, page.text[:300]
        # Another site's page cannot make the browser use the session (cross-site request forgery).
        for headers in ({"Origin": "http://evil.example"}, {"Sec-Fetch-Site": "cross-site"}, {}):
            forged = c.post("/v1/keyframes", files=upload, headers=headers)
            assert forged.status_code == 403 and forged.json()["error"] == "cross_site", forged.text
        same = c.post("/v1/keyframes", files=upload, data={"count": "3"}, headers={"Sec-Fetch-Site": "same-origin"})
        assert same.status_code == 200 and len(same.json()["keyframes"]) == 3
        out = c.get("/logout")
        assert out.status_code == 303 and "Max-Age=0" in out.headers["set-cookie"]
        _assert_401(c.get("/v1/scenes"))
        # The upload page posted after the session ended: the browser gets the form, not JSON.
        again = c.post("/", files=upload, headers={"Accept": "text/html", "Origin": server.url})
        assert again.status_code == 401 and 'class="login"' in again.text


def test_login_refuses_other_sites_and_foreign_return_paths(server):
    with server.client() as c:
        assert _login(c, server, CI, origin="http://evil.example").status_code == 403
        assert "set-cookie" not in _login(c, server, CI, origin="http://evil.example").headers
        for target in ("//evil.example/x", "https://evil.example/", "/\\evil.example", "docs"):
            assert _login(c, server, CI, target).headers["location"] == "/", target
        assert _login(c, server, PROM).status_code == 401  # the metrics token is not a login
        forged = c.cookies["kaihara_kf_session"].rsplit(".", 1)[0] + "." + "0" * 64
        c.cookies.clear()
        c.cookies.set("kaihara_kf_session", forged)
        body = _assert_401(c.get("/v1/scenes"))
    assert "session" in body["detail"]


def test_login_behind_a_prefix_stripping_proxy(tmp_path, tokens_path):
    """Under ``--root-path /kf`` (the README's nginx example): the form, the way back and the
    cookie's path name the prefix; the proxy's X-Forwarded-Proto makes the cookie Secure."""
    srv = start_server(tmp_path, workers=1, tokens_file=str(tokens_path), root_path="/kf")
    try:
        with srv.client() as c:
            form = c.get("/docs", headers={"Accept": "text/html"})  # the proxy has stripped /kf
            proxied = {"Origin": "https://kf.example.org", "X-Forwarded-Host": "kf.example.org",
                       "X-Forwarded-Proto": "https"}
            r = c.post("/login", data={"token": CI, "next": "/docs"}, headers=proxied)
            foreign = c.post("/login", data={"token": CI}, headers=dict(proxied, Origin="https://evil.example"))
    finally:
        stop(srv.proc)
    assert form.status_code == 401 and 'action="/kf/login"' in form.text
    assert r.status_code == 303 and r.headers["location"] == "/kf/docs", r.text
    cookie = r.headers["set-cookie"]
    assert "Path=/kf/" in cookie and "; Secure" in cookie and "SameSite=Strict" in cookie
    assert foreign.status_code == 403


# --- SIGHUP ----------------------------------------------------------------------------------

def test_sighup_revokes_and_adds_without_dropping_a_request(tmp_path, walk_upload):
    path = tmp_path / "tokens"
    old, kept, new = (secrets.token_urlsafe(20) for _ in range(3))
    _write_tokens(path, f"old: {old}\nkept: {kept}\n")
    srv = start_server(tmp_path, workers=1, tokens_file=str(path), timeout_s=60)
    answer = {}
    try:
        with srv.client() as browser:
            assert _login(browser, srv, old).status_code == 303
            assert browser.get("/v1/scenes").status_code == 200
            slow = threading.Thread(target=lambda: answer.setdefault("r", httpx.post(
                f"{srv.url}/v1/keyframes", files=files(walk_upload), params={"count": 3, "_hook": "sleep:3"},
                headers=_bearer(old), timeout=60)))
            slow.start()
            for _ in range(200):  # until the slow request holds the worker
                if srv.health()["workers"]["busy"] == 1:
                    break
                time.sleep(0.05)
            _write_tokens(path, f"kept: {kept}\nnew: {new}\n")
            srv.proc.send_signal(signal.SIGHUP)
            srv.wait_for_log("re-read")
            with srv.client() as c:
                _assert_401(c.get("/v1/scenes", headers=_bearer(old)), "invalid_token")
                assert c.get("/v1/scenes", headers=_bearer(kept)).status_code == 200
                assert c.get("/v1/scenes", headers=_bearer(new)).status_code == 200
            _assert_401(browser.get("/v1/scenes"))  # the revoked token's session ends with it
            slow.join(60)
            # A bad new file: the tokens in use stay, and one line says why.
            _write_tokens(path, f"kept: {kept}\nnew: short\n")
            srv.proc.send_signal(signal.SIGHUP)
            srv.wait_for_log("keeping the 2 tokens")
            with srv.client() as c:
                assert c.get("/v1/scenes", headers=_bearer(new)).status_code == 200
            assert srv.proc.poll() is None
    finally:
        stop(srv.proc)
    assert answer["r"].status_code == 200 and len(answer["r"].json()["keyframes"]) == 3, answer["r"].text
    log = srv.log()
    assert "tokens file re-read: 2 tokens (added new; removed old)" in log
    bad = [line for line in log.splitlines() if "keeping the" in line]
    assert len(bad) == 1 and ":2:" in bad[0] and "at least 16" in bad[0], bad
    assert old not in log and kept not in log and new not in log


# --- the tokens file at start ------------------------------------------------------------------

def _serve(*args, env=None):
    return subprocess.run([PY, "-m", "kaihara_kf", "serve", "--port", "0", *args], capture_output=True, text=True,
                          timeout=60, env=dict(os.environ, **(env or {})))


@pytest.mark.parametrize("text, expect", [
    ("ci abcdefghijklmnopqrstuvwxyz\n", r"tokens:1: expected 'name: token'"),
    ("# header\nci: short\n", r"tokens:2: the token of 'ci' is 5 characters; use at least 16"),
    ("ci: abcdefghijklmnopqrstuvwxyz\nci: zyxwvutsrqponmlkjihgfedcba\n",
     r"tokens:2: the name 'ci' is already on line 1"),
    ("a: abcdefghijklmnopqrstuvwxyz\nb: abcdefghijklmnopqrstuvwxyz\n", r"tokens:2: 'b' has the same token as 'a'"),
    ("ci: sha256:abc\n", r"tokens:1: the hash of 'ci' is not 64 hex digits"),
    ("bad name: abcdefghijklmnopqrstuvwxyz\n", r"tokens:1: the name 'bad name' is not"),
    ("# nothing\n", r"tokens: no tokens in it"),
])
def test_bad_tokens_file_is_one_line_and_exit_2(tmp_path, text, expect):
    path = tmp_path / "tokens"
    _write_tokens(path, text)
    r = _serve("--tokens", str(path))
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert re.search(expect, r.stderr) and "Traceback" not in r.stderr, r.stderr
    assert "abcdefghijklmnopqrstuvwxyz" not in r.stderr  # a token never goes to a log


def test_tokens_file_from_the_environment_and_its_other_errors(tmp_path):
    missing = tmp_path / "nope"
    r = _serve(env={"KAIHARA_KF_TOKENS_FILE": str(missing)})
    assert r.returncode == 2 and f"tokens file {missing}: no such file" in r.stderr, r.stderr
    r = _serve("--tokens", str(tmp_path))
    assert r.returncode == 2 and "is a directory" in r.stderr, r.stderr
    path = tmp_path / "tokens"
    _write_tokens(path, "ci: abcdefghijklmnopqrstuvwxyz\n")
    r = _serve("--tokens", str(path), "--metrics-token", "prom")
    assert r.returncode == 2 and "no entry named 'prom'" in r.stderr, r.stderr
    r = _serve("--metrics-token", "prom")
    assert r.returncode == 2 and "give the tokens file" in r.stderr, r.stderr
    assert all(line.count("\n") <= 1 for line in (r.stderr,))


def test_tokens_file_readable_by_others_warns(tmp_path):
    from kaihara_kf.service.auth import TokenStore

    path = tmp_path / "tokens"
    _write_tokens(path, "ci: abcdefghijklmnopqrstuvwxyz\n")
    code = f"from kaihara_kf.service.auth import TokenStore; TokenStore({str(path)!r})"
    quiet = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60)
    os.chmod(path, 0o644)
    loud = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60)
    assert quiet.stderr == "" and "can be read by other users" in loud.stderr, (quiet.stderr, loud.stderr)
    assert TokenStore(path).tokens.names == ("ci",)


def test_binding_beyond_loopback_warns():
    from kaihara_kf.service import ServiceConfig
    from kaihara_kf.service.server import exposure_warnings

    assert exposure_warnings("127.0.0.1", 8000, ServiceConfig()) == []
    assert exposure_warnings("::1", 8000, ServiceConfig()) == []
    bare = exposure_warnings("0.0.0.0", 8000, ServiceConfig())
    assert len(bare) == 1 and "no tokens file" in bare[0] and "0.0.0.0:8000" in bare[0]
    clear = exposure_warnings("192.0.2.4", 8000, ServiceConfig(tokens_file="t"))
    assert len(clear) == 1 and "without TLS" in clear[0]
    assert exposure_warnings("192.0.2.4", 8000, ServiceConfig(tokens_file="t", certfile="c")) == []


def test_the_readme_recipe_makes_a_tokens_file_that_works(tmp_path):
    """The README's shell lines, run as written: both the plain and the hashed entry match."""
    from pathlib import Path

    from kaihara_kf.service.auth import TokenStore

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    block = readme.split("**Tokens.**", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    recipe = [line for line in block.splitlines() if not line.startswith(("kaihara-kf ", "curl "))]
    script = "\n".join(["set -eu", f"PATH={os.path.dirname(PY)}:$PATH", *recipe, 'echo "$CI_TOKEN $ARCHIVE_TOKEN"'])
    out = subprocess.run(["bash", "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=60, check=True)
    ci, archive = out.stdout.split()
    store = TokenStore(tmp_path / "tokens")
    assert store.match_api(ci) == "ci" and store.match_api(archive) == "archive"
    assert "sha256:" in (tmp_path / "tokens").read_text() and archive not in (tmp_path / "tokens").read_text()
    assert oct(os.stat(tmp_path / "tokens").st_mode & 0o777) == "0o600"
