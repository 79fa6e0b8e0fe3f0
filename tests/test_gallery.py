"""The gallery: card images, animated previews, the index and the clip pages.

A real archive (``python -m kaihara_kf archive SRC OUT --workers 1 --scene
thumbnail``) over a few short CMU clips — one in a folder, one named with
``< > & ' " # ?`` — and a broken file; the card and preview of each clip are made
with :func:`kaihara_kf.render.preview.clip_extras` (real OSMesa) and written beside the
sheets as the archive will, then :func:`kaihara_kf.archive.gallery.write_gallery` runs on
the manifest. Headless Chromium, driven over the DevTools protocol on a pipe
(``--remote-debugging-pipe``: no websocket package), opens the pages from disk;
the tests click, type, hover and press keys, take screenshots and look at their
pixels.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import select
import shutil
import subprocess
import time
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from conftest import run_cli, run_python
from kaihara_kf.archive import gallery
from kaihara_kf.render.preview import EXTRA_OUTPUTS, clip_extras, preview_frames

REPO = Path(__file__).resolve().parent.parent
WEIRD = "weird <i>&'\"#?"  # a clip name that must survive HTML, JSON, URLs and the file system
LEFT, RIGHT = (0x2B, 0x6C, 0xC4), (0xE4, 0x6B, 0x28)  # the default scene's limb colours


# --- pixels ------------------------------------------------------------------------------

def _limb_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the blue (left) or orange (right) limbs, whatever the shading."""
    a = rgb.astype(np.int32)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    blue = (b - r > 60) & (b - g > 25)
    orange = (r - b > 80) & (r - g > 30)
    return blue | orange


def _figure_mask(rgb: np.ndarray) -> np.ndarray:
    """Limbs, plus the grey spine and head (darker than the floor shadow, neutral)."""
    a = rgb.astype(np.int32)
    spread = a.max(axis=-1) - a.min(axis=-1)
    grey = (spread < 18) & (a.max(axis=-1) < 170)
    return _limb_mask(rgb) | grey


def _figure_height(rgb: np.ndarray) -> int:
    rows = np.nonzero(_figure_mask(rgb).any(axis=1))[0]
    return int(rows.max() - rows.min() + 1) if len(rows) else 0


