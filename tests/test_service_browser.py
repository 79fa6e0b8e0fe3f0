"""The service in a real browser: headless Chromium driven over the DevTools protocol.

The upload page at / is used as a person would (choose files, submit the plain form);
/docs and /redoc render with the network blocked except loopback. Screenshots are
kept under the test's tmp folder (and in $KAIHARA_KF_SHOTS when set) to look at.
"""

import io
import os
import re
import shutil
from pathlib import Path

import pytest

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")
pytest.importorskip("websocket")
PIL = pytest.importorskip("PIL.Image")

from _chromium import CHROMIUM, Chromium
from _service_util import files, start_server, stop

if not os.access(CHROMIUM, os.X_OK):
    pytest.skip(f"no chromium at {CHROMIUM}", allow_module_level=True)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = start_server(tmp_path_factory.mktemp("browser"), workers=1)
    yield srv
    stop(srv.proc)


def _keep(path: Path) -> None:
    shots = os.environ.get("KAIHARA_KF_SHOTS")
    if shots:
        os.makedirs(shots, exist_ok=True)
        shutil.copy(path, Path(shots) / path.name)


def _figure_pixels(png: bytes, box: dict) -> float:
    """Fraction of pixels in ``box`` (CSS px = device px here) that differ from the sheet's background."""
    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    x, y, w, h = (int(round(box[k])) for k in ("x", "y", "width", "height"))
    crop = image.crop((x, y, x + w, y + h)).convert("L")
    hist = crop.histogram()
    background = max(range(256), key=hist.__getitem__)
    near = sum(hist[max(0, background - 24): background + 25])
    return 1 - near / (crop.width * crop.height)


_CLICK_SUBMIT = """(() => { const f = document.querySelector('form.upload'), b = f.querySelector('button');
    b.click();
    return {sending: f.classList.contains('sending'), disabled: b.disabled,
            busy: getComputedStyle(f.querySelector('.busy')).display}; })()"""


def test_upload_form_returns_sheet_and_table(server, cmu_dir, tmp_path):
    from kaihara_kf.pipeline import analyze, keyframes_report, load_clip

    want = keyframes_report(analyze(load_clip(cmu_dir / "02_01.amc", cmu_dir / "02.asf"), count=6))["keyframes"]
    with Chromium(offline=True) as browser:
        browser.navigate(server.url + "/")
        browser.wait_for("document.querySelector('form.upload') !== null")
        browser.set_files("input[name=motion]", [cmu_dir / "02_01.amc"])
        browser.set_files("input[name=skeleton]", [cmu_dir / "02.asf"])
        browser.evaluate("document.getElementById('count').value = '6'")
        browser.screenshot(tmp_path / "service-form.png")
        _keep(tmp_path / "service-form.png")
        # The inlined styles apply under the page's Content-Security-Policy.
        assert browser.evaluate("getComputedStyle(document.querySelector('.drop')).borderStyle") == "dashed"
        assert browser.evaluate("getComputedStyle(document.querySelector('.busy')).display") == "none"
        # A real click on the submit button: the browser builds the multipart body itself;
        # the inlined script shows the busy indicator while it is sent.
        busy = browser.evaluate(_CLICK_SUBMIT)
        browser.wait_for("document.querySelector('table#keyframes') !== null", timeout=120)
        browser.wait_for("(() => { const i = document.querySelector('img.sheet'); "
                         "return i && i.complete && i.naturalWidth > 0; })()")
        rows = browser.evaluate("[...document.querySelectorAll('table#keyframes tbody tr')]"
                                ".map(r => parseInt(r.children[1].textContent))")
        box = browser.evaluate("(() => { const r = document.querySelector('img.sheet').getBoundingClientRect(); "
                               "return {x: r.x + scrollX, y: r.y + scrollY, width: r.width, height: r.height}; })()")
        src = browser.evaluate("document.querySelector('img.sheet').src.slice(0, 22)")
        text = browser.evaluate("document.getElementById('json').textContent")
        png = browser.screenshot(tmp_path / "service-result.png")
        _keep(tmp_path / "service-result.png")
        outside = [u for u in browser.requested_urls() if not re.match(r"(data:|http://127\.0\.0\.1:\d+/)", u)]
    assert busy == {"sending": True, "disabled": True, "busy": "inline"}, busy
    assert rows == want
    assert src == "data:image/png;base64,"
    assert '"keyframes"' in text and '"frames": 343' in text
    assert box["width"] > 400 and box["height"] > 100, box
    # The figures are drawn: a good share of the sheet's pixels are not background.
    assert _figure_pixels(png, box) > 0.02, "the sheet in the page looks blank"
    assert outside == [], outside


