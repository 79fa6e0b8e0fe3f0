"""The HTML pages as templates: escaping, card marks, packaging, and Jinja2 only where pages are written.

The gallery (:mod:`kaihara_kf.archive.gallery`) and the service's upload page
(:mod:`kaihara_kf.service.pages`) render ``kaihara_kf/templates/`` with the styles
and scripts of ``kaihara_kf/static/`` inlined. These tests parse the pages as a
browser would (``html.parser``) and feed them names built to break out of text,
attributes, URLs and JSON. In a browser: tests/test_gallery.py and
tests/test_service_browser.py.
"""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import pytest

from conftest import REPO, run_python
from kaihara_kf.archive import gallery

pytestmark = pytest.mark.wheel  # the templates and static files the installed package ships (make wheel-check)

PACKAGE = REPO / "kaihara_kf"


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
            "print(sorted(m for m in ('PIL', 'pyrender', 'OpenGL', 'trimesh', 'dask', 'jinja2', 'markupsafe') "
            "if m in sys.modules))")
    run = run_python(code, timeout=60)
    assert run.returncode == 0 and run.stdout.strip() == "[]", run.stderr


class _Parsed(HTMLParser):
    """Every element's tag and attributes (entities decoded), and the page's text, as a browser parses them."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)

    def attrs(self, name: str) -> list[str]:
        return [a[name] for _, a in self.tags if a.get(name) is not None]


#: Every element the gallery's and the service's pages are made of: a name that slipped
#: through unescaped would add another (``<i>``, ``<b>``, ``<img onerror>``...).
_GALLERY_TAGS = {"html", "head", "meta", "title", "style", "body", "h1", "h2", "p", "b", "a", "div", "input",
                 "label", "select", "option", "span", "button", "nav", "main", "noscript", "ul", "li", "script",
                 "code", "figure", "picture", "source", "img", "figcaption", "section", "table", "thead", "tbody",
                 "tr", "th", "td", "details", "summary", "pre"}
_SERVICE_TAGS = {"html", "head", "meta", "title", "style", "body", "h1", "h2", "p", "a", "code", "div", "strong",
                 "small", "form", "label", "input", "select", "option", "span", "button", "img", "table", "thead",
                 "tbody", "tr", "th", "td", "pre", "script"}


def test_quotes_and_markup_in_names_folders_and_paths_are_escaped():
    folder = """it's "here" <b>&amp;"""
    name = """a&b "c" 'd' <img src=x onerror=alert(1)> <script>"""
    stem = f"{folder}/{name}"
    rec = {"source": f"{stem}.bvh", "status": "ok", "clip": name, "frames": 10, "fps": 10.0, "duration_s": 1.0,
           "keyframes": [0, 5], "warnings": ["<b>warn</b> & \"quoted\""],
           "outputs": {"sheet": f"{stem}.png", "json": f"{stem}.json", "card": f"{stem}.card.png",
                       "preview": f"{stem}.preview.webp"}}
    bad = {"source": f"{folder}/x'\"<i>.bvh", "status": "failed", "error": "x.bvh:1: <img src=x onerror=alert(1)>"}
    index = _Parsed(gallery.render_index([rec, bad], title="t <i>\"'&"))
    assert {t for t, _ in index.tags} <= _GALLERY_TAGS
    assert folder in index.attrs("value")  # the folder filter's option, as written
    assert f"{name} — {rec['source']}" in "".join(index.text)  # the no-script list, as written
    assert f"{bad['source']}: {bad['error']}" in "".join(index.text)
    clips = json.loads(next(d for d in index.text if d.startswith("[{")))
    assert [c["n"] for c in clips] == [name, "x'\"<i>"]
    assert unquote(clips[0]["p"]) == f"{stem}.html" and "#" not in clips[0]["p"]
    page = gallery.clip_page_path(rec)
    side = {"keyframes": [0, 5], "card": {"frames": [5]}, "warnings": rec["warnings"]}
    text = gallery.render_clip_page(rec, side, page=page, title="t <i>\"'&", sidecar_text=json.dumps(side),
                                    key="k" * 64)
    clip = _Parsed(text)
    assert {t for t, _ in clip.tags} <= _GALLERY_TAGS
    assert name in clip.text and rec["warnings"][0] in clip.text and f"{name} — t <i>\"'&" in clip.text
    assert json.loads(next(d for d in clip.text if d.startswith('{"keyframes"'))) == side
    for href in clip.attrs("href") + clip.attrs("src") + clip.attrs("srcset"):
        target = unquote(href)
        assert target in {f"{name}.png", f"{name}.card.png", f"{name}.preview.webp", f"{name}.json", "../index.html"}
    assert clip.attrs("alt")[0].startswith(name)
    assert text.splitlines()[1] == f"<!-- kaihara-kf gallery page {'k' * 64} -->"


def test_service_pages_escape_what_the_user_sent():
    from kaihara_kf.service import pages
    from kaihara_kf.service.options import upload_fields

    nasty = """<img src=x onerror=alert(1)>"'&"""
    choices = {"scene": ["default", "thumbnail"], "layout": ["grid", "strip"], "method": ["cover", "kaihara"],
               "count_max": 50, **upload_fields()}
    values = {"scene": "thumbnail", "view": f'">{nasty}', "count": 6, "method": "kaihara"}
    body = {"source": f"{nasty}.bvh", "clip": nasty, "frames": 30, "fps": 30.0, "keyframes": [0, 15]}
    png = b"\x89PNG\r\n\x1a\n" + b"\0" * 32
    result = _Parsed(pages.result_page(choices, "limits <b>", values, png, body, f"id{nasty}"))
    error = _Parsed(pages.error_page(choices, "limits", values, "bad_input", f"{nasty}.bvh:1: not a BVH file",
                                     f"id{nasty}"))
    for page in (result, error):
        assert {t for t, _ in page.tags} <= _SERVICE_TAGS
        view = next(a for t, a in page.tags if a.get("id") == "view")
        assert view["value"] == values["view"]
        selected = {a["value"] for t, a in page.tags if t == "option" and "selected" in a}
        assert selected == {"thumbnail", "kaihara"}  # the layout falls back to its blank "(the scene's)"
        assert [a["name"] for t, a in page.tags if t == "input"] == ["motion", "skeleton", "view", "count"]
    assert f"kaihara-kf: {nasty}.bvh" in result.text and f"(request id{nasty})" in result.text
    assert json.loads(next(d for d in result.text if d.startswith("{"))) == body
    assert next(a for t, a in result.tags if t == "img")["alt"] == f"contact sheet of {nasty}.bvh"
    assert f"{nasty}.bvh:1: not a BVH file" in "".join(error.text)