def _runs(flags) -> list[tuple[int, int]]:
    out, start = [], None
    for i, f in enumerate(list(flags) + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            out.append((start, i))
            start = None
    return out


def _card_figure_heights(rgb: np.ndarray) -> list[int]:
    """Height in pixels of the figure in each tile of a card image (tiles: the white boxes), row by row."""
    white = (rgb == 255).all(axis=-1)
    heights = []
    y = 0
    while y < len(rgb):
        tops = [r for r in _runs(white[y]) if r[1] - r[0] >= 40]  # a row of tiles starts here
        if not tops:
            y += 1
            continue
        bottom = y + 1
        for x0, x1 in tops:
            y0, y1 = next(r for r in _runs(white[:, x0 + 1]) if r[0] <= y < r[1])  # the tile's left edge
            heights.append(_figure_height(rgb[y0:y1, x0:x1]))
            bottom = max(bottom, y1)
        y = bottom
    return heights


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB"))


# --- a minimal DevTools client over a pipe ------------------------------------------------

def _chromium() -> str:
    for name in ("/usr/lib/chromium/chromium", "chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name) or (name if os.path.isfile(name) else None)
        if path:
            return path
    if os.environ.get("CI") == "true":
        pytest.fail("headless Chromium is required in CI (apt-get install chromium)")
    pytest.skip("chromium not installed (Debian: apt-get install chromium)")


class Browser:
    """Chromium with ``--remote-debugging-pipe``: commands on its fd 3, replies on fd 4, NUL-separated."""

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

    def screenshot(self, path: Path) -> np.ndarray:
        data = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        path.write_bytes(data)
        return _png(data)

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


KEYS = {"ArrowRight": 39, "ArrowLeft": 37, "Escape": 27}


# --- the archive under test ---------------------------------------------------------------

def _tree(src: Path, cmu: Path, bvh: Path) -> None:
    (src / "walks").mkdir(parents=True)
    (src / "jumps").mkdir(parents=True)
    shutil.copyfile(cmu / "02.asf", src / "walks" / "02.asf")
    shutil.copyfile(cmu / "02_03.amc", src / "walks" / "02_03.amc")
    shutil.copyfile(cmu / "13.asf", src / "jumps" / "13.asf")
    shutil.copyfile(cmu / "13_39.amc", src / "jumps" / "13_39.amc")
    shutil.copyfile(cmu / "09.asf", src / "09.asf")
    shutil.copyfile(cmu / "09_06.amc", src / "09_06.amc")
    shutil.copyfile(bvh / "16_15.bvh", src / f"{WEIRD}.bvh")
    (src / "broken <&>.bvh").write_text("not a bvh at all\n")


@pytest.fixture(scope="module")
def site(tmp_path_factory, cmu_dir, cmu_bvh_dir):
    root = tmp_path_factory.mktemp("gallery")
    src, out = root / "src", root / "out"
    _tree(src, cmu_dir, cmu_bvh_dir)
    run = run_cli("archive", src, out, "--workers", "1", "--scene", "thumbnail", timeout=600)
    assert run.returncode == 3, run.stderr  # the broken clip
    records = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    from kaihara_kf.pipeline import analyze_file
    from kaihara_kf.render.backend import get_renderer

    renderer = get_renderer()
    extras = {}
    # What the archive task will do: clip_extras next to the sheet, listed in outputs.
    for rec in records:
        if rec["status"] != "ok":
            continue
        analysis = analyze_file(src / rec["source"], src / rec["skeleton"] if rec["skeleton"] else None)
        stem = rec["outputs"]["sheet"][: -len(".png")]
        got = clip_extras(analysis, renderer=renderer, scene="thumbnail")
        files = got.files
        extras[rec["source"]] = (analysis, files, got.card_frames)
        for name, data in files.items():
            (out / f"{stem}.{name}").write_bytes(data)
            rec["outputs"][EXTRA_OUTPUTS[name]] = f"{stem}.{name}"
    index = gallery.write_gallery(out, records, title="test archive", scene="thumbnail", version="0.test")
    return {"src": src, "out": out, "records": records, "index": index, "extras": extras, "root": root}


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    b = Browser(_chromium(), tmp_path_factory.mktemp("chromium-profile"))
    yield b
    b.close()


def _ok(site):
    return [r for r in site["records"] if r["status"] == "ok"]


def _names_in_dom(b) -> list[str]:
    return b.js("Array.from(document.querySelectorAll('#grid .card')).map(c => c.dataset.source)")


def _file_of(url: str) -> Path:
    return Path(unquote(urlparse(url).path))


def _open_index(b, site, fragment=""):
    b.send("Emulation.setEmulatedMedia", features=[{"name": "prefers-reduced-motion", "value": "no-preference"}])
    b.goto(site["index"].as_uri() + fragment)
    b.until("document.body.dataset.ready === '1'")
    b.images_loaded()


# --- card and preview assets (no browser) -------------------------------------------------

def test_card_shows_the_six_most_important_keyframes_large(site):
    from kaihara_kf.render.scenes import load_scene

    card = load_scene("card")
    for source, (analysis, files, card_frames) in site["extras"].items():
        sel = analysis.selection
        assert list(card_frames) == sorted(int(k) for k in sel.pick_order[:6])
        rgb = _png(files["card.png"])
        # The card layout of scenes/card.toml: rows of three 120 x 168 tiles under one header line.
        assert rgb.shape[1] == 3 * card.tile.width + 4 * card.sheet.padding and rgb.shape[0] < 2.6 * 175
        heights = _card_figure_heights(rgb)
        assert len(heights) == min(6, len(sel.keyframes)), (source, heights)
        assert max(heights) >= card.tile.min_figure_height, (source, heights)
        assert _limb_mask(rgb).sum() > 2000
    # The archive itself records the card's frames in each clip's sidecar.
    for rec in _ok(site):
        side = json.loads((site["out"] / rec["outputs"]["json"]).read_text())
        analysis, _, card_frames = site["extras"][rec["source"]]
        assert side["card"] == {"frames": list(card_frames)}


def test_preview_is_a_short_loop_with_the_same_colours(site):
    from PIL import Image

    for source, (analysis, files, _) in site["extras"].items():
        with Image.open(io.BytesIO(files["preview.webp"])) as im:
            assert im.format == "WEBP" and im.is_animated
            n = im.n_frames
            durations, frames = [], []
            for i in range(n):
                im.seek(i)
                im.load()  # Pillow sets the frame's duration when it decodes it
                durations.append(im.info["duration"])
                frames.append(np.asarray(im.convert("RGB")))
            assert im.info.get("loop") == 0
        clip = analysis.clip
        assert n == len(preview_frames(clip.n_frames, clip.fps))
        assert 2 <= n <= 40 and sum(durations) <= 4000
        assert frames[0].shape == (168, 224, 3)
        # It moves: the middle frame differs from the first.
        assert np.abs(frames[0].astype(int) - frames[n // 2].astype(int)).sum() > 10000
        mid = frames[n // 2].astype(int)
        for col in (LEFT, RIGHT):  # both limb colours appear (lossy WebP: within a tolerance)
            close = (np.abs(mid - np.array(col)).sum(axis=-1) < 90).sum()
            assert close > 30, (source, col, close)
        assert _figure_height(frames[n // 2]) >= 60


# --- pure page functions --------------------------------------------------------------------

def test_index_escapes_everything_and_links_are_relative(site):
    text = site["index"].read_text(encoding="utf-8")
    assert "<i>" not in text and WEIRD not in text
    data = re.search(r'<script id="clips" type="application/json">(.*?)</script>', text, re.S).group(1)
    assert "<" not in data and ">" not in data and "&" not in data.replace("\\u0026", "")
    entries = json.loads(data)
    weird = next(e for e in entries if e["n"] == WEIRD)
    assert "#" not in weird["p"] and "?" not in weird["p"]
    assert (site["out"] / unquote(weird["p"])).is_file()
    for e in entries:
        for key in ("p", "i", "sh", "j", "v"):
            if e.get(key):
                assert not re.match(r"^[a-z]+:", e[key]) and (site["out"] / unquote(e[key])).is_file(), e
    assert "http://" not in text and "https://" not in text


def test_clip_page_escapes_and_every_link_resolves(site):
    rec = next(r for r in _ok(site) if r["clip"] == WEIRD)
    page = site["out"] / gallery.clip_page_path(rec)
    text = page.read_text(encoding="utf-8")
    assert "<i>" not in text and "&lt;i&gt;" in text
    for href in re.findall(r'(?:href|src|srcset)="([^"]+)"', text):
        assert not re.match(r"^[a-z]+:", href)
        assert (page.parent / unquote(href)).resolve().is_file(), href
    assert "http://" not in text and "https://" not in text


def test_unchanged_pages_are_not_rewritten(site, tmp_path):
    out = site["out"]
    pages = [out / gallery.clip_page_path(r) for r in _ok(site)]
    before = [p.stat().st_mtime_ns for p in pages]
    gallery.write_gallery(out, site["records"], title="test archive", scene="thumbnail", version="0.test")
    assert [p.stat().st_mtime_ns for p in pages] == before


def test_old_records_fall_back_and_odd_values_do_not_break_the_page():
    recs = [{"source": "a/x.amc", "status": "skipped", "clip": "x", "frames": "12", "duration_s": float("nan"),
             "keyframes": [1, 2], "outputs": {"sheet": "a/x.png", "json": "a/x.json", "thumb": "a/x.thumb.jpg"}},
            {"source": "y.bvh", "status": "failed", "error": "y.bvh:1: two\nlines", "outputs": {}},
            {"source": "z.bvh", "status": "ok", "outputs": {}}]  # ok without files: listed as failed
    entries = {e["s"]: e for e in gallery.index_entries(recs)}
    assert entries["a/x.amc"]["i"] == "a/x.thumb.jpg" and entries["a/x.amc"]["v"] is None
    assert entries["a/x.amc"]["f"] == 12 and entries["a/x.amc"]["du"] is None and entries["a/x.amc"]["d"] == "a"
    assert entries["y.bvh"]["e"] == "y.bvh:1: two lines" and entries["z.bvh"]["st"] == "failed"
    text = gallery.render_index(recs)
    assert "NaN" not in text
    page = gallery.render_clip_page(recs[0], None, page="a/x.html", sidecar_error="a/x.json: cannot read")
    assert 'href="../index.html"' in page and 'src="x.png"' in page and "a/x.json: cannot read" in page


def test_modules_import_without_pillow():
    code = ("import sys, kaihara_kf.archive.gallery, kaihara_kf.render.preview, kaihara_kf.render.thumbnails; "
            "print(sorted(m for m in ('PIL', 'pyrender', 'OpenGL', 'trimesh', 'dask') if m in sys.modules))")
    run = run_python(code, timeout=60)
    assert run.returncode == 0 and run.stdout.strip() == "[]", run.stderr


def test_pages_are_rebuilt_only_where_they_change(tmp_path):
    recs = _synthetic(20)  # 20 ok clips, no sidecars on disk: pages say so
    gallery.write_gallery(tmp_path, recs)
    pages = {r["source"]: tmp_path / gallery.clip_page_path(r) for r in recs}

    def stamps():
        return {s: p.stat().st_mtime_ns for s, p in pages.items()}

    before = stamps()
    assert "cannot read" in pages[recs[0]["source"]].read_text()
    gone = recs.pop(10)  # its neighbours now link to each other
    recs[3] = dict(recs[3], hash="changed")
    gallery.write_gallery(tmp_path, recs)
    after = stamps()
    changed = {s for s in before if after[s] != before[s]}
    assert changed == {recs[3]["source"], recs[9]["source"], recs[10]["source"]}, changed
    text = pages[recs[9]["source"]].read_text()
    assert gallery.clip_page_path(recs[10]).rsplit("/", 1)[-1] in text
    assert gallery.clip_page_path(gone).rsplit("/", 1)[-1] not in text


def _synthetic(n: int) -> list[dict]:
    recs = []
    for i in range(n):
        folder = f"subject{i % 7:02d}"
        stem = f"{folder}/clip-{i:05d}"
        if i % 50 == 49:
            recs.append({"source": f"{stem}.amc", "status": "failed", "error": f"clip-{i:05d}.amc:3: bad value <x>",
                         "outputs": {}, "keyframes": [], "warnings": []})
            continue
        recs.append({"source": f"{stem}.amc", "status": "ok", "clip": f"clip-{i:05d}", "frames": 100 + (i * 37) % 900,
                     "fps": 120.0, "duration_s": (100 + (i * 37) % 900) / 120.0, "keyframes": list(range(i % 13 + 1)),
                     "warnings": [], "outputs": {"sheet": f"{stem}.png", "json": f"{stem}.json",
                                                 "card": f"{stem}.card.png", "preview": f"{stem}.preview.webp"}})
    return recs


# --- in the browser ---------------------------------------------------------------------------

def test_index_cards_show_figures_a_person_can_read(site, browser, tmp_path):
    _open_index(browser, site)
    card_js = """Array.from(document.querySelectorAll('#grid .card')).map(c => {
        const img = c.querySelector('img.card-img'); const r = (img || c).getBoundingClientRect();
        return {source: c.dataset.source, failed: c.classList.contains('failed'), text: c.textContent,
                box: [r.left, r.top, r.right, r.bottom], loaded: img ? img.naturalWidth : null,
                shown: img ? r.width : null}; })"""
    cards = browser.js(card_js)
    assert len(cards) == len(site["records"])
    bad = [c for c in cards if c["failed"]]
    assert len(bad) == 1 and "not a BVH file" in bad[0]["text"] and bad[0]["source"] == "broken <&>.bvh"
    for i, c in enumerate(cards):
        if c["failed"]:
            continue
        # A card is taller than a third of the window: look at each where it is scrolled into view.
        browser.js(f"document.querySelectorAll('#grid .card')[{i}].scrollIntoView({{block: 'start'}})")
        c = browser.js(card_js)[i]
        shot = browser.screenshot(site["root"] / f"index-{i}.png")
        assert c["loaded"] and c["shown"] == c["loaded"], c  # shown at its own size: figures stay >= 100 px
        x0, y0, x1, y1 = (max(int(round(v)), 0) for v in c["box"])
        crop = shot[y0:y1, x0:x1]
        heights = _card_figure_heights(crop)
        assert heights and max(heights) >= 100, (c["source"], heights)
        assert _limb_mask(crop).sum() > 2000
    # The odd name is shown as written.
    assert any(WEIRD in c["text"] for c in cards)
    assert browser.js("document.getElementById('n-failed').textContent") == "1"


def test_sort_buttons_reorder_the_cards(site, browser):
    _open_index(browser, site)
    ok = _ok(site)
    by_name = sorted(site["records"], key=lambda r: ((r.get("clip") or Path(r["source"]).stem).casefold(), r["source"]))
    assert _names_in_dom(browser) == [r["source"] for r in by_name]
    browser.click('.sort button[data-sort="frames"]')
    browser.until("document.querySelector('.sort button[data-sort=frames]').getAttribute('aria-pressed') === 'true'")
    want = [r["source"] for r in sorted(ok, key=lambda r: r["frames"])] + ["broken <&>.bvh"]
    assert _names_in_dom(browser) == want
    browser.click('.sort button[data-sort="frames"]')  # again: descending, failed still last
    browser.until("location.hash.indexOf('desc=1') >= 0")
    assert _names_in_dom(browser) == want[:-1][::-1] + want[-1:]
    browser.click('.sort button[data-sort="status"]')
    browser.until("location.hash.indexOf('sort=status') >= 0")
    assert _names_in_dom(browser)[0] == "broken <&>.bvh"
    browser.click('.sort button[data-sort="duration"]')
    browser.until("location.hash.indexOf('sort=duration') >= 0")
    assert _names_in_dom(browser)[:-1] == [r["source"] for r in sorted(ok, key=lambda r: r["duration_s"])]
    browser.screenshot(site["root"] / "index-by-duration.png")


def test_filter_by_text_and_folder(site, browser):
    _open_index(browser, site)
    browser.js("document.getElementById('q').focus()")
    browser.send("Input.insertText", text="13_3")
    browser.until("document.querySelectorAll('#grid .card').length === 1")
    assert _names_in_dom(browser) == ["jumps/13_39.amc"]
    browser.js("const q = document.getElementById('q'); q.value = ''; q.dispatchEvent(new Event('input'))")
    browser.js("const s = document.getElementById('folder'); s.value = 'walks'; s.dispatchEvent(new Event('change'))")
    browser.until("location.hash.indexOf('folder=walks') >= 0")
    assert _names_in_dom(browser) == ["walks/02_03.amc"]
    # The state is in the URL: reopening it restores the filter.
    _open_index(browser, site, "#folder=jumps")
    assert _names_in_dom(browser) == ["jumps/13_39.amc"]
    _open_index(browser, site, "#status=failed")
    assert _names_in_dom(browser) == ["broken <&>.bvh"]


def test_preview_plays_on_hover_and_focus_not_for_reduced_motion(site, browser):
    from PIL import Image

    _open_index(browser, site)
    box = browser.js("(() => { const r = document.querySelector('#grid .card img.card-img').getBoundingClientRect();"
                     " return [r.left + r.width / 2, r.top + r.height / 2]; })()")
    assert browser.js("document.querySelectorAll('img.pv').length") == 0  # nothing fetched before a hover
    browser.hover(*box)
    src = browser.until("(() => { const p = document.querySelector('#grid .card img.pv');"
                        " return p && p.complete && p.naturalWidth > 0 && p.src; })()")
    shot = browser.screenshot(site["root"] / "index-hover.png")
    r = browser.js("(() => { const r = document.querySelector('img.pv').getBoundingClientRect();"
                   " return [r.left, r.top, r.right, r.bottom]; })()")
    x0, y0, x1, y1 = (int(round(v)) for v in r)
    assert _limb_mask(shot[y0:y1, x0:x1]).sum() > 300  # the preview is what is on screen there
    with Image.open(_file_of(src)) as im:
        assert im.is_animated and 2 <= im.n_frames <= 40
    browser.hover(5, 5)
    browser.until("document.querySelectorAll('img.pv').length === 0")
    # Keyboard focus plays it too: j focuses the first card's link.
    browser.key("j")
    browser.until("document.activeElement.classList.contains('clip-link') && document.querySelector('img.pv')")
    browser.js("document.activeElement.blur()")
    browser.until("document.querySelectorAll('img.pv').length === 0")
    # Reduced motion: hovering shows no animation.
    browser.send("Emulation.setEmulatedMedia", features=[{"name": "prefers-reduced-motion", "value": "reduce"}])
    browser.goto(site["index"].as_uri())
    browser.until("document.body.dataset.ready === '1'")
    assert browser.js("matchMedia('(prefers-reduced-motion: reduce)').matches")
    browser.hover(5, 5)
    browser.hover(*box)
    browser.key("j")
    browser.until("document.activeElement.classList.contains('clip-link')")
    assert browser.js("document.querySelectorAll('img.pv').length") == 0
    browser.send("Emulation.setEmulatedMedia", features=[{"name": "prefers-reduced-motion", "value": "no-preference"}])


def test_clip_page_shows_sheet_table_json_and_keys_move_between_clips(site, browser):
    order = [r for r in gallery.gallery_order(site["records"]) if gallery._is_ok(r)]
    first = order[0]
    page = site["out"] / gallery.clip_page_path(first)
    browser.goto(page.as_uri())
    browser.images_loaded()
    shot = browser.screenshot(site["root"] / "clip-page.png")
    info = browser.js("""(() => { const s = document.querySelector('.sheet img');
        return {sheet: s.naturalWidth, rows: document.querySelectorAll('table.kf tbody tr').length,
                json: document.querySelector('pre.json').textContent, src: document.querySelector('.src code').textContent,
                h1: document.querySelector('h1').textContent,
                cells: Array.from(document.querySelectorAll('table.kf tbody tr')).map(tr =>
                    Array.from(tr.children).slice(0, 3).map(td => td.textContent))}; })()""")
    side = json.loads((site["out"] / first["outputs"]["json"]).read_text())
    from PIL import Image

    with Image.open(site["out"] / first["outputs"]["sheet"]) as im:
        assert info["sheet"] == im.width
    assert info["rows"] == len(side["keyframes"])
    assert info["cells"][0] == ["1", str(side["keyframes"][0]), f"{side['times_s'][0]:.3f}"]
    assert json.loads(info["json"]) == side
    assert info["src"] == first["source"] and info["h1"] == first["clip"]
    assert _limb_mask(shot).sum() > 2000  # preview and sheet figures on screen
    # → / j: the next clip; ← / k: back; u: the index.
    for key, want in (("ArrowRight", order[1]), ("ArrowLeft", order[0]), ("j", order[1]), ("k", order[0])):
        browser.events.clear()
        browser.key(key, vk=KEYS.get(key, 0))
        browser.wait_event("Page.loadEventFired")
        assert _file_of(browser.js("location.href")) == site["out"] / gallery.clip_page_path(want), key
    browser.events.clear()
    browser.key("u")
    browser.wait_event("Page.loadEventFired")
    assert _file_of(browser.js("location.href")) == site["index"]
    # The odd name's page opens and says its name as written.
    weird = next(r for r in order if r["clip"] == WEIRD)
    browser.goto((site["out"] / gallery.clip_page_path(weird)).as_uri())
    assert browser.js("document.querySelector('h1').textContent") == WEIRD
    assert browser.js("document.title").startswith(WEIRD)


def test_five_thousand_clips_one_page_in_the_dom(tmp_path, browser):
    recs = _synthetic(5000)
    index = tmp_path / "index.html"
    index.write_text(gallery.render_index(recs, title="big"), encoding="utf-8")
    browser.goto(index.as_uri())
    browser.until("document.body.dataset.ready === '1'")
    n = browser.js("document.querySelectorAll('#grid .card').length")
    assert n == gallery.PAGE_SIZE
    assert browser.js("document.querySelectorAll('img').length") == gallery.PAGE_SIZE
    assert browser.js("Array.from(document.images).every(i => i.loading === 'lazy')")
    assert browser.js("document.querySelectorAll('*').length") < 40 * gallery.PAGE_SIZE
    assert "of 5000 clips" in browser.js("document.getElementById('count').textContent")
    first = _names_in_dom(browser)
    browser.key("ArrowRight", vk=39)
    browser.until("location.hash.indexOf('page=2') >= 0")
    second = _names_in_dom(browser)
    assert len(second) == gallery.PAGE_SIZE and not set(first) & set(second)
    browser.click(".pager .next")
    browser.until("location.hash.indexOf('page=3') >= 0")
    browser.js("document.getElementById('q').focus()")
    browser.send("Input.insertText", text="clip-04321")
    browser.until("document.querySelectorAll('#grid .card').length === 1")
    assert _names_in_dom(browser) == ["subject02/clip-04321.amc"]
    browser.js("const s = document.getElementById('status'); s.value = 'failed'; s.dispatchEvent(new Event('change'));"
               "const q = document.getElementById('q'); q.value = ''; q.dispatchEvent(new Event('input'))")
    browser.until("document.getElementById('count').textContent.indexOf('of 100 clips') >= 0")
    browser.screenshot(tmp_path / "big.png")