def test_files_dropped_on_the_form_are_sent(server, cmu_dir, tmp_path):
    """Drag-and-drop: the .asf goes to the skeleton field, the motion to the motion field, and they upload."""
    import json

    asf, amc = (cmu_dir / "02.asf").read_text(), (cmu_dir / "02_01.amc").read_text()
    with Chromium(offline=True) as browser:
        browser.navigate(server.url + "/")
        browser.wait_for("document.querySelector('form.upload') !== null")
        over = browser.evaluate("""(() => { const z = document.querySelector('.drop');
            z.dispatchEvent(new DragEvent('dragover', {bubbles: true, cancelable: true, dataTransfer: new DataTransfer()}));
            return z.classList.contains('over'); })()""")
        placed = browser.evaluate(f"""(() => {{ const z = document.querySelector('.drop'), dt = new DataTransfer();
            dt.items.add(new File([{json.dumps(asf)}], '02.asf'));
            dt.items.add(new File([{json.dumps(amc)}], '02_01.amc'));
            z.dispatchEvent(new DragEvent('drop', {{bubbles: true, cancelable: true, dataTransfer: dt}}));
            const name = s => Array.from(document.querySelector(s).files).map(f => f.name);
            return {{motion: name('#motion'), skeleton: name('#skeleton'), over: z.classList.contains('over')}};
            }})()""")
        browser.evaluate("document.getElementById('count').value = '4'")
        browser.screenshot(tmp_path / "service-dropped.png")
        busy = browser.evaluate(_CLICK_SUBMIT)
        browser.wait_for("document.querySelector('table#keyframes') !== null", timeout=120)
        title = browser.evaluate("document.querySelector('h1').textContent")
        rows = browser.evaluate("document.querySelectorAll('table#keyframes tbody tr').length")
    assert over is True
    assert placed == {"motion": ["02_01.amc"], "skeleton": ["02.asf"], "over": False}, placed
    assert busy["sending"] and busy["busy"] == "inline"
    assert title == "kaihara-kf: 02_01.amc" and rows == 4


def test_upload_form_error_is_one_line_on_the_page(server, cmu_dir, tmp_path):
    with Chromium(offline=True) as browser:
        browser.navigate(server.url + "/")
        browser.wait_for("document.querySelector('form.upload') !== null")
        browser.set_files("input[name=motion]", [cmu_dir / "02_01.amc"])  # no skeleton
        browser.evaluate("document.querySelector('form.upload button').click()")
        message = browser.wait_for("(() => { const e = document.querySelector('.error'); "
                                   "return e && e.textContent; })()")
        browser.screenshot(tmp_path / "service-error.png")
        _keep(tmp_path / "service-error.png")
    assert "needs its skeleton" in message and "\n" not in message.strip()


@pytest.mark.parametrize("page, ready", [
    ("/docs", "document.querySelectorAll('.opblock').length"),
    ("/redoc", "document.querySelectorAll('[data-section-id^=\"operation\"], [id^=\"operation\"]').length"),
])
def test_docs_render_offline(server, tmp_path, page, ready):
    with Chromium(offline=True) as browser:
        browser.navigate(server.url + page)
        count = browser.wait_for(ready, timeout=60)
        titles = browser.evaluate("document.body.innerText")
        shot = tmp_path / f"service-{page.strip('/')}.png"
        browser.screenshot(shot)
        _keep(shot)
        failed = browser.failed_requests()
    assert count >= 5, f"{page}: {count} operations rendered"
    for path in ("/v1/summaries", "/v1/keyframes", "/v1/scenes", "/healthz", "/metrics"):
        assert path in titles, (page, path)
    # Redoc's bundle asks for its vendor's logo; the page's policy must stop it in the
    # browser (blocked, never sent), and nothing else may leave loopback.
    blocked = {f["requestId"] for f in failed if f.get("blockedReason") == "csp"}
    outside = [e["params"]["request"]["url"] for e in browser.events
               if e.get("method") == "Network.requestWillBeSent" and e["params"]["requestId"] not in blocked
               and not e["params"]["request"]["url"].startswith((server.url + "/", "data:", "blob:"))]
    assert outside == [], outside
    assert [f for f in failed if f["requestId"] not in blocked] == [], failed


def test_no_page_names_an_external_url(server):
    with server.client() as c:
        pages = {p: c.get(p) for p in ("/", "/docs", "/redoc", "/docs/oauth2-redirect")}
    for path, r in pages.items():
        assert r.status_code == 200, path
        assert not re.findall(r"(?i)(?:https?:)?//[a-z0-9.-]+\.[a-z]{2,}", r.text), path


def test_form_works_without_javascript(server, cmu_dir):
    """The page's form is a plain multipart POST: what a browser with scripts off sends."""
    upload = files({"motion": ("02_01.amc", (cmu_dir / "02_01.amc").read_bytes()),
                    "skeleton": ("02.asf", (cmu_dir / "02.asf").read_bytes())})
    blank = {"layout": "", "count": "", "view": "auto", "scene": "thumbnail", "method": "kaihara"}
    with server.client() as c:
        form = c.get("/")
        r = c.post("/", files=upload, data=blank)
        empty_skeleton = c.post("/", files={"motion": upload["motion"], "skeleton": ("", b"", "application/octet-stream")},
                                data=blank)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html"), r.text[:300]
    assert "data:image/png;base64," in r.text and '<table id="keyframes">' in r.text
    assert empty_skeleton.status_code == 422 and "needs its skeleton" in empty_skeleton.text
    for page in (r, empty_skeleton, form):
        assert page.headers["content-security-policy"].startswith("default-src 'none'"), page.text[:200]
        assert "'unsafe-eval'" not in page.headers["content-security-policy"]
    # The page names no script or style file: what it runs is inlined, so the policy needs no source.
    assert not re.search(r"<script[^>]*\ssrc=|<link[^>]*stylesheet", form.text + r.text)
