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
    The sheet (scaled down to the page's width, a link to the full size), the
    preview, the keyframe table (number, frame, time; which ones are on the card,
    as the sidecar's ``"card": {"frames": [...]}`` says), warnings, the sidecar
    JSON, source and skeleton paths and the files; links to the index and to the
    previous and next clip in name order (keys ``←``/``k``, ``→``/``j``, ``u`` or
    ``Esc`` for the index).

This module decides what the pages show; the HTML is in
``kaihara_kf/templates/gallery/`` and the CSS and JavaScript in
``kaihara_kf/static/``, inlined into each page (:mod:`kaihara_kf.templates`).
Everything is relative links to local files: no server, no external URL, no
fetch (a ``file://`` page may not read its neighbours). Every name and message
is escaped (the templates autoescape HTML text and attributes; JSON inside
``<script>`` has ``<``, ``>``, ``&`` and ``'`` as ``\\u`` escapes; hrefs are
percent-encoded). Files are written atomically. Each clip page carries a key
(sha256 of what it shows: the record's fields, its neighbours, the title, the
templates) in a comment on its second line; a page whose key is unchanged is
neither rebuilt nor rewritten, so a rerun over an unchanged archive of thousands
of clips reads 200 bytes per clip.
"""

from __future__ import annotations

import json
import math
import posixpath
from collections.abc import Iterable
from os import PathLike
from pathlib import Path
from urllib.parse import quote

from .. import templates
from ..io.fsutil import atomic_write_text

__all__ = ["INDEX", "write_gallery", "render_index", "render_clip_page", "index_entries", "clip_page_path",
           "gallery_order", "card_frames", "PAGE_SIZE", "SORT_KEYS"]

INDEX = "index.html"
#: Bumped when what a page shows of its record changes (part of every clip page's key, with
#: the templates' and static files' own fingerprint, so an edit to those rebuilds the pages).
GALLERY_FORMAT = 2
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
            entry.update(p=_href(clip_page_path(rec) or ""), i=_href(img), sh=_href(outputs["sheet"]),
                         j=_href(outputs["json"]) if outputs.get("json") else None,
                         v=_href(outputs["preview"]) if outputs.get("preview") else None)
            if img in sizes:
                entry["iw"], entry["ih"] = sizes[img]
        else:
            entry["e"] = " ".join(str(rec.get("error") or "failed (no message recorded)").split())
        out.append(entry)
    return out


# --- index page ------------------------------------------------------------------------

#: The index's sort keys, in the order of its buttons (``static/gallery-index.js`` knows them too).
SORT_KEYS = ("name", "duration", "frames", "keyframes", "status")


def render_index(records: Iterable[dict], *, title: str = "archive", scene: str | None = None,
                 version: str | None = None, sizes: dict | None = None, page_size: int = PAGE_SIZE) -> str:
    """The index page for manifest ``records`` (pure; see the module docstring)."""
    entries = index_entries(records, sizes)
    n_ok = sum(1 for c in entries if c["st"] == "ok")
    folders: dict[str, int] = {}
    for c in entries:
        folders[c["d"]] = folders.get(c["d"], 0) + 1
    about = [text for text, given in ((f"scene {scene}", scene), (f"kaihara-kf {version}", version)) if given]
    return templates.render("gallery/index.html", title=title, entries=entries, n_ok=n_ok,
                            n_failed=len(entries) - n_ok, about=about, folders=sorted(folders.items()),
                            sort_keys=SORT_KEYS, page_size=int(page_size))


# --- clip page -------------------------------------------------------------------------

def card_frames(sidecar: dict | None) -> set[int]:
    """The frames on the clip's card, from its sidecar's ``"card": {"frames": [...]}``.

    The render stage decides which keyframes the card shows and writes them there;
    an older sidecar without the key gives an empty set (no marks), never a guess.
    """
    card = sidecar.get("card") if isinstance(sidecar, dict) else None
    frames = card.get("frames") if isinstance(card, dict) else None
    if not isinstance(frames, list):
        return set()
    return {f for f in frames if isinstance(f, int) and not isinstance(f, bool)}


def _clip_meta(side: dict, frames, fps, dur, n_keys: int) -> list[str]:
    meta = []
    if frames is not None:
        meta.append(f"{frames} frames")
    if fps:
        meta.append(f"{fps:g} fps")
    if dur is not None:
        meta.append(f"{dur:.2f} s")
    meta.append(f"{n_keys} keyframes")
    given = side.get("params")
    params = given if isinstance(given, dict) else {}
    if params.get("method"):
        meta.append(f"method {params['method']}")
    if isinstance(side.get("camera"), dict) and side["camera"].get("mode"):
        meta.append(f"view {side['camera']['mode']}")
    return meta


def _keyframe_rows(side: dict, rec: dict, fps, on_card: set[int]) -> list[dict]:
    """One row of the keyframe table per keyframe: number, frame, time (s), card mark."""
    keys = [int(k) for k in (side.get("keyframes") or rec.get("keyframes") or [])]
    times = side.get("times_s")
    if not isinstance(times, list) or len(times) != len(keys):
        times = [k / fps for k in keys] if fps else [None] * len(keys)
    return [{"n": i, "frame": k, "time": "" if _num(t) is None else f"{float(t):.3f}",
             "mark": "●" if k in on_card else ""} for i, (k, t) in enumerate(zip(keys, times), 1)]


_FILES = (("sheet", "contact sheet"), ("json", "sidecar JSON"), ("card", "card image"),
          ("preview", "animated preview"), ("thumb", "thumbnail"))


def render_clip_page(rec: dict, sidecar: dict | None, *, page: str, prev: dict | None = None,
                     next: dict | None = None, title: str = "archive", sidecar_text: str | None = None,
                     sidecar_error: str | None = None, key: str | None = None,
                     sheet_size: tuple[int, int] | None = None) -> str:
    """The page of one ok clip (pure). ``page``: its path relative to OUT (``clip_page_path``).

    ``prev``/``next``: the neighbouring records in :func:`gallery_order` (None at
    the ends); ``sidecar``: the parsed sidecar JSON (``sidecar_text`` its text as
    written, shown verbatim), or None with ``sidecar_error`` saying why. ``key``
    (from :func:`_page_key`) goes into a comment on the second line;
    ``sheet_size``: the sheet's (width, height), for its ``<img>``.
    """
    here = posixpath.dirname(page)
    outputs = rec.get("outputs") or {}

    def link(path):
        return _href(path, here)

    def near(other):
        return None if other is None else {"name": _name(other), "href": link(clip_page_path(other))}

    side = sidecar if isinstance(sidecar, dict) else {}
    fps = _num(side.get("fps", rec.get("fps")))
    on_card = card_frames(side) if outputs.get("card") else set()
    rows = _keyframe_rows(side, rec, fps, on_card)
    meta = _clip_meta(side, _num(side.get("frames", rec.get("frames")), int),
                      fps, _num(side.get("duration_s", rec.get("duration_s"))), len(rows))
    still = outputs.get("card") or outputs.get("thumb") or outputs["sheet"]
    return templates.render(
        "gallery/clip.html", page_key=f"{_KEY_TAG}{key}" if key else None,
        name=_name(rec), title=title, prev=near(prev), next=near(next), index_href=link(INDEX),
        source=str(rec.get("source", "")), skeleton=str(rec["skeleton"]) if rec.get("skeleton") else None,
        meta=meta, keyframes=rows, on_card=bool(on_card),
        preview=link(outputs["preview"]) if outputs.get("preview") else None,
        card=bool(outputs.get("card")), still=link(still),
        sheet={"href": link(outputs["sheet"]), "size": sheet_size},
        warnings=[str(w) for w in (side.get("warnings") or rec.get("warnings") or [])],
        files=[{"label": label, "href": link(outputs[k]), "name": posixpath.basename(outputs[k])}
               for k, label in _FILES if outputs.get(k)],
        sidecar_name=posixpath.basename(outputs.get("json", "")), sidecar_text=sidecar_text,
        sidecar_error=sidecar_error or "sidecar not available")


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

    parts = [GALLERY_FORMAT, templates.fingerprint(), {k: rec.get(k) for k in _PAGE_FIELDS}, near(prev),
             near(next), title]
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
        assert page is not None  # every record here is ok, and an ok record has a page
        prev, nxt = (ok[i - 1] if i else None), (ok[i + 1] if i + 1 < len(ok) else None)
        key = _page_key(rec, prev, nxt, title)
        if _has_key(out / page, key):
            continue  # made from the same record, neighbours and title: nothing to rewrite
        sidecar, text, err = _read_sidecar(out, rec)
        atomic_write_text(out / page, render_clip_page(rec, sidecar, page=page, prev=prev, next=nxt, title=title,
                                                       sidecar_text=text, sidecar_error=err, key=key,
                                                       sheet_size=_png_size(out / rec["outputs"]["sheet"])))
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
