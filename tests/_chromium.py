"""Small DevTools-protocol clients for headless Chromium (tests and benchmarks only).

:class:`Chromium` starts ``/usr/bin/chromium --headless`` with a private profile and
``--remote-debugging-port=0``, reads the port it chose from ``DevToolsActivePort``,
and talks to one page over a websocket (``websocket-client``); the service's tests
use it against a real server, with the network cut to loopback (``offline=True``).

:class:`Browser` needs no websocket package: ``--remote-debugging-pipe``, the
protocol on file descriptors 3 and 4; the gallery's tests open its pages from disk
with it, click, type, hover, press keys and take screenshots as numpy arrays.

Every wait is bounded.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"

BASE_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
    "--disable-default-apps", "--mute-audio", "--hide-scrollbars", "--window-size=1280,1600",
]
#: Nothing but loopback: names resolve to nothing, and any proxied request goes to a dead port.
OFFLINE_FLAGS = [
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
    "--proxy-server=http://127.0.0.1:9", "--proxy-bypass-list=127.0.0.1",
]


class Chromium:
    def __init__(self, *, offline: bool = False, timeout: float = 60.0):
        import websocket

        self.profile = tempfile.mkdtemp(prefix="kaihara-kf-chromium-")
        flags = BASE_FLAGS + (OFFLINE_FLAGS if offline else []) + [
            f"--user-data-dir={self.profile}", "--remote-debugging-port=0", "about:blank"]
        self.proc = subprocess.Popen([CHROMIUM, *flags], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = os.path.join(self.profile, "DevToolsActivePort")
        end = time.monotonic() + timeout
        while not (os.path.exists(port_file) and open(port_file).read().count("\n") >= 1):
            if time.monotonic() > end or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("chromium did not open its DevTools port")
            time.sleep(0.1)
        port = int(open(port_file).read().split("\n")[0])
        pages = []
        while not pages:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t["type"] == "page"]
            if time.monotonic() > end:
                self.close()
                raise RuntimeError("chromium has no page target")
            time.sleep(0.1) if not pages else None
        self.ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=timeout,
                                              suppress_origin=True)
        self._ids = itertools.count(1)
        self.events: list[dict] = []
        self.timeout = timeout
        self.send("Page.enable")
        self.send("Network.enable")
        self.send("Runtime.enable")

    def send(self, method: str, **params):
        msg_id = next(self._ids)
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == msg_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)
        raise TimeoutError(method)

    def evaluate(self, expression: str):
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:80]}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def navigate(self, url: str) -> None:
        self.send("Page.navigate", url=url)

    def wait_for(self, expression: str, timeout: float = 60.0):
        """Poll a JS expression until it is truthy; its value, or TimeoutError."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                value = self.evaluate(expression)
            except RuntimeError:
                value = None  # the page is between documents
            if value:
                return value
            time.sleep(0.2)
        raise TimeoutError(f"never true: {expression}")

    def set_files(self, selector: str, paths: list[str]) -> None:
        root = self.send("DOM.getDocument", depth=0)["root"]["nodeId"]
        node = self.send("DOM.querySelector", nodeId=root, selector=selector)["nodeId"]
        if not node:
            raise RuntimeError(f"no element {selector}")
        self.send("DOM.setFileInputFiles", nodeId=node, files=[str(p) for p in paths])

    def screenshot(self, path) -> bytes:
        data = base64.b64decode(self.send("Page.captureScreenshot", format="png", captureBeyondViewport=True)["data"])
        with open(path, "wb") as fh:
            fh.write(data)
        return data

    def requested_urls(self) -> list[str]:
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]

    def failed_requests(self) -> list[dict]:
        return [e["params"] for e in self.events if e.get("method") == "Network.loadingFailed"]

    def close(self) -> None:
        try:
            self.ws.close()
        except Exception:
            pass
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- over a pipe -----------------------------------------------------------------------

def png_rgb(data: bytes):
    """A PNG's pixels as an ``(H, W, 3) uint8`` array."""
    import numpy as np
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"))


