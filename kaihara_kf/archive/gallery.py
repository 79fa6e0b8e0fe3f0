"""The archive's static gallery: ``index.html`` and one page per clip, opened from disk.

:func:`write_gallery` takes the records of ``OUT/manifest.jsonl`` (as
:mod:`kaihara_kf.archive` writes them) and writes

``OUT/index.html``
    Cards for every clip — the card image (``outputs["card"]``, else the
    thumbnail, else the sheet), name, folder, frames, duration, keyframes,
    warnings — and, for a failed clip, its one-line message. Sort by name,
    duration, frames, keyframes or status; filter by text and by folder; show all,
    ok or failed clips. The clip list is embedded as JSON and only one page of
    cards (:data:`PAGE_SIZE`) is in the DOM at a time, images ``loading="lazy"``,
    so an archive of thousands of clips opens at once. The animated preview
    (``outputs["preview"]``) is fetched and shown on hover or keyboard focus only,
    never for ``prefers-reduced-motion``. The state (sort, filter, page) lives in
    the URL's fragment, so the back button and the clip pages' "index" link
    return to it. Keys: ``/`` filter, ``j``/``k`` next/previous card, ``←``/``→``
    previous/next page.
``OUT/<dir>/<clip>.html`` (beside ``<clip>.png``)
    The full sheet, the preview, the keyframe table (number, frame, time; which
    ones are on the card), warnings, the sidecar JSON, source and skeleton paths
    and the files; links to the index and to the previous and next clip in name
    order (keys ``←``/``k``, ``→``/``j``, ``u`` or ``Esc`` for the index).

Everything is relative links to local files: no server, no external URL, no
fetch (a ``file://`` page may not read its neighbours). Every name and message
is escaped (HTML text and attributes; JSON inside ``<script>`` has ``<``, ``>``
and ``&`` as ``\\u`` escapes; hrefs are percent-encoded). Files are written
atomically. Each clip page carries a key (sha256 of what it shows: the record's
fields, its neighbours, the title) in a comment on its second line; a page whose
key is unchanged is neither rebuilt nor rewritten, so a rerun over an unchanged
archive of thousands of clips reads 200 bytes per clip.
"""

from __future__ import annotations

import html
import json
import math
import posixpath
from collections.abc import Iterable
from os import PathLike
from pathlib import Path
from urllib.parse import quote

from ..io.fsutil import atomic_write_text

__all__ = ["INDEX", "write_gallery", "render_index", "render_clip_page", "index_entries", "clip_page_path",
           "gallery_order", "PAGE_SIZE", "INDEX"]

INDEX = "index.html"
#: Bumped when the pages' HTML changes (part of every clip page's key).
GALLERY_FORMAT = 1
#: Cards per page of the index.
PAGE_SIZE = 48

_OK = ("ok", "skipped")


# --- records → what the pages show ----------------------------------------------------

def _name(rec: dict) -> str:
    name = rec.get("clip")
    if not name:
        base = str(rec.get("source", "")).rsplit("/", 1)[-1]
        name = base.rsplit(".", 1)[0] if "." in base else base
    return str(name)


def _folder(rec: dict) -> str:
    src = str(rec.get("source", ""))
    return src.rsplit("/", 1)[0] if "/" in src else ""


def _is_ok(rec: dict) -> bool:
    return rec.get("status") in _OK and bool((rec.get("outputs") or {}).get("sheet"))


def clip_page_path(rec: dict) -> str | None:
    """``<stem>.html`` beside the clip's sheet (relative to OUT), or None for a failed clip."""
    if not _is_ok(rec):
        return None
    sheet = rec["outputs"]["sheet"]
    stem = sheet[:-4] if sheet.lower().endswith(".png") else sheet
    return stem + ".html"


def gallery_order(records: Iterable[dict]) -> list[dict]:
    """Records in the gallery's default order: by name (case-folded), then source."""
    return sorted(records, key=lambda r: (_name(r).casefold(), str(r.get("source", ""))))


def _href(path: str, start: str = "") -> str:
    """A percent-encoded relative link from folder ``start`` (relative to OUT) to ``path``."""
    rel = posixpath.relpath(path, start or ".") if start else path
    return quote(rel)


