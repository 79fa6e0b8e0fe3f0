"""Test helpers for the service: a real uvicorn server in its own process on loopback.

The test binds the socket first (port 0, so no race for a free port) and hands it over
by file descriptor. Servers are built with ``test_hooks=True`` so that a request may
crash or stall its worker; the CLI never builds such an app.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import httpx

PY = sys.executable

LAUNCH = """
import json, socket, sys
from kaihara_kf.service import serve
sock = socket.socket(fileno=int(sys.argv[1]))
opts = json.loads(sys.argv[2])
serve(sock=sock, log_level=opts.pop("log_level", "warning"), test_hooks=True, **opts)
"""


class Server:
    def __init__(self, proc, port, tmpdir, log_path=None, scheme="http", verify=True):
        self.proc, self.port, self.tmpdir, self.log_path = proc, port, tmpdir, log_path
        self.url = f"{scheme}://127.0.0.1:{port}"
        self.verify = verify  # an ssl.SSLContext trusting the test's CA, for HTTPS servers

    def client(self, **kw) -> httpx.Client:
        kw.setdefault("verify", self.verify)
        return httpx.Client(base_url=self.url, timeout=kw.pop("timeout", 120), **kw)

    def health(self) -> dict:
        with self.client(timeout=30) as c:
            r = c.get("/healthz")
        assert r.status_code == 200, r.text
        return r.json()

    def log(self) -> str:
        return open(self.log_path, encoding="utf-8", errors="replace").read() if self.log_path else ""

    def wait_for_log(self, text: str, limit_s: float = 20) -> None:
        """Until ``text`` is in the server's log (a state, not a guessed sleep)."""
        end = time.monotonic() + limit_s
        while time.monotonic() < end:
            if text in self.log():
                return
            time.sleep(0.05)
        raise AssertionError(f"'{text}' not in the server log: {self.log()[-1000:]}")

    def log_line(self, text: str) -> str:
        return next(line for line in self.log().splitlines() if text in line)


def wait_ready(url: str, proc, workers: int, timeout: float = 90, verify=True) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            tail = proc.stderr.read().decode(errors="replace")[-2000:] if proc.stderr else ""
            raise RuntimeError(f"server exited with {proc.returncode}: {tail}")
        try:
            r = httpx.get(f"{url}/healthz", timeout=2, verify=verify)
            if r.status_code == 200 and r.json()["workers"]["alive"] == workers:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError("server did not become ready")


def stop(proc, sig=signal.SIGINT, timeout: float = 30) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def start_server(tmpdir, *, preexec_fn=None, new_session: bool = False, verify=None, **options) -> Server:
    """Start ``serve(**options)`` on a fresh loopback port; its stderr goes to ``tmpdir/server.log``.

    With ``certfile`` in the options the server speaks HTTPS; ``verify`` (an SSLContext
    trusting its CA) is what clients check it with.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    sock.listen(2048)
    port = sock.getsockname()[1]
    tmp = os.path.join(str(tmpdir), "tmp")
    os.makedirs(tmp, exist_ok=True)
    env = dict(os.environ, TMPDIR=tmp)  # anything the server writes to temp lands here
    log_path = os.path.join(str(tmpdir), "server.log")
    with open(log_path, "wb") as log:
        proc = subprocess.Popen([PY, "-c", LAUNCH, str(sock.fileno()), json.dumps(options)],
                                pass_fds=[sock.fileno()], env=env, stdout=subprocess.DEVNULL, stderr=log,
                                preexec_fn=preexec_fn, start_new_session=new_session)
    sock.close()
    scheme = "https" if options.get("certfile") else "http"
    server = Server(proc, port, tmp, log_path, scheme, verify if verify is not None else True)
    try:
        wait_ready(server.url, proc, options.get("workers", 1), verify=server.verify)
    except Exception:
        stop(proc)
        raise RuntimeError(f"server did not start: {server.log()[-2000:]}") from None
    return server


def files(upload: dict) -> dict:
    return {k: (name, data, "application/octet-stream") for k, (name, data) in upload.items()}