def test_card_marks_come_from_the_sidecar_and_only_from_it():
    rec = {"source": "s/c.amc", "status": "ok", "clip": "c", "fps": 120.0, "keyframes": [3, 10, 20, 40, 55, 70, 81, 95],
           "outputs": {"sheet": "s/c.png", "json": "s/c.json", "card": "s/c.card.png"}}
    page = gallery.clip_page_path(rec)

    def marked(side):
        text = gallery.render_clip_page(rec, side, page=page)
        rows = re.findall(r"<tr><td>\d+</td><td>(\d+)</td><td>[^<]*</td>(.*?)</tr>", text)
        assert len(rows) == len(rec["keyframes"])
        return ("<th>on card</th>" in text), [int(k) for k, cell in rows if "●" in cell]

    # The card's frames are whatever the sidecar says (not the first ones, not six).
    assert marked({"card": {"frames": [10, 70, 95]}, "pick_order": rec["keyframes"]}) == (True, [10, 70, 95])
    # An older sidecar without the key: no marks and no column, even with a pick order to guess from.
    assert marked({"pick_order": [40, 3, 95, 10, 20, 55, 70, 81]}) == (False, [])
    assert marked({"card": {"frames": "nope"}}) == (False, []) and marked({"card": None}) == (False, [])
    assert marked({"card": {"frames": [10, True, "20", 7.5]}}) == (True, [10])
    assert gallery.card_frames(None) == set()
    # No card image: nothing to mark, whatever the sidecar says.
    no_card = dict(rec, outputs={k: v for k, v in rec["outputs"].items() if k != "card"})
    assert "on card" not in gallery.render_clip_page(no_card, {"card": {"frames": [10]}}, page=page)


# --- the pages are templates -----------------------------------------------------------------

def test_no_module_writes_html_itself():
    offenders = [str(p.relative_to(REPO)) for p in PACKAGE.rglob("*.py")
                 if "<html" in p.read_text(encoding="utf-8").lower()]
    assert offenders == [], "HTML belongs in kaihara_kf/templates/"


def test_templates_and_static_files_ship_with_the_package():
    from importlib import resources

    from kaihara_kf import templates

    installed = resources.files("kaihara_kf")

    def listing(root, folder):
        return sorted(str(p.relative_to(root)) for p in (Path(str(root)) / folder).rglob("*")
                      if p.suffix in (".html", ".css", ".js"))

    for folder in ("templates", "static"):
        ours = listing(PACKAGE, folder)
        assert ours and listing(Path(str(installed)), folder) == ours, folder
    # Every static file is inlined by some template, and every name a template inlines exists.
    sources = "".join(p.read_text(encoding="utf-8") for p in (PACKAGE / "templates").rglob("*.html"))
    inlined = set(re.findall(r'inline\("([^"]+)"\)', sources))
    assert inlined == {p.name for p in (PACKAGE / "static").iterdir()}
    assert templates.fingerprint() == templates.fingerprint() and len(templates.fingerprint()) == 64


def test_jinja2_is_imported_when_a_page_is_written_not_before():
    code = ("import sys, kaihara_kf, kaihara_kf.archive, kaihara_kf.archive.gallery, kaihara_kf.service.pages, "
            "kaihara_kf.templates\n"
            "before = sorted(m for m in ('jinja2', 'markupsafe') if m in sys.modules)\n"
            "kaihara_kf.archive.gallery.render_index([])\n"
            "print(before, 'jinja2' in sys.modules)")
    run = run_python(code, timeout=60)
    assert run.returncode == 0 and run.stdout.strip() == "[] True", run.stderr


def test_without_jinja2_writing_pages_says_what_to_install(tmp_path):
    code = ("import sys\n"
            "class NoJinja:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.partition('.')[0] in ('jinja2', 'markupsafe'):\n"
            "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
            "sys.meta_path.insert(0, NoJinja())\n"
            "from kaihara_kf.errors import UsageError\n"
            "from kaihara_kf.service import pages\n"
            "try:\n"
            "    pages.form_page({'scene': [], 'layout': [], 'method': ['cover'], 'count_max': 1}, '')\n"
            "except UsageError as exc:\n"
            "    print(exc)\n"
            "from kaihara_kf.cli import main\n"
            "sys.exit(main(['demo', '-o', sys.argv[1], '--workers', '1']))\n")
    run = run_python(code, tmp_path / "demo", timeout=300)
    want = "writing HTML pages needs Jinja2: pip install 'kaihara_kf[render]' (or pip install jinja2)"
    assert run.stdout.strip() == want
    assert run.returncode == 2 and run.stderr.strip().splitlines()[-1] == f"kaihara-kf: error: {want}", run.stderr
    assert "Traceback" not in run.stderr
    assert (tmp_path / "demo" / "manifest.jsonl").is_file()  # the clips are kept; a rerun writes the pages
