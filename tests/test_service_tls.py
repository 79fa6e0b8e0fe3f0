"""HTTPS (issue 29): a certificate made here by a throw-away CA (trustme), the round trip with a
token over it, what a client that does not trust the CA or speaks plain HTTP gets, the head
deadline over TLS, and a bad certificate or key at start (one line, exit 2)."""

import socket
import ssl
import subprocess
import sys
import time

import pytest

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")
trustme = pytest.importorskip("trustme")

from _service_util import files, start_server, stop

PY = sys.executable
TOKEN = "tls-test-token-0123456789abcdef"


@pytest.fixture(scope="module")
def ca():
    return trustme.CA()


@pytest.fixture(scope="module")
def pem(ca, tmp_path_factory):
    folder = tmp_path_factory.mktemp("pem")
    cert = ca.issue_cert("127.0.0.1", "localhost")
    cert.cert_chain_pems[0].write_to_path(str(folder / "cert.pem"))
    for extra in cert.cert_chain_pems[1:]:
        extra.write_to_path(str(folder / "cert.pem"), append=True)
    cert.private_key_pem.write_to_path(str(folder / "key.pem"))
    return folder


@pytest.fixture(scope="module")
def server(ca, pem, tmp_path_factory):
    folder = tmp_path_factory.mktemp("tls")
    tokens = folder / "tokens"
    tokens.write_text(f"ci: {TOKEN}\n")
    tokens.chmod(0o600)
    trust = ssl.create_default_context()
    ca.configure_trust(trust)
    srv = start_server(folder, workers=1, certfile=str(pem / "cert.pem"), keyfile=str(pem / "key.pem"),
                       tokens_file=str(tokens), header_timeout_s=1.0, verify=trust)
    yield srv
    stop(srv.proc)


def test_https_round_trip_with_a_token(server, walk_upload):
    assert server.url.startswith("https://127.0.0.1:")
    with server.client() as c:
        health = c.get("/healthz")
        refused = c.get("/v1/scenes")
        r = c.post("/v1/keyframes", files=files(walk_upload), params={"count": 5},
                   headers={"Authorization": f"Bearer {TOKEN}"})
        login = c.post("/login", data={"token": TOKEN}, headers={"Origin": server.url})
    assert health.status_code == 200 and health.http_version == "HTTP/1.1"
    assert refused.status_code == 401 and refused.json()["error"] == "unauthorized"
    assert r.status_code == 200 and len(r.json()["keyframes"]) == 5, r.text
    # Over HTTPS the session cookie is only ever sent back over HTTPS.
    assert login.status_code == 303 and "; Secure" in login.headers["set-cookie"]


def test_a_client_that_does_not_trust_the_ca_is_refused(server):
    with pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY_FAILED"):
        httpx.get(f"{server.url}/healthz", timeout=10)  # the system's CAs: not ours


def test_plain_http_to_the_tls_port_gets_no_answer(server):
    with pytest.raises(httpx.HTTPError):
        r = httpx.get(f"http://127.0.0.1:{server.port}/healthz", timeout=10)
        # Should anything come back, it must not be the service answering in clear text.
        raise AssertionError(f"plain HTTP answered {r.status_code}: {r.text[:200]}")


def _tls12_handshake(server, ca, ciphers: str) -> str:
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ca.configure_trust(ctx)
    ctx.maximum_version = ssl.TLSVersion.TLSv1_2
    ctx.set_ciphers(ciphers)
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as raw:
        with ctx.wrap_socket(raw, server_hostname="127.0.0.1") as tls:
            return tls.cipher()[0]


def test_tls12_only_forward_secret_aead_suites(server, ca):
    """uvicorn's default cipher string would also take CBC suites with SHA-1 MACs."""
    assert _tls12_handshake(server, ca, "ECDHE+AESGCM").startswith("ECDHE-")
    for weak in ("ECDHE-ECDSA-AES128-SHA:ECDHE-ECDSA-AES256-SHA", "ECDHE-ECDSA-AES128-SHA256"):
        with pytest.raises(ssl.SSLError):
            _tls12_handshake(server, ca, weak)


def test_head_deadline_holds_over_tls(server, ca):
    ctx = ssl.create_default_context()
    ca.configure_trust(ctx)
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as raw:
        with ctx.wrap_socket(raw, server_hostname="127.0.0.1") as tls:
            tls.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
            tls.settimeout(0.5)
            data, end = b"", time.monotonic() + 20
            while time.monotonic() < end:
                try:
                    chunk = tls.recv(65536)
                except socket.timeout:
                    continue
                except (ssl.SSLError, ConnectionResetError):
                    break
                if not chunk:
                    break
                data += chunk
    assert data.startswith(b"HTTP/1.1 408 ") and b'"header_timeout"' in data, data


def _serve(*args):
    return subprocess.run([PY, "-m", "kaihara_kf", "serve", "--port", "0", *args], capture_output=True, text=True,
                          timeout=60)


def test_bad_certificate_or_key_is_one_line_and_exit_2(pem, tmp_path):
    from cryptography.hazmat.primitives import serialization

    garbage = tmp_path / "garbage.pem"
    garbage.write_text("-----BEGIN CERTIFICATE-----\nnot base64\n-----END CERTIFICATE-----\n")
    key = serialization.load_pem_private_key((pem / "key.pem").read_bytes(), password=None)
    locked = tmp_path / "locked.pem"
    locked.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                         serialization.BestAvailableEncryption(b"secret")))
    cases = [
        ((["--certfile", str(tmp_path / "missing.pem")]), "No such file"),
        ((["--certfile", str(garbage)]), "TLS certificate/key"),
        ((["--certfile", str(pem / "cert.pem")]), "TLS certificate/key"),  # no key in it
        ((["--certfile", str(pem / "cert.pem"), "--keyfile", str(locked)]), "is encrypted"),
        ((["--keyfile", str(pem / "key.pem")]), "a key file goes with a certificate"),
    ]
    for args, expect in cases:
        r = _serve(*args)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and expect in r.stderr, (args, r.stderr)
        assert "Traceback" not in r.stderr