def _num(value, kind=float):
    """A finite number of ``kind`` or None (a manifest may hold null, text or NaN)."""
    try:
        v = None if value is None or isinstance(value, bool) else kind(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return v if v is None or math.isfinite(v) else None


def index_entries(records: Iterable[dict], sizes: dict | None = None) -> list[dict]:
    """The JSON-able data of each index card, in :func:`gallery_order` (pure).

    ``sizes``: optional ``{relative image path: (width, height)}`` for the card
    images (lets the browser lay out cards before the lazy images arrive).
    """
    sizes = sizes or {}
    out = []
    for rec in gallery_order(records):
        ok = _is_ok(rec)
        outputs = rec.get("outputs") or {}
        entry = {
            "n": _name(rec),
            "s": str(rec.get("source", "")),
            "d": _folder(rec),
            "st": "ok" if ok else "failed",
            "f": _num(rec.get("frames"), int),
            "du": _num(rec.get("duration_s")),
            "k": len(rec.get("keyframes") or []) if ok else None,
            "w": len(rec.get("warnings") or []),
        }
        if ok:
            img = outputs.get("card") or outputs.get("thumb") or outputs["sheet"]
            entry.update(p=_href(clip_page_path(rec)), i=_href(img), sh=_href(outputs["sheet"]),
                         j=_href(outputs["json"]) if outputs.get("json") else None,
                         v=_href(outputs["preview"]) if outputs.get("preview") else None)
            if img in sizes:
                entry["iw"], entry["ih"] = sizes[img]
        else:
            entry["e"] = " ".join(str(rec.get("error") or "failed (no message recorded)").split())
        out.append(entry)
    return out


# --- index page ------------------------------------------------------------------------

_INDEX_CSS = """
:root{--bg:#f6f5f1;--card:#fff;--line:#ddd;--ink:#222;--dim:#666;--bad:#b00020;--accent:#2b6cc4}
*{box-sizing:border-box}
body{font:14px/1.4 system-ui,sans-serif;margin:0;padding:1em 1.5em;background:var(--bg);color:var(--ink)}
h1{font-size:1.4em;margin:0 0 .2em}
.summary{color:var(--dim);margin:0 0 .8em}.summary b{color:var(--ink)}.bad{color:var(--bad)}
.tools{display:flex;flex-wrap:wrap;gap:.5em 1em;align-items:center;margin:0 0 .8em}
.tools input,.tools select,.tools button{font:inherit}
#q{padding:.3em .5em;width:18em}
.sort button{border:1px solid var(--line);background:#fff;padding:.25em .6em;border-radius:4px;cursor:pointer}
.sort button[aria-pressed=true]{background:var(--accent);border-color:var(--accent);color:#fff}
.pager{display:flex;gap:.6em;align-items:center;margin:.8em 0}
.pager button{font:inherit;padding:.2em .7em}
#count{color:var(--dim)}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(min(100%,606px),1fr));gap:12px}
.card{position:relative;background:var(--card);border:1px solid var(--line);border-radius:6px;overflow:hidden}
.card:focus-within{outline:3px solid var(--accent);outline-offset:1px}
.card a.img{display:flex;justify-content:center;align-items:center;position:relative;overflow:hidden;background:#f3f2ee;min-height:120px}
.card a.img img{display:block;max-width:100%;height:auto}
.card a.img img.pv{position:absolute;inset:0;margin:auto;max-height:100%;background:#fff;
  box-shadow:0 0 0 9999px rgba(243,242,238,.92)}
.card .cap{padding:.4em .7em .5em}
.card .name{font-weight:600;word-break:break-all}
.card .meta{color:var(--dim)}.card .meta .warn{color:#9a5b00}
.card.failed{border-color:#e3b0b0}
.card.failed .msg{margin:0;padding:.6em .7em;background:#fdf0f0;font-family:ui-monospace,monospace;
  font-size:.9em;white-space:pre-wrap;word-break:break-word;color:var(--bad)}
.empty{color:var(--dim);padding:2em 0}
.keys{color:var(--dim);font-size:.85em}
@media (prefers-reduced-motion: reduce){.card a.img img.pv{display:none}}
"""

# The page is data + this script: only one page of cards is ever in the DOM.
_INDEX_JS = r"""
(function () {
  'use strict';
  var ALL = JSON.parse(document.getElementById('clips').textContent);
  var PAGE = %(page)d;
  var grid = document.getElementById('grid'), q = document.getElementById('q');
  var folderSel = document.getElementById('folder'), statusSel = document.getElementById('status');
  var count = document.getElementById('count');
  var reduce = window.matchMedia ? window.matchMedia('(prefers-reduced-motion: reduce)') : {matches: false};
  var state = {q: '', folder: '*', status: '*', sort: 'name', desc: false, page: 1};
  var NUM = {duration: 'du', frames: 'f', keyframes: 'k'};

  function readHash() {
    var h = location.hash.replace(/^#/, '');
    h.split('&').forEach(function (kv) {
      if (!kv) return;
      var i = kv.indexOf('='), k = decodeURIComponent(i < 0 ? kv : kv.slice(0, i));
      var v = i < 0 ? '' : decodeURIComponent(kv.slice(i + 1));
      if (k === 'page') state.page = Math.max(1, parseInt(v, 10) || 1);
      else if (k === 'desc') state.desc = v === '1';
      else if (k in state) state[k] = v;
    });
    if (['name', 'duration', 'frames', 'keyframes', 'status'].indexOf(state.sort) < 0) state.sort = 'name';
  }
  function writeHash() {
    var parts = [];
    ['q', 'folder', 'status', 'sort'].forEach(function (k) {
      var def = {q: '', folder: '*', status: '*', sort: 'name'}[k];
      if (state[k] !== def) parts.push(k + '=' + encodeURIComponent(state[k]));
    });
    if (state.desc) parts.push('desc=1');
    if (state.page > 1) parts.push('page=' + state.page);
    var h = parts.length ? '#' + parts.join('&') : location.pathname + location.search;
    try { history.replaceState(null, '', h); } catch (e) { /* file:// in some browsers */ }
  }
  function cmpName(a, b) {
    var x = a.n.toLowerCase(), y = b.n.toLowerCase();
    return x < y ? -1 : x > y ? 1 : (a.s < b.s ? -1 : a.s > b.s ? 1 : 0);
  }
  function sorted(list) {
    var key = NUM[state.sort], sign = state.desc ? -1 : 1;
    return list.slice().sort(function (a, b) {
      var c = 0;
      if (key) {
        var x = a[key], y = b[key];
        if (x == null || y == null) {  // clips without the number last, either way
          if (x == null && y == null) return cmpName(a, b);
          return x == null ? 1 : -1;
        }
        c = (x - y) * sign;
      } else if (state.sort === 'status') {
        c = ((a.st === 'failed' ? 0 : 1) - (b.st === 'failed' ? 0 : 1)) * sign;
      } else {
        c = cmpName(a, b) * sign;
      }
      return c || cmpName(a, b);
    });
  }
  function visible() {
    var words = state.q.toLowerCase().split(/\s+/).filter(Boolean);
    return ALL.filter(function (c) {
      if (state.folder !== '*' && c.d !== state.folder) return false;
      if (state.status !== '*' && c.st !== state.status) return false;
      var hay = (c.n + ' ' + c.s + ' ' + (c.e || '')).toLowerCase();
      return words.every(function (w) { return hay.indexOf(w) >= 0; });
    });
  }
  function el(tag, cls, text) {
    var e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text != null) e.textContent = text;
    return e;
  }
  function meta(c) {
    var m = [];
    if (c.f != null) m.push(c.f + ' frames');
    if (c.du != null) m.push(c.du.toFixed(2) + ' s');
    if (c.k != null) m.push(c.k + ' keyframes');
    return m.join(' \u00b7 ');
  }
  function play(card, c) {
    if (!c.v || reduce.matches || card.querySelector('img.pv')) return;
    var pv = el('img', 'pv');
    pv.alt = '';  // decorative: the card image says the same
    pv.src = c.v;
    card.querySelector('a.img').appendChild(pv);
  }
  function stop(card) {
    var pv = card.querySelector('img.pv');
    if (pv) pv.remove();  // removed, not hidden: the loop stops and restarts from its start
  }
  function card(c) {
    var f = el('article', 'card' + (c.st === 'failed' ? ' failed' : ''));
    f.dataset.source = c.s;
    if (c.st === 'ok') {
      var a = el('a', 'img');
      a.href = c.p;
      var img = el('img', 'card-img');
      img.loading = 'lazy';
      img.alt = c.n;
      if (c.iw) { img.width = c.iw; img.height = c.ih; }
      img.src = c.i;
      a.appendChild(img);
      f.appendChild(a);
      f.addEventListener('mouseenter', function () { play(f, c); });
      f.addEventListener('mouseleave', function () { stop(f); });
      f.addEventListener('focusin', function () { play(f, c); });
      f.addEventListener('focusout', function () { stop(f); });
    } else {
      f.appendChild(el('p', 'msg', c.e));
    }
    var cap = el('div', 'cap');
    var name = el('div', 'name');
    if (c.st === 'ok') {
      var link = el('a', 'clip-link', c.n);
      link.href = c.p;
      name.appendChild(link);
    } else {
      name.textContent = c.n;
    }
    name.title = c.s;
    cap.appendChild(name);
    var m = el('div', 'meta');
    m.appendChild(document.createTextNode((c.d ? c.d + '/ \u00b7 ' : '') + (c.st === 'ok' ? meta(c) : 'failed')));
    if (c.w) m.appendChild(el('span', 'warn', ' \u00b7 ' + c.w + ' warning' + (c.w > 1 ? 's' : '')));
    cap.appendChild(m);
    f.appendChild(cap);
    return f;
  }
  function render() {
    var list = sorted(visible());
    var pages = Math.max(1, Math.ceil(list.length / PAGE));
    state.page = Math.min(Math.max(1, state.page), pages);
    var start = (state.page - 1) * PAGE, slice = list.slice(start, start + PAGE);
    var frag = document.createDocumentFragment();
    slice.forEach(function (c) { frag.appendChild(card(c)); });
    grid.replaceChildren(frag);
    if (!slice.length) grid.appendChild(el('p', 'empty', 'No clip matches.'));
    count.textContent = list.length ? ((start + 1) + '\u2013' + (start + slice.length) + ' of ' + list.length +
      ' clips \u00b7 page ' + state.page + ' of ' + pages) : '0 clips';
    document.querySelectorAll('.pager .prev').forEach(function (b) { b.disabled = state.page <= 1; });
    document.querySelectorAll('.pager .next').forEach(function (b) { b.disabled = state.page >= pages; });
    document.querySelectorAll('.sort button').forEach(function (b) {
      var on = b.dataset.sort === state.sort;
      b.setAttribute('aria-pressed', on ? 'true' : 'false');
      b.querySelector('.dir').textContent = on ? (state.desc ? ' \u2193' : ' \u2191') : '';
    });
    q.value = state.q; folderSel.value = state.folder; statusSel.value = state.status;
    document.body.dataset.ready = '1';
    writeHash();
  }
  function go(page) { state.page = page; render(); window.scrollTo(0, 0); }

  q.addEventListener('input', function () { state.q = q.value; state.page = 1; render(); });
  folderSel.addEventListener('change', function () { state.folder = folderSel.value; state.page = 1; render(); });
  statusSel.addEventListener('change', function () { state.status = statusSel.value; state.page = 1; render(); });
  document.querySelectorAll('.sort button').forEach(function (b) {
    b.addEventListener('click', function () {
      if (state.sort === b.dataset.sort) state.desc = !state.desc;
      else { state.sort = b.dataset.sort; state.desc = false; }
      state.page = 1; render();
    });
  });
  document.querySelectorAll('.pager .prev').forEach(function (b) { b.addEventListener('click', function () { go(state.page - 1); }); });
  document.querySelectorAll('.pager .next').forEach(function (b) { b.addEventListener('click', function () { go(state.page + 1); }); });
  var failedLink = document.getElementById('show-failed');
  if (failedLink) failedLink.addEventListener('click', function (e) {
    e.preventDefault(); state.status = 'failed'; state.page = 1; render();
  });
  document.addEventListener('keydown', function (e) {
    var t = e.target, typing = t && (t.tagName === 'INPUT' || t.tagName === 'SELECT' || t.tagName === 'TEXTAREA');
    if (e.altKey || e.ctrlKey || e.metaKey) return;
    if (e.key === '/' && !typing) { e.preventDefault(); q.focus(); q.select(); return; }
    if (typing) { if (e.key === 'Escape') t.blur(); return; }
    if (e.key === 'j' || e.key === 'k') {
      var cards = Array.prototype.slice.call(grid.querySelectorAll('.card a.clip-link'));
      if (!cards.length) return;
      var i = cards.indexOf(document.activeElement);
      i = i < 0 ? 0 : Math.min(Math.max(i + (e.key === 'j' ? 1 : -1), 0), cards.length - 1);
      cards[i].focus(); e.preventDefault();
    } else if (e.key === 'ArrowRight' && !document.querySelector('.pager .next').disabled) {
      go(state.page + 1); e.preventDefault();
    } else if (e.key === 'ArrowLeft' && state.page > 1) {
      go(state.page - 1); e.preventDefault();
    }
  });
  window.addEventListener('hashchange', function () { readHash(); render(); });
  readHash();
  render();
})();
"""


def _json_script(data) -> str:
    """JSON safe inside ``<script>``: no ``</script>``, no ``<!--``, no entity tricks."""
    text = json.dumps(data, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return (text.replace("&", "\\u0026").replace("<", "\\u003c").replace(">", "\\u003e")
            .replace("\u2028", "\\u2028").replace("\u2029", "\\u2029"))


def render_index(records: Iterable[dict], *, title: str = "archive", scene: str | None = None,
                 version: str | None = None, sizes: dict | None = None, page_size: int = PAGE_SIZE) -> str:
    """The index page for manifest ``records`` (pure; see the module docstring)."""
    e = html.escape
    entries = index_entries(records, sizes)
    n_ok = sum(1 for c in entries if c["st"] == "ok")
    n_bad = len(entries) - n_ok
    folders: dict[str, int] = {}
    for c in entries:
        folders[c["d"]] = folders.get(c["d"], 0) + 1
    tail = []
    if scene:
        tail.append(f"scene {e(str(scene))}")
    if version:
        tail.append(f"kaihara-kf {e(str(version))}")
    bad = (f'<a href="#status=failed" id="show-failed" class="bad"><b id="n-failed">{n_bad}</b> failed</a>'
           if n_bad else '<b id="n-failed">0</b> failed')
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{e(title)} — kaihara-kf archive</title>",
        f"<style>{_INDEX_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        f'<p class="summary"><b id="n-clips">{len(entries)}</b> clips · <b id="n-ok">{n_ok}</b> summarised · '
        f'{bad}{" · " + " · ".join(tail) if tail else ""}</p>',
        '<div class="tools">',
        '<input id="q" type="search" placeholder="filter: name, path or message" aria-label="filter clips">',
        '<label>folder <select id="folder"><option value="*">all folders</option>',
    ]
    for folder in sorted(folders):
        label = f"{folder}/" if folder else "(top level)"
        parts.append(f'<option value="{e(folder, quote=True)}">{e(label)} ({folders[folder]})</option>')
    parts += [
        "</select></label>",
        '<label>show <select id="status"><option value="*">all</option><option value="ok">ok</option>'
        '<option value="failed">failed</option></select></label>',
        '<span class="sort" role="group" aria-label="sort by">sort: ',
    ]
    for key in ("name", "duration", "frames", "keyframes", "status"):
        parts.append(f'<button type="button" data-sort="{key}" aria-pressed="false">{key}'
                     f'<span class="dir"></span></button>')
    parts += [
        "</span></div>",
        '<nav class="pager" aria-label="pages"><button type="button" class="prev">‹ previous</button>'
        '<span id="count" aria-live="polite"></span><button type="button" class="next">next ›</button></nav>',
        '<main id="grid" class="grid"></main>',
        '<nav class="pager" aria-label="pages"><button type="button" class="prev">‹ previous</button>'
        '<button type="button" class="next">next ›</button></nav>',
        '<p class="keys">keys: / filter · j k next/previous clip · ← → previous/next page · '
        'hover or focus a card to play its preview</p>',
        # Without JavaScript: a plain list (not parsed into the DOM when scripts run).
        "<noscript><h2>Clips</h2><ul>",
    ]
    for c in entries:
        if c["st"] == "ok":
            parts.append(f'<li><a href="{e(c["p"], quote=True)}">{e(c["n"])}</a> — {e(c["s"])}</li>')
        else:
            parts.append(f'<li class="bad">{e(c["s"])}: {e(c["e"])}</li>')
    parts += [
        "</ul></noscript>",
        f'<script id="clips" type="application/json">{_json_script(entries)}</script>',
        f"<script>{_INDEX_JS % {'page': int(page_size)}}</script>",
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


# --- clip page -------------------------------------------------------------------------

_PAGE_CSS = """
*{box-sizing:border-box}
body{font:14px/1.45 system-ui,sans-serif;margin:0;padding:1em 1.5em;background:#f6f5f1;color:#222}
nav.clips{display:flex;gap:1em;align-items:baseline;flex-wrap:wrap;margin-bottom:.6em}
nav.clips a{text-decoration:none}nav.clips .up{font-weight:600}
nav.clips .none{color:#aaa}
h1{font-size:1.5em;margin:.1em 0 .1em;word-break:break-all}
h2{font-size:1.1em;margin:1.4em 0 .5em;border-bottom:1px solid #ddd}
.src{color:#555;margin:0}.src code{word-break:break-all}
.meta{color:#555}
.top{display:flex;gap:1.2em;flex-wrap:wrap;align-items:flex-start;margin-top:.8em}
.top figure{margin:0}.top figcaption{color:#666;font-size:.85em}
.sheet{overflow-x:auto;background:#fff;border:1px solid #ddd;padding:4px}
.sheet img{display:block;max-width:none}
table.kf{border-collapse:collapse;background:#fff}
table.kf th,table.kf td{border:1px solid #ddd;padding:.2em .7em;text-align:right}
table.kf td.card{text-align:center}
ul.warnings li{color:#8a5300}
pre.json{background:#fff;border:1px solid #ddd;padding:.6em;overflow:auto;max-height:40em;font-size:12px}
.keys{color:#777;font-size:.85em}
.bad{color:#b00020}
"""

_PAGE_JS = r"""
document.addEventListener('keydown', function (e) {
  if (e.altKey || e.ctrlKey || e.metaKey) return;
  var t = e.target;
  if (t && (t.tagName === 'INPUT' || t.tagName === 'TEXTAREA' || t.isContentEditable)) return;
  var rel = {ArrowLeft: 'prev', k: 'prev', ArrowRight: 'next', j: 'next', u: 'index', Escape: 'index'}[e.key];
  var a = rel && document.querySelector('nav.clips a[rel="' + rel + '"]');
  if (a) { e.preventDefault(); location.href = a.href; }
});
"""


def _fmt_time(t) -> str:
    return f"{float(t):.3f}"


def render_clip_page(rec: dict, sidecar: dict | None, *, page: str, prev: dict | None = None,
                     next: dict | None = None, title: str = "archive", sidecar_text: str | None = None,
                     sidecar_error: str | None = None, key: str | None = None) -> str:
    """The page of one ok clip (pure). ``page``: its path relative to OUT (``clip_page_path``).

    ``prev``/``next``: the neighbouring records in :func:`gallery_order` (None at
    the ends); ``sidecar``: the parsed sidecar JSON (``sidecar_text`` its text as
    written, shown verbatim), or None with ``sidecar_error`` saying why. ``key``
    (from :func:`_page_key`) goes into a comment on the second line.
    """
    e = html.escape
    here = posixpath.dirname(page)
    outputs = rec.get("outputs") or {}

    def link(path):
        return e(_href(path, here), quote=True)

    name = _name(rec)
    side = sidecar if isinstance(sidecar, dict) else {}
    fps = _num(side.get("fps", rec.get("fps")))
    frames = _num(side.get("frames", rec.get("frames")), int)
    dur = _num(side.get("duration_s", rec.get("duration_s")))
    keys = [int(k) for k in (side.get("keyframes") or rec.get("keyframes") or [])]
    times = side.get("times_s")
    if not isinstance(times, list) or len(times) != len(keys):
        times = [k / fps for k in keys] if fps else [None] * len(keys)
    picked = side.get("pick_order") or []
    on_card = set(int(k) for k in picked[:6]) if outputs.get("card") else set()
    warnings = list(side.get("warnings") or rec.get("warnings") or [])
    index_href = _href(INDEX, here)

    nav = [f'<nav class="clips" aria-label="clips">']
    for rel, other, label in (("prev", prev, "←"), ("index", None, "index"), ("next", next, "→")):
        if rel == "index":
            nav.append(f'<a rel="index" class="up" href="{e(index_href, quote=True)}">↑ {e(title)} index</a>')
        elif other is not None:
            target = clip_page_path(other)
            text = f"← {_name(other)}" if rel == "prev" else f"{_name(other)} →"
            nav.append(f'<a rel="{rel}" href="{link(target)}">{e(text)}</a>')
        else:
            nav.append(f'<span class="none">{"← first clip" if rel == "prev" else "last clip →"}</span>')
    nav.append("</nav>")

    meta = []
    if frames is not None:
        meta.append(f"{frames} frames")
    if fps:
        meta.append(f"{fps:g} fps")
    if dur is not None:
        meta.append(f"{dur:.2f} s")
    meta.append(f"{len(keys)} keyframes")
    params = side.get("params") or {}
    if params.get("method"):
        meta.append(f"method {params['method']}")
    if isinstance(side.get("camera"), dict) and side["camera"].get("mode"):
        meta.append(f"view {side['camera']['mode']}")

    parts = [
        "<!DOCTYPE html>",
        *([f"<!-- {_KEY_TAG}{key} -->"] if key else []),
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{e(name)} — {e(title)}</title>",
        f"<style>{_PAGE_CSS}</style></head><body>",
        *nav,
        f"<h1>{e(name)}</h1>",
        f'<p class="src">source <code>{e(str(rec.get("source", "")))}</code>'
        + (f' · skeleton <code>{e(str(rec["skeleton"]))}</code>' if rec.get("skeleton") else "")
        + "</p>",
        f'<p class="meta">{e(" · ".join(meta))}</p>',
        '<div class="top">',
    ]
    if outputs.get("preview") or outputs.get("card"):
        still = outputs.get("card") or outputs.get("thumb") or outputs["sheet"]
        parts.append("<figure>")
        if outputs.get("preview"):
            # The browser picks the still image for users who prefer reduced motion.
            parts.append(f'<picture><source srcset="{link(still)}" media="(prefers-reduced-motion: reduce)">'
                         f'<img class="preview" src="{link(outputs["preview"])}" alt="{e(name, quote=True)}: '
                         f'animated preview"></picture><figcaption>preview (loops)</figcaption>')
        else:
            parts.append(f'<img class="card-img" src="{link(still)}" alt="{e(name, quote=True)}">')
        parts.append("</figure>")
    parts.append("<section><h2>Keyframes</h2>")
    if keys:
        parts.append('<table class="kf"><thead><tr><th>#</th><th>frame</th><th>time (s)</th>'
                     + ("<th>on card</th>" if on_card else "") + "</tr></thead><tbody>")
        for i, (k, t) in enumerate(zip(keys, times)):
            cell = f'<td class="card">{"●" if k in on_card else ""}</td>' if on_card else ""
            parts.append(f"<tr><td>{i + 1}</td><td>{k}</td><td>{'' if t is None else _fmt_time(t)}</td>{cell}</tr>")
        parts.append("</tbody></table>")
    else:
        parts.append("<p>No keyframes recorded.</p>")
    parts.append("</section></div>")
    parts.append("<h2>Sheet</h2>")
    parts.append(f'<div class="sheet"><a href="{link(outputs["sheet"])}"><img src="{link(outputs["sheet"])}" '
                 f'alt="{e(name, quote=True)}: contact sheet"></a></div>')
    parts.append(f"<h2>Warnings ({len(warnings)})</h2>")
    if warnings:
        parts.append('<ul class="warnings">' + "".join(f"<li>{e(str(w))}</li>" for w in warnings) + "</ul>")
    else:
        parts.append("<p>None.</p>")
    parts.append("<h2>Files</h2><ul class=\"files\">")
    for key, label in (("sheet", "contact sheet"), ("json", "sidecar JSON"), ("card", "card image"),
                       ("preview", "animated preview"), ("thumb", "thumbnail")):
        if outputs.get(key):
            parts.append(f'<li>{label}: <a href="{link(outputs[key])}">{e(posixpath.basename(outputs[key]))}</a></li>')
    parts.append("</ul>")
    parts.append("<h2>Sidecar JSON</h2>")
    if sidecar_text is not None:
        parts.append(f'<details open><summary>{e(posixpath.basename(outputs.get("json", "")))}</summary>'
                     f'<pre class="json">{e(sidecar_text)}</pre></details>')
    else:
        parts.append(f'<p class="bad">{e(sidecar_error or "sidecar not available")}</p>')
    parts.append('<p class="keys">keys: ← or k previous clip · → or j next clip · u or Esc index</p>')
    parts.append(f"<script>{_PAGE_JS}</script></body></html>")
    return "\n".join(parts) + "\n"


# --- writing -------------------------------------------------------------------------

def _png_size(path: Path) -> tuple[int, int] | None:
    """Width and height from a PNG's IHDR (24 bytes read), else None."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(24)
    except OSError:
        return None
    if len(head) == 24 and head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return None


def _read_sidecar(out: Path, rec: dict) -> tuple[dict | None, str | None, str | None]:
    rel = (rec.get("outputs") or {}).get("json")
    if not rel:
        return None, None, "no sidecar recorded for this clip"
    try:
        text = (out / rel).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        return None, None, f"{rel}: cannot read ({getattr(exc, 'strerror', None) or exc})"
    try:
        data = json.loads(text)
    except ValueError as exc:
        return None, text, f"{rel}: not valid JSON ({exc})"
    return data, text, None


_KEY_TAG = "kaihara-kf gallery page "
# What a clip page shows of its record; the rest (seconds, worker, status ok/skipped) is not on it.
_PAGE_FIELDS = ("source", "skeleton", "hash", "clip", "frames", "fps", "duration_s", "keyframes", "warnings",
                "outputs")


def _page_key(rec: dict, prev: dict | None, next: dict | None, title: str) -> str:
    """sha256 of everything a clip page is made from; the sidecar is fixed by the record's hash."""
    import hashlib

    def near(r):
        return None if r is None else [_name(r), clip_page_path(r)]

    parts = [GALLERY_FORMAT, {k: rec.get(k) for k in _PAGE_FIELDS}, near(prev), near(next), title]
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def _has_key(path: Path, key: str) -> bool:
    """Whether the page on disk was made from ``key`` (reads its first 200 bytes)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(200)
    except OSError:
        return False
    return f"<!-- {_KEY_TAG}{key} -->".encode() in head


def write_gallery(out_dir: str | PathLike, records: Iterable[dict], *, title: str | None = None,
                  scene: str | None = None, version: str | None = None) -> Path:
    """Write ``OUT/index.html`` and a page beside every ok clip's sheet; return the index path.

    ``records``: the manifest records (dicts as in ``OUT/manifest.jsonl``); sidecars
    are read from ``OUT/<outputs.json>``. ``title`` defaults to OUT's folder name.
    """
    out = Path(out_dir)
    records = [r for r in records if isinstance(r, dict) and isinstance(r.get("source"), str)]
    title = title or out.resolve().name or "archive"
    ok = [r for r in gallery_order(records) if _is_ok(r)]
    for i, rec in enumerate(ok):
        page = clip_page_path(rec)
        prev, nxt = (ok[i - 1] if i else None), (ok[i + 1] if i + 1 < len(ok) else None)
        key = _page_key(rec, prev, nxt, title)
        if _has_key(out / page, key):
            continue  # made from the same record, neighbours and title: nothing to rewrite
        sidecar, text, err = _read_sidecar(out, rec)
        atomic_write_text(out / page, render_clip_page(rec, sidecar, page=page, prev=prev, next=nxt, title=title,
                                                       sidecar_text=text, sidecar_error=err, key=key))
    sizes = {}
    for rec in ok:
        img = rec["outputs"].get("card")
        if img:
            size = _png_size(out / img)
            if size:
                sizes[img] = size
    index = out / INDEX
    atomic_write_text(index, render_index(records, title=title, scene=scene, version=version, sizes=sizes))
    return index
