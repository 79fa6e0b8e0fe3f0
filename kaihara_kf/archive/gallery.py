"""The archive's static gallery: ``index.html`` and one page per clip, opened from disk.

:func:`write_gallery` takes the records of ``OUT/manifest.jsonl`` (as
:mod:`kaihara_kf.archive` writes them) and writes

``OUT/index.html``
    Cards for every clip — the card image (``outputs["card"]``, else the
    thumbnail, else the sheet), name, folder, frames, duration, keyframes,
    warnings, content tags — and, for a failed clip, its one-line message. Sort by
    name, duration, frames, keyframes, status, steps, distance or turns; filter by
    text, by folder and by content tags (several at once: a clip must have them all;
    each tag shows how many of the clips the other filters leave have it); show all,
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
    ``Esc`` for the index); the clip's tags and measures, and its five most similar
    clips (:mod:`kaihara_kf.content.search`) with their cards.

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

import numpy as np

from .. import templates
from ..content import MEASURES, TAG_NAMES, TAGS, is_current
from ..io.fsutil import atomic_write_text

__all__ = ["INDEX", "write_gallery", "render_index", "render_clip_page", "index_entries", "clip_page_path",
           "gallery_order", "card_frames", "similar_clips", "LocalFolder", "PAGE_SIZE", "SORT_KEYS", "SIMILAR"]

INDEX = "index.html"
#: Bumped when what a page shows of its record changes (part of every clip page's key, with
#: the templates' and static files' own fingerprint, so an edit to those rebuilds the pages).
GALLERY_FORMAT = 3  # 3: tags, measures and similar clips
#: Cards per page of the index.
PAGE_SIZE = 48
#: Similar clips listed on a clip page.
SIMILAR = 5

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
        content = rec.get("content")
        if ok and is_current(content):
            entry.update(_content_entry(content))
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


def _content_entry(content: dict) -> dict:
    """A card's content fields: ``t`` the tags as bits of :data:`TAG_NAMES` (compact: thousands of
    cards), ``sp`` steps, ``di`` distance (m), ``tu`` turn (degrees)."""
    have = set(content.get("tags") or ())
    return {"t": sum(1 << i for i, name in enumerate(TAG_NAMES) if name in have),
            "sp": _num(content.get("steps"), int), "di": _num(content.get("distance_m")),
            "tu": _num(content.get("turn_deg"))}


# --- index page ------------------------------------------------------------------------

#: The index's sort keys, in the order of its buttons (``static/gallery-index.js`` reads them
#: from the buttons; the numbers it sorts by are named in its NUM table).
SORT_KEYS = ("name", "duration", "frames", "keyframes", "status", "steps", "distance", "turns")


def render_index(records: Iterable[dict], *, title: str = "archive", scene: str | None = None,
                 version: str | None = None, sizes: dict | None = None, page_size: int = PAGE_SIZE) -> str:
    """The index page for manifest ``records`` (pure; see the module docstring)."""
    entries = index_entries(records, sizes)
    n_ok = sum(1 for c in entries if c["st"] == "ok")
    folders: dict[str, int] = {}
    for c in entries:
        folders[c["d"]] = folders.get(c["d"], 0) + 1
    about = [text for text, given in ((f"scene {scene}", scene), (f"kaihara-kf {version}", version)) if given]
    tags = [{"name": t.name, "label": t.label, "bit": 1 << i, "definition": t.describe(),
             "count": sum(1 for c in entries if c.get("t", 0) & (1 << i))} for i, t in enumerate(TAGS)]
    return templates.render("gallery/index.html", title=title, entries=entries, n_ok=n_ok,
                            n_failed=len(entries) - n_ok, about=about, folders=sorted(folders.items()),
                            sort_keys=SORT_KEYS, page_size=int(page_size), tags=tags,
                            n_tagged=sum(1 for c in entries if "t" in c))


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


#: How a clip page names each measure and formats its value.
_MEASURE_TEXT = {
    "duration_s": ("duration", "{:.2f} s"), "distance_m": ("distance travelled", "{:.2f} m"),
    "steps": ("steps", "{:d}"), "flights": ("flights", "{:d}"), "turn_deg": ("facing change", "{:.0f}°"),
    "flight_s": ("airborne", "{:.2f} s"), "crouch_s": ("crouching", "{:.2f} s"),
    "hand_floor_s": ("hand on the floor", "{:.2f} s"), "floor_s": ("on the floor", "{:.2f} s"),
    "hands_up_s": ("hands above the head", "{:.2f} s"), "still_s": ("still", "{:.2f} s"),
}


def _content_view(content) -> dict | None:
    """The tags (label, definition) and measures (label, text) a clip page shows, or None."""
    if not is_current(content):
        return None
    have = set(content.get("tags") or ())
    measures = []
    for name in MEASURES:
        value = _num(content.get(name), int if name in ("steps", "flights") else float)
        if name.endswith("_s") and name != "duration_s" and not value:
            continue  # seconds in a state the clip is never in: no line
        if value is not None:
            label, fmt = _MEASURE_TEXT[name]
            measures.append({"label": label, "text": fmt.format(value)})
    return {"tags": [{"name": t.name, "label": t.label, "definition": t.describe()} for t in TAGS if t.name in have],
            "measures": measures}


def _similar_view(similar, here: str) -> list[dict]:
    """The similar clips' cards: name, page, image, distance and tags, links relative to ``here``."""
    labels = {t.name: t.label for t in TAGS}
    out = []
    for other, distance in similar or ():
        outputs = other.get("outputs") or {}
        img = outputs.get("card") or outputs.get("thumb") or outputs["sheet"]
        tags = (other.get("content") or {}).get("tags") or []
        out.append({"name": _name(other), "source": str(other.get("source", "")),
                    "href": _href(clip_page_path(other) or "", here), "img": _href(img, here),
                    "distance": f"{distance:.3f}", "tags": " · ".join(labels.get(t, t) for t in tags)})
    return out


