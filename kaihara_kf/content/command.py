"""``kaihara-kf search OUT --like CLIP [--tag T ...] [--json]``: query an archive by example.

:func:`add_search` declares the command's arguments and :func:`run_search` runs it;
``cli.py`` registers both. :func:`open_archive_index` is the archive's search index:
the saved one beside the manifest when it is current, else built from the manifest
(and saved, when OUT is writable).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_search", "run_search", "open_archive_index"]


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


def add_search(sub) -> None:
    """The ``search`` subcommand's arguments (``sub``: argparse subparsers)."""
    from .tags import TAG_NAMES

    p = sub.add_parser("search", help="rank an archive's clips by similarity to one of them, filtered by tags",
                       description="Rank the clips of an archive run's output folder by how alike their "
                                   "motion is to one clip's (the clip itself left out), keeping only clips "
                                   "with every --tag given. Without --like: list the clips with the tags.")
    p.add_argument("out", metavar="OUT", help="the output folder of an archive run (holds manifest.jsonl)")
    p.add_argument("--like", metavar="CLIP", help="a clip of the archive: its path under the archived folder "
                                                  "(e.g. subjects/02/02_01.amc) or its name when unique")
    p.add_argument("--tag", action="append", default=[], metavar="|".join(TAG_NAMES),
                   help="keep clips that have this tag (repeat for several: all must hold)")
    p.add_argument("--limit", type=_count, default=10, metavar="N", help="at most N clips (default 10)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text[:40]}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def run_search(args) -> int:
    """Run ``search``; one result line per clip (or one JSON object). Exit status 0."""
    from .search import rank, tag_mask

    tags = [t.strip().lower().replace("-", "_") for t in args.tag]
    tag_mask(tags)  # an unknown tag is a usage error before the archive is read
    index = open_archive_index(args.out)
    like = index.find(args.like) if args.like is not None else None
    hits = rank(index, like, tags=tags, limit=args.limit)
    if args.json:
        query = None
        if like is not None:
            query = {"source": index.keys[like], "clip": index.names[like], "tags": index.tag_names(like),
                     **index.measure(like)}
        print(json.dumps({"like": query, "tags": tags, "searched": len(index), "results": [h.to_dict() for h in hits]}))
        return 0
    out = sys.stdout
    if like is not None:
        print(f"clips like {index.keys[like]} ({_summary(index.tag_names(like), index.measure(like))})", file=out)
    if not hits:
        print(f"no clip{' with ' + ', '.join(tags) if tags else ''} among {len(index)} searchable clips", file=out)
    width = max((len(h.key) for h in hits), default=0)
    for h in hits:
        dist = f"{h.distance:6.3f}  " if like is not None else ""
        print(f"{h.rank:4d}  {dist}{h.key:<{width}}  {_summary(h.tags, h.measures)}", file=out)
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
