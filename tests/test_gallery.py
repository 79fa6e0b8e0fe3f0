"""The gallery: card images, animated previews, the index and the clip pages.

A real archive (``python -m kaihara_kf archive SRC OUT --workers 1 --scene
thumbnail``) over a few short CMU clips — one in a folder, one named with
``< > & ' " # ?`` — and a broken file; the archive writes each clip's card and preview
(:func:`kaihara_kf.render.preview.clip_extras`, real OSMesa) beside its sheet, then
:func:`kaihara_kf.archive.gallery.write_gallery` runs again on the manifest. Headless Chromium, driven over the DevTools protocol on a pipe
(``_chromium.Browser``: no websocket package), opens the pages from disk; the tests
click, type, hover and press keys, take screenshots and look at their pixels.
The templates themselves (escaping, packaging, Jinja2): tests/test_pages.py.
"""

from __future__ import annotations

import io
import json
import re
import shutil
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from _chromium import KEYS, Browser, chromium_or_skip, png_rgb
from conftest import run_cli
from kaihara_kf.archive import gallery
from kaihara_kf.render.preview import EXTRA_OUTPUTS, preview_frames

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
    """Height in pixels of the figure in each tile of a card image (tiles: the white boxes), row by row.

    Tiles are found from the rows and columns that hold any white pixel (the page around
    them has none; a tile's margins always do), so neither the figure nor the trails
    drawn across a tile split it.
    """
    white = (rgb == 255).all(axis=-1)
    spans = lambda counts: [r for r in _runs(counts > 0) if r[1] - r[0] >= 40]  # noqa: E731
    heights = []
    for y0, y1 in spans(white.sum(axis=1)):
        for x0, x1 in spans(white.sum(axis=0)):
            if white[y0:y1, x0:x1].mean() > 0.5:  # a tile (the last row may hold fewer)
                heights.append(_figure_height(rgb[y0:y1, x0:x1]))
    return heights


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

    extras = {}
    # The archive wrote each clip's card and preview (render.preview.clip_extras) beside its
    # sheet and the card's frames into its sidecar; the tests read them from there.
    for rec in records:
        if rec["status"] != "ok":
            continue
        analysis = analyze_file(src / rec["source"], src / rec["skeleton"] if rec["skeleton"] else None)
        files = {name: (out / rec["outputs"][key]).read_bytes() for name, key in EXTRA_OUTPUTS.items()}
        card_frames = json.loads((out / rec["outputs"]["json"]).read_text())["card"]["frames"]
        extras[rec["source"]] = (analysis, files, card_frames)
    index = gallery.write_gallery(out, records, title="test archive", scene="thumbnail", version="0.test")
    return {"src": src, "out": out, "records": records, "index": index, "extras": extras, "root": root}


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    b = Browser(chromium_or_skip(), tmp_path_factory.mktemp("chromium-profile"))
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
        # The archive's sidecar names the card's frames: the six most important, in time order.
        assert list(card_frames) == sorted(int(k) for k in sel.pick_order[:6])
        rgb = png_rgb(files["card.png"])
        # The card layout of scenes/card.toml: rows of three 120 x 168 tiles under one header line.
        assert rgb.shape[1] == 3 * card.tile.width + 4 * card.sheet.padding and rgb.shape[0] < 2.6 * 175
        heights = _card_figure_heights(rgb)
        assert len(heights) == min(6, len(sel.keyframes)), (source, heights)
        assert max(heights) >= card.tile.min_figure_height, (source, heights)
        assert _limb_mask(rgb).sum() > 2000
    for rec in _ok(site):
        side = json.loads((site["out"] / rec["outputs"]["json"]).read_text())
        assert set(side["card"]) == {"frames"}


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
                shown: s.getBoundingClientRect().width, onCard: document.querySelector('table.kf th:nth-child(4)')
                    && document.querySelector('table.kf th:nth-child(4)').textContent,
                cells: Array.from(document.querySelectorAll('table.kf tbody tr')).map(tr =>
                    Array.from(tr.children).map(td => td.textContent))}; })()""")
    side = json.loads((site["out"] / first["outputs"]["json"]).read_text())
    from PIL import Image

    with Image.open(site["out"] / first["outputs"]["sheet"]) as im:
        assert info["sheet"] == im.width
        assert im.width < 1200 and info["shown"] == im.width  # a sheet that fits is shown at its own size
    assert info["rows"] == len(side["keyframes"])
    assert info["cells"][0][:3] == ["1", str(side["keyframes"][0]), f"{side['times_s'][0]:.3f}"]
    # The card marks are the sidecar's card frames, no other rule.
    assert info["onCard"] == "on card" and side["card"]["frames"]
    marked = [int(c[1]) for c in info["cells"] if c[3] == "●"]
    assert marked == side["card"]["frames"] and len(marked) == min(6, len(side["keyframes"]))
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


def test_a_wide_sheet_fits_the_page_and_opens_at_full_size(site, browser, tmp_path):
    from PIL import Image

    first = _ok(site)[0]
    with Image.open(site["out"] / first["outputs"]["sheet"]) as im:
        sheet = im.convert("RGB")
    copies = max(4, -(-4000 // sheet.width))  # a strip of many keyframes, about 3 page widths
    wide = Image.new("RGB", (sheet.width * copies, sheet.height), "white")
    for i in range(copies):
        wide.paste(sheet, (i * sheet.width, 0))
    (tmp_path / "wide").mkdir()
    wide.save(tmp_path / "wide" / "strip.png")
    side = {"clip": "strip", "keyframes": [1, 2], "fps": 120.0}
    (tmp_path / "wide" / "strip.json").write_text(json.dumps(side))
    rec = {"source": "wide/strip.amc", "status": "ok", "clip": "strip", "keyframes": [1, 2],
           "outputs": {"sheet": "wide/strip.png", "json": "wide/strip.json"}}
    gallery.write_gallery(tmp_path, [rec], title="wide")
    browser.goto((tmp_path / "wide" / "strip.html").as_uri())
    browser.images_loaded()
    browser.js("document.querySelector('.sheet img').scrollIntoView()")
    geo = browser.js("""(() => { const i = document.querySelector('.sheet img'), r = i.getBoundingClientRect();
        return {natural: [i.naturalWidth, i.naturalHeight], box: [r.left, r.top, r.right, r.bottom],
                inner: innerWidth, scroll: document.documentElement.scrollWidth}; })()""")
    shot = browser.screenshot(site["root"] / "clip-page-wide.png")
    assert geo["natural"] == [wide.width, wide.height]
    x0, y0, x1, y1 = geo["box"]
    assert x1 <= geo["inner"] and geo["scroll"] <= geo["inner"], geo  # nothing runs off the right edge
    assert 0.8 * geo["inner"] < x1 - x0 < wide.width / 2, geo  # scaled down to the page's width
    assert abs((y1 - y0) - (x1 - x0) * wide.height / wide.width) <= 1.5, geo  # not stretched
    crop = shot[int(y0) + 1:int(y1) - 1, int(x0) + 1:int(x1) - 1]
    assert crop.shape[0] > 50 and _limb_mask(crop).sum() > 1000  # the figures are on screen, smaller
    # A click opens the sheet itself, at full size.
    browser.events.clear()
    browser.click(".sheet img")
    browser.wait_event("Page.loadEventFired")
    assert _file_of(browser.js("location.href")) == tmp_path / "wide" / "strip.png"


# --- content tags and similar clips ----------------------------------------------------------

def _tags_of(rec) -> set[str]:
    return set((rec.get("content") or {}).get("tags") or ())


def _tag_counts(b) -> dict:
    return b.js("Object.fromEntries(Array.from(document.querySelectorAll('.tags button.tag')).map(x => "
                "[x.dataset.tag, [parseInt(x.querySelector('.n').textContent, 10), x.disabled, "
                "x.getAttribute('aria-pressed')]]))")


def test_filter_by_several_tags_with_counts_and_sort_by_steps(site, browser):
    """Tags from the archive's own manifest: flight on the runs and the jump, not the walk; two tags
    pressed keep the clips with both; each button counts the clips pressing it would leave."""
    ok = _ok(site)
    by_source = {r["source"]: r for r in ok}
    assert _tags_of(by_source["jumps/13_39.amc"]) >= {"flight", "in_place"}
    assert "flight" not in _tags_of(next(r for r in ok if r["clip"] == WEIRD))  # CMU 16_15, a walk
    _open_index(browser, site)
    counts = _tag_counts(browser)
    for tag, (n, disabled, pressed) in counts.items():
        assert n == sum(tag in _tags_of(r) for r in ok) and disabled == (n == 0) and pressed == "false", tag
    browser.click('.tags button[data-tag="flight"]')
    browser.until("location.hash.indexOf('tags=flight') >= 0")
    flying = {r["source"] for r in ok if "flight" in _tags_of(r)}
    assert set(_names_in_dom(browser)) == flying and len(flying) == 3
    counts = _tag_counts(browser)
    assert counts["flight"][:1] == [3] and counts["flight"][2] == "true"
    assert counts["travels"][0] == sum("travels" in _tags_of(by_source[s]) for s in flying)
    browser.click('.tags button[data-tag="travels"]')
    browser.until("location.hash.indexOf('tags=flight,travels') >= 0")
    both = {r["source"] for r in ok if {"flight", "travels"} <= _tags_of(r)}
    assert set(_names_in_dom(browser)) == both == {"walks/02_03.amc", "09_06.amc"}
    assert _tag_counts(browser)["in_place"][:2] == [0, True]  # none of these stays in place
    chips = browser.js("Array.from(document.querySelectorAll('#grid .card')).map(c => "
                       "Array.from(c.querySelectorAll('.chips span')).map(s => s.textContent))")
    assert all({"flight", "travels"} <= set(c) for c in chips)
    shot = browser.screenshot(site["root"] / "index-tags.png")
    assert _limb_mask(shot).sum() > 2000  # the two cards' figures are on screen
    # The state is in the URL: reopening it restores both tags; a tag with a folder narrows further.
    _open_index(browser, site, "#tags=flight,travels&folder=walks")
    assert _names_in_dom(browser) == ["walks/02_03.amc"]
    browser.click("#tags-clear")
    browser.until("location.hash.indexOf('tags=') < 0")
    assert _names_in_dom(browser) == ["walks/02_03.amc"]  # the folder stays
    # Sorting by the numbers: steps (clips without them, the failed one, last)
    _open_index(browser, site)
    browser.click('.sort button[data-sort="steps"]')
    browser.until("location.hash.indexOf('sort=steps') >= 0")
    want = [r["source"] for r in sorted(ok, key=lambda r: (r["content"]["steps"], r["clip"].casefold()))]
    assert _names_in_dom(browser)[:-1] == want
    browser.click('.sort button[data-sort="distance"]')
    browser.until("location.hash.indexOf('sort=distance') >= 0")
    assert _names_in_dom(browser)[0] == "jumps/13_39.amc"  # the jump in place travels least


def test_clip_page_lists_the_most_similar_clips_with_their_cards(site, browser):
    from kaihara_kf.content.search import build_index, rank

    ok = _ok(site)
    index = build_index(ok)
    walk = next(r for r in ok if r["clip"] == WEIRD)
    browser.goto((site["out"] / gallery.clip_page_path(walk)).as_uri())
    # The similar cards are lazy images below the sheet: scrolled to, they load (and
    # images_loaded waits for them); before, whether Chromium had fetched them yet was a race.
    browser.js("document.querySelector('ol.similar').scrollIntoView()")
    browser.images_loaded()
    info = browser.js("""(() => ({
        tags: Array.from(document.querySelectorAll('ul.tags li')).map(li => li.textContent),
        similar: Array.from(document.querySelectorAll('ol.similar li')).map(li => ({
            name: li.querySelector('.clip-link').textContent, href: li.querySelector('a').href,
            img: li.querySelector('img').naturalWidth})) }))()""")
    want = [h.name for h in rank(index, index.find(walk["source"]), limit=gallery.SIMILAR)]
    assert [s["name"] for s in info["similar"]] == want and len(want) == len(ok) - 1
    assert all(s["img"] > 0 for s in info["similar"])  # every card image loads from disk
    for s in info["similar"]:
        assert _file_of(s["href"]).is_file(), s
    assert "steps" in info["tags"] and "travels" in info["tags"]
    shot = browser.screenshot(site["root"] / "clip-similar.png")
    assert _limb_mask(shot).sum() > 2000
