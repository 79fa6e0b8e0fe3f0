"""A local S3-compatible server for the tests: moto's server mode on 127.0.0.1, as a subprocess.

``moto_server`` comes with the test extra (``moto[server]``). The server runs in a
folder of its own, on a free loopback port, in its own process group; it is stopped
by its pid (SIGTERM, then SIGKILL) and waited for. Nothing leaves this machine.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

#: Credentials moto accepts (it checks none); tests that look for secrets use their own.
TEST_ENV = {"AWS_ACCESS_KEY_ID": "kaihara-test-key", "AWS_SECRET_ACCESS_KEY": "kaihara-test-secret",
            "AWS_DEFAULT_REGION": "us-east-1"}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def moto_server(folder: Path, timeout: float = 60.0):
    """Yield the endpoint URL (``http://127.0.0.1:PORT``) of a fresh moto server."""
    exe = Path(sys.executable).with_name("moto_server")
    if not exe.exists():
        if os.environ.get("CI") == "true":
            pytest.fail("moto_server is missing: the test extra installs moto[server]")
        pytest.skip("moto_server is not installed (pip install 'kaihara_kf[test]')")
    folder.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    log = open(folder / "moto.log", "w")
    proc = subprocess.Popen([str(exe), "-H", "127.0.0.1", "-p", str(port)], cwd=folder, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True,
                            env={**os.environ, **TEST_ENV})
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"moto_server did not start: {(folder / 'moto.log').read_text()[-500:]}")
                time.sleep(0.1)
        yield f"http://127.0.0.1:{port}"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        log.close()


def s3_env(endpoint: str, **more) -> dict:
    """The environment a client (and its local workers) needs for the moto endpoint."""
    return {**TEST_ENV, "AWS_ENDPOINT_URL": endpoint, **more}


def filesystem(endpoint: str):
    """An s3fs filesystem on the moto endpoint, for the tests' own uploads and checks."""
    import fsspec

    return fsspec.filesystem("s3", endpoint_url=endpoint, key=TEST_ENV["AWS_ACCESS_KEY_ID"],
                             secret=TEST_ENV["AWS_SECRET_ACCESS_KEY"], skip_instance_cache=True)