def chromium_or_skip() -> str:
    """The Chromium executable; without one the test is skipped (failed in CI, where it must be)."""
    import pytest

    for name in ("/usr/lib/chromium/chromium", "chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name) or (name if os.path.isfile(name) else None)
        if path:
            return path
    if os.environ.get("CI") == "true":
        pytest.fail("headless Chromium is required in CI (apt-get install chromium)")
    pytest.skip("chromium not installed (Debian: apt-get install chromium)")


class Browser:
    """Chromium with ``--remote-debugging-pipe``: commands on its fd 3, replies on fd 4, NUL-separated.

    One page at ``width`` x ``height`` CSS pixels (device scale 1), so screenshot pixels are CSS pixels.
    """

    def __init__(self, exe: str, profile: Path, width: int = 1300, height: int = 900):
        r_child, self._w = os.pipe()
        self._r, w_child = os.pipe()

        def fds():  # in the child, before exec
            a, b = os.dup(r_child), os.dup(w_child)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
             "--mute-audio", f"--user-data-dir={profile}", f"--window-size={width},{height}",
             "--remote-debugging-pipe", "about:blank"],
            preexec_fn=fds, close_fds=False, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        os.close(r_child)
        os.close(w_child)
        self._buf, self._id, self.events = b"", 0, []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.send("Page.enable")
        self.send("Runtime.enable")
        self.send("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                  mobile=False)

    def call(self, method, session=None, timeout=60, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        want, deadline = self._id, time.monotonic() + timeout
        while True:
            for m in self._read(deadline):
                if m.get("id") == want:
                    if "error" in m:
                        raise RuntimeError(f"{method}: {m['error']}")
                    return m.get("result", {})
                self.events.append(m)

    def send(self, method, **params):
        return self.call(method, session=self.session, **params)

    def _read(self, deadline):
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._r], [], [], left)[0]:
                raise TimeoutError("no reply from Chromium")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the pipe")
            self._buf += chunk
        out = []
        while b"\0" in self._buf:
            raw, self._buf = self._buf.split(b"\0", 1)
            out.append(json.loads(raw))
        return out

    def wait_event(self, method, timeout=60):
        deadline = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.events):
                if m.get("method") == method:
                    return self.events.pop(i)
            self.events.extend(self._read(deadline))

    def goto(self, url: str) -> None:
        if "#" in url and self.js("location.href.split('#')[0]") == url.split("#")[0]:
            self.goto("about:blank")  # a fragment change alone is no new load
        self.events.clear()
        self.send("Page.navigate", url=url)
        self.wait_event("Page.loadEventFired")

    def js(self, expression: str):
        res = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"JS error: {res['exceptionDetails']}")
        return res["result"].get("value")

    def until(self, expression: str, timeout: float = 20.0):
        """Poll a JS expression until it is truthy (the page's own events, not a fixed sleep)."""
        return self.js(f"""new Promise((ok, fail) => {{ const t0 = Date.now(); (function poll() {{
            let v; try {{ v = ({expression}); }} catch (e) {{ v = null; }}
            if (v) ok(v); else if (Date.now() - t0 > {int(timeout * 1000)}) fail(new Error('timeout: ' + {json.dumps(expression)}));
            else setTimeout(poll, 25); }})(); }})""")

    def images_loaded(self):
        return self.js("Promise.all(Array.from(document.images).filter(i => i.loading !== 'lazy' || "
                       "i.getBoundingClientRect().top < innerHeight).map(i => i.complete ? i.decode().catch(() => 0)"
                       " : new Promise(r => { i.onload = i.onerror = r; }))).then(() => true)")

    def screenshot(self, path: Path):
        data = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        path.write_bytes(data)
        return png_rgb(data)

    def click(self, selector: str) -> None:
        box = self.js(f"(() => {{ const r = document.querySelector({json.dumps(selector)}).getBoundingClientRect();"
                      f" return [r.left + r.width / 2, r.top + r.height / 2]; }})()")
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", type=kind, x=box[0], y=box[1], button="left",
                      clickCount=0 if kind == "mouseMoved" else 1)

    def hover(self, x: float, y: float) -> None:
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)

    def key(self, key: str, code: str | None = None, vk: int = 0) -> None:
        base = {"key": key, "code": code or (f"Key{key.upper()}" if len(key) == 1 else key),
                "windowsVirtualKeyCode": vk or (ord(key.upper()) if len(key) == 1 else 0)}
        down = dict(base, text=key) if len(key) == 1 else base
        self.send("Input.dispatchKeyEvent", type="keyDown", **down)
        self.send("Input.dispatchKeyEvent", type="keyUp", **base)

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=10)
        except Exception:  # already gone: nothing to close
            pass
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._w)
        os.close(self._r)


#: Virtual key codes for :meth:`Browser.key`.
KEYS = {"ArrowRight": 39, "ArrowLeft": 37, "Escape": 27}