_FILES = (("sheet", "contact sheet"), ("json", "sidecar JSON"), ("card", "card image"),
          ("preview", "animated preview"), ("thumb", "thumbnail"))


def render_clip_page(rec: dict, sidecar: dict | None, *, page: str, prev: dict | None = None,
                     next: dict | None = None, title: str = "archive", sidecar_text: str | None = None,
                     sidecar_error: str | None = None, key: str | None = None,
                     sheet_size: tuple[int, int] | None = None, similar=None) -> str:
    """The page of one ok clip (pure). ``page``: its path relative to OUT (``clip_page_path``).

    ``prev``/``next``: the neighbouring records in :func:`gallery_order` (None at
    the ends); ``sidecar``: the parsed sidecar JSON (``sidecar_text`` its text as
    written, shown verbatim), or None with ``sidecar_error`` saying why. ``key``
    (from :func:`_page_key`) goes into a comment on the second line;
    ``sheet_size``: the sheet's (width, height), for its ``<img>``; ``similar``: the
    most similar clips, nearest first, as ``(record, distance)`` (:func:`similar_clips`).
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
        sidecar_error=sidecar_error or "sidecar not available",
        content=_content_view(rec.get("content") or side.get("content")), similar=_similar_view(similar, here))


# --- writing -------------------------------------------------------------------------

def _png_size(head: bytes | None) -> tuple[int, int] | None:
    """Width and height from a PNG's first 24 bytes (its IHDR), else None."""
    if head and len(head) >= 24 and head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    return None


def _read_sidecar(rel: str | None, got) -> tuple[dict | None, str | None, str | None]:
    """``got``: the sidecar's text, or the exception reading it raised."""
    if not rel:
        return None, None, "no sidecar recorded for this clip"
    if not isinstance(got, str):
        why = (getattr(got, "strerror", None) or got) if got is not None else "missing"
        return None, None, f"{rel}: cannot read ({why})"
    try:
        data = json.loads(got)
    except ValueError as exc:
        return None, got, f"{rel}: not valid JSON ({exc})"
    return data, got, None


class LocalFolder:
    """OUT on disk, as :func:`write_gallery` reads and writes it (object storage has its twin,
    :class:`kaihara_kf.archive.objects.ObjectFolder`)."""

    def __init__(self, out: Path):
        self.out = out

    def heads(self, rels, n: int) -> dict:
        got: dict[str, bytes | None] = {}
        for rel in rels:
            try:
                with open(self.out / rel, "rb") as fh:
                    got[rel] = fh.read(n)
            except OSError:
                got[rel] = None
        return got

    def texts(self, rels) -> dict:
        got = {}
        for rel in rels:
            try:
                got[rel] = (self.out / rel).read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                got[rel] = exc
        return got

    def write_text(self, rel: str, text: str) -> None:
        atomic_write_text(self.out / rel, text)

    def where(self, rel: str) -> Path:
        return self.out / rel

    @property
    def name(self) -> str:
        return self.out.resolve().name


_KEY_TAG = "kaihara-kf gallery page "
# What a clip page shows of its record; the rest (seconds, worker, status ok/skipped) is not on it.
_PAGE_FIELDS = ("source", "skeleton", "hash", "clip", "frames", "fps", "duration_s", "keyframes", "warnings",
                "outputs")


def _page_key(rec: dict, prev: dict | None, next: dict | None, title: str, similar=()) -> str:
    """sha256 of everything a clip page is made from; the sidecar is fixed by the record's hash
    (and its content by the record's)."""
    import hashlib

    def near(r):
        return None if r is None else [_name(r), clip_page_path(r)]

    shown = [[near(r), (r.get("outputs") or {}).get("card"), (r.get("content") or {}).get("tags"), f"{d:.3f}"]
             for r, d in similar]
    # The content as the page shows it: its descriptor changes only with its format (the neighbours
    # it finds are in ``shown``); it also changes the sidecar text shown, which the hash does not cover.
    given = rec.get("content")
    content = given if isinstance(given, dict) else {}
    shows = {k: v for k, v in content.items() if k != "descriptor"}
    parts = [GALLERY_FORMAT, templates.fingerprint(), {k: rec.get(k) for k in _PAGE_FIELDS}, near(prev),
             near(next), title, shown, shows]
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


