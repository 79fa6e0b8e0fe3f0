"""The ``search`` command: an archive's clips ranked by similarity to one of them, filtered by tags.

``cli.py`` adds the command with :func:`add_search_arguments` and calls :func:`run_search`.
:func:`open_archive_index` is the archive's search index: the saved one beside the
manifest when it is current, else built from the manifest (and saved, when OUT is
writable).
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["add_search_arguments", "run_search", "open_archive_index"]


def add_search_arguments(p) -> None:
    """The command's arguments on parser ``p``: OUT, --like, --tag, --limit, --json."""
    from ..options import check_option, option, positive_int  # --like and --tag: the table's search options

    p.add_argument("out", metavar="OUT", help="the output folder of an archive run (holds manifest.jsonl)")
    like, tag = option("like"), option("tag")
    p.add_argument(like.flag, dest="like", metavar=like.metavar, help=like.help_text())
    p.add_argument(tag.flag, dest="tag", action="append", default=[], metavar="|".join(tag.allowed() or ()),
                   type=lambda text: check_option("tag", text.replace("-", "_")), help=tag.help_text())
    p.add_argument("--limit", type=positive_int, default=10, metavar="N", help="at most N clips (default 10)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def open_archive_index(out):
    """The :class:`~kaihara_kf.content.search.SearchIndex` of an archive's output folder ``out``."""
    from ..archive.manifest import MANIFEST
    from ..errors import OutputError, UsageError
    from .search import INDEX_FILE, build_index, load_index, manifest_stamp, save_index

    out = Path(out)
    manifest = out / MANIFEST
    if not manifest.is_file():
        raise UsageError(f"{out}: no {MANIFEST}: give the output folder of an archive run")
    stamp = manifest_stamp(manifest)
    index = load_index(out / INDEX_FILE, stamp)
    if index is None:
        index = build_index(_manifest_entries(manifest))
        try:
            save_index(out / INDEX_FILE, index, stamp)
        except OutputError:
            pass  # a read-only archive is searched from its manifest each time
    return index


def _manifest_entries(manifest: Path):
    """Manifest lines as dicts; a torn or foreign line is skipped, as the archive's own reader does."""
    with open(manifest, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict) and rec.get("status") in ("ok", "skipped"):
                yield rec


def run_search(out, *, like: str | None = None, tags=(), limit: int | None = 10, as_json: bool = False) -> int:
    """Run ``search`` on the archive output folder ``out``: one line per clip (or one JSON object)
    on stdout. Exit status 0; a clip or tag that is not there is a :class:`UsageError`."""
    from .search import rank, tag_mask

    tags = list(dict.fromkeys(tags))
    tag_mask(tags)  # an unknown tag fails before the archive is read
    index = open_archive_index(out)
    at = index.find(like) if like is not None else None
    hits = rank(index, at, tags=tags, limit=limit)
    if as_json:
        query = None
        if at is not None:
            query = {"source": index.keys[at], "clip": index.names[at], "tags": index.tag_names(at),
                     **index.measure(at)}
        print(json.dumps({"like": query, "tags": tags, "searched": len(index), "results": [h.to_dict() for h in hits]}))
        return 0
    if at is not None:
        print(f"clips like {index.keys[at]} ({_summary(index.tag_names(at), index.measure(at))})")
    if not hits:
        print(f"no clip{' with ' + ', '.join(tags) if tags else ''} among {len(index)} searchable clips")
    width = max((len(h.key) for h in hits), default=0)
    for h in hits:
        dist = f"{h.distance:6.3f}  " if at is not None else ""
        print(f"{h.rank:4d}  {dist}{h.key:<{width}}  {_summary(h.tags, h.measures)}")
    return 0


def _summary(tags, measures) -> str:
    bits = [" ".join(tags) or "-"]
    if measures.get("duration_s") is not None:
        bits.append(f"{measures['duration_s']:.1f} s")
    if measures.get("distance_m") is not None:
        bits.append(f"{measures['distance_m']:.1f} m")
    if measures.get("steps"):
        bits.append(f"{measures['steps']} steps")
    if measures.get("turn_deg") is not None:
        bits.append(f"turns {measures['turn_deg']:.0f}°")
    return ", ".join(bits)