#: Every clip's similar clips as last computed (for the next run's update), in OUT.
SIMILAR_CACHE = ".similar-clips.npz"


def similar_clips(records: list[dict], k: int = SIMILAR, *, cache: Path | None = None
                  ) -> dict[str, list[tuple[dict, float]]]:
    """Each ok clip's ``k`` most similar other clips, nearest first: ``{source: [(record, distance)]}``.

    Clips without current content (failed, or made before tags existed) are neither listed
    nor given any. All pairs in one blockwise pass (:func:`kaihara_kf.content.search.nearest_all`);
    with ``cache`` (a file), only the clips that changed since the last call are compared
    with every other, and the answer is kept there for the next call.
    """
    from ..content.search import build_index, load_neighbours, nearest_all, save_neighbours

    index = build_index(r for r in records if _is_ok(r))
    if len(index) < 2:
        return {}
    by_source = {r["source"]: r for r in records}
    previous = load_neighbours(cache) if cache is not None else None
    ids, dists = nearest_all(index, k=k, previous=previous)
    unchanged = (previous is not None and previous[0] == index.keys and previous[2].shape == ids.shape
                 and np.array_equal(previous[1], index.vectors))
    if cache is not None and not unchanged:
        save_neighbours(cache, index, ids, dists)
    return {key: [(by_source[index.keys[j]], float(d)) for j, d in zip(row_ids, row_d) if j >= 0]
            for key, row_ids, row_d in zip(index.keys, ids.tolist(), dists.tolist())}


def write_gallery(out_dir: str | PathLike | None, records: Iterable[dict], *, title: str | None = None,
                  scene: str | None = None, version: str | None = None, folder=None):
    """Write ``OUT/index.html`` and a page beside every ok clip's sheet; return the index's path.

    ``records``: the manifest records (dicts as in ``OUT/manifest.jsonl``); sidecars
    are read from ``OUT/<outputs.json>``. ``title`` defaults to OUT's folder name.
    ``folder``: where OUT is (default: the folder ``out_dir``, :class:`LocalFolder`); the
    archive passes :class:`kaihara_kf.archive.objects.ObjectFolder` for OUT in object
    storage, and the index's URL comes back. Reads go in batches (the pages' first 200
    bytes, then the sidecars and PNG headers of what is rebuilt), so a store is asked
    a few times, not once per file.
    """
    if folder is None:
        if out_dir is None:
            raise TypeError("write_gallery: give out_dir or folder")
        folder = LocalFolder(Path(out_dir))
    records = [r for r in records if isinstance(r, dict) and isinstance(r.get("source"), str)]
    title = title or folder.name or "archive"
    ok = [r for r in gallery_order(records) if _is_ok(r)]
    # OUT on disk keeps the similar clips for the next run's update; in a store they are recomputed.
    cache = folder.out / SIMILAR_CACHE if isinstance(folder, LocalFolder) else None
    similar = similar_clips(ok, cache=cache)
    pages = []
    for i, rec in enumerate(ok):
        prev, nxt = (ok[i - 1] if i else None), (ok[i + 1] if i + 1 < len(ok) else None)
        near = similar.get(rec["source"], [])
        page = clip_page_path(rec)
        assert page is not None  # every record here is ok, and an ok record has a page
        pages.append((rec, page, prev, nxt, _page_key(rec, prev, nxt, title, near), near))
    heads = folder.heads([page for _, page, *_ in pages], 200)
    # A page made from the same record, neighbours, similar clips and title: nothing to rewrite.
    stale = [p for p in pages if f"<!-- {_KEY_TAG}{p[4]} -->".encode() not in (heads.get(p[1]) or b"")]
    sidecars = folder.texts([rec["outputs"]["json"] for rec, *_ in stale if rec["outputs"].get("json")])
    pngs = folder.heads([rec["outputs"]["sheet"] for rec, *_ in stale]
                        + [rec["outputs"]["card"] for rec in ok if rec["outputs"].get("card")], 24)
    for rec, page, prev, nxt, key, near in stale:
        rel = rec["outputs"].get("json")
        sidecar, text, err = _read_sidecar(rel, sidecars.get(rel) if rel else None)
        folder.write_text(page, render_clip_page(rec, sidecar, page=page, prev=prev, next=nxt, title=title,
                                                 sidecar_text=text, sidecar_error=err, key=key,
                                                 sheet_size=_png_size(pngs.get(rec["outputs"]["sheet"])),
                                                 similar=near))
    sizes = {}
    for rec in ok:
        img = rec["outputs"].get("card")
        size = _png_size(pngs.get(img)) if img else None
        if size:
            sizes[img] = size
    folder.write_text(INDEX, render_index(records, title=title, scene=scene, version=version, sizes=sizes))
    return folder.where(INDEX)
