"""Ranking an archive's clips by similarity to one of them, filtered by tags.

An archive's clips are a :class:`SearchIndex`: their keys (the manifest's
``source``), names, descriptors (``(N, D) float32``), tags as a bit mask per clip
and the measures the gallery sorts by. Ranking is one matrix-vector product and a
partial sort, so 100,000 clips answer in milliseconds
(``benchmarks/bench_search.py``); the index is saved beside the manifest as one
``.npz`` (:data:`INDEX_FILE`) that loads in a few milliseconds more, and is rebuilt from
the manifest when it is missing or older.

This module imports numpy only.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..errors import UsageError
from .descriptor import DIMENSIONS
from .tags import MEASURES, TAG_NAMES

__all__ = ["INDEX_FILE", "SearchIndex", "Hit", "tag_mask", "rank", "nearest_all", "build_index", "save_index",
           "load_index", "manifest_stamp", "save_neighbours", "load_neighbours"]

#: The saved index, beside ``manifest.jsonl`` in an archive's OUT.
INDEX_FILE = "search-index.npz"
_FORMAT = 1

_TAG_BIT = {name: np.uint32(1 << i) for i, name in enumerate(TAG_NAMES)}


@dataclass(frozen=True, eq=False)
class SearchIndex:
    """The searchable clips of an archive.

    Attributes
    ----------
    keys : tuple[str, ...], (N,)
        Each clip's ``source`` (relative to SRC, '/'-separated): unique.
    names : tuple[str, ...], (N,)
        Clip names (file stems); not unique across folders.
    vectors : (N, D) float32
        Descriptors (:func:`kaihara_kf.content.descriptor.compute_descriptor`).
    tags : (N,) uint32
        Bit ``i`` set when the clip has ``TAG_NAMES[i]``.
    measures : (N, M) float32
        :data:`kaihara_kf.content.tags.MEASURES` per clip (NaN when unknown).
    """

    keys: tuple
    names: tuple
    vectors: np.ndarray
    tags: np.ndarray
    measures: np.ndarray

    def __len__(self) -> int:
        return len(self.keys)

    @cached_property
    def squared_norms(self) -> np.ndarray:
        """``(N,)`` float32 ``|x|²`` of each descriptor, computed once per index."""
        return np.einsum("nd,nd->n", self.vectors, self.vectors)

    def tag_names(self, i: int) -> list[str]:
        bits = int(self.tags[i])
        return [t for t in TAG_NAMES if bits & int(_TAG_BIT[t])]

    def measure(self, i: int) -> dict:
        return {m: (None if np.isnan(v) else (int(v) if m in ("steps", "flights") else float(v)))
                for m, v in zip(MEASURES, self.measures[i].tolist())}

    def find(self, like: str) -> int:
        """The index of the clip ``like`` names: its source, its source without the suffix, or its name
        when only one clip has it. :class:`UsageError` (``option="like"``) otherwise."""
        text = str(like).replace("\\", "/").strip() if like else ""
        while text.startswith("./"):
            text = text[2:]
        if not text:
            raise UsageError("no clip given to search by", option="like")
        try:
            return self.keys.index(text)  # a linear scan in C: faster than a dict built per query
        except ValueError:
            pass
        stem = [i for i, k in enumerate(self.keys) if k.rsplit(".", 1)[0] == text]
        if len(stem) == 1:
            return stem[0]
        named = stem or [i for i, n in enumerate(self.names) if n == text.rsplit("/", 1)[-1].rsplit(".", 1)[0]]
        if len(named) == 1:
            return named[0]
        if named:
            shown = ", ".join(self.keys[i] for i in named[:5]) + (" …" if len(named) > 5 else "")
            raise UsageError(f"'{like}' names {len(named)} clips in this archive ({shown}); give its path",
                             option="like")
        raise UsageError(f"no clip '{like}' with a descriptor in this archive ({len(self)} searchable clips); "
                         f"give a clip's path relative to the archived folder", option="like")


@dataclass(frozen=True)
class Hit:
    """One ranked clip: its position in the index, key, name, distance, tags and measures."""

    rank: int
    index: int
    key: str
    name: str
    distance: float
    tags: tuple
    measures: Mapping

    def to_dict(self) -> dict:
        return {"rank": self.rank, "source": self.key, "clip": self.name, "distance": round(self.distance, 5),
                "tags": list(self.tags), **self.measures}


def tag_mask(tags: Iterable[str]) -> np.uint32:
    """The bit mask of tag names; :class:`UsageError` (``option="tag"``) for an unknown one."""
    mask = 0
    for t in tags:
        name = str(t).strip().lower().replace("-", "_").replace(" ", "_")
        if name not in _TAG_BIT:
            raise UsageError(f"unknown tag '{str(t)[:40]}': use one of {', '.join(TAG_NAMES)}", option="tag")
        mask |= int(_TAG_BIT[name])
    return np.uint32(mask)


def _with_tags(index: SearchIndex, tags: Iterable[str]) -> np.ndarray:
    mask = tag_mask(tags)
    return (index.tags & mask) == mask


def rank(index: SearchIndex, like: int | None, *, tags: Iterable[str] = (), limit: int | None = 10) -> list[Hit]:
    """The clips most like clip ``like`` (an index position), nearest first, the clip itself excluded.

    ``tags``: only clips that have every one of them. ``like=None`` lists the clips
    with the tags in key order (distance 0). ``limit=None``: all of them.
    """
    keep = _with_tags(index, tags)
    if like is None:
        chosen = np.flatnonzero(keep)[: None if limit is None else limit]
        dist = np.zeros(chosen.size, dtype=np.float32)
    else:
        q = index.vectors[like]
        # |x - q|² = |x|² - 2 x·q + |q|²: one pass over the matrix
        d2 = index.squared_norms - 2.0 * (index.vectors @ q) + float(q @ q)
        keep[like] = False
        d2 = np.where(keep, d2, np.inf)
        n_keep = int(np.count_nonzero(keep))
        k = n_keep if limit is None else min(limit, n_keep)
        if k == 0:
            return []
        chosen = np.argpartition(d2, k - 1)[:k] if k < d2.size else np.arange(d2.size)
        chosen = chosen[np.lexsort((chosen, d2[chosen]))][:k]  # ties: index order, so runs agree
        dist = np.sqrt(np.maximum(d2[chosen], 0.0))
    return [Hit(rank=r + 1, index=int(i), key=index.keys[i], name=index.names[i], distance=float(d),
                tags=tuple(index.tag_names(int(i))), measures=index.measure(int(i)))
            for r, (i, d) in enumerate(zip(chosen.tolist(), dist.tolist()))]


def nearest_all(index: SearchIndex, k: int = 5, *, block: int = 512,
                previous: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every clip's ``k`` nearest other clips: ``(N, k)`` int64 positions (-1 where fewer) and
    ``(N, k)`` float32 distances, nearest first, computed in blocks of ``block`` rows
    (memory ``block × N``).

    previous : ``(keys, vectors, ids, dists)`` of an earlier call (:func:`load_neighbours`).
        A clip whose key and descriptor are unchanged and whose earlier neighbours all still
        stand keeps them, merged with the clips that are new or changed; only the others
        are compared with every clip. An unchanged archive costs O(N), one changed clip
        O(N) more, instead of O(N²) each time.
    """
    n = len(index)
    k_eff = max(0, min(k, n - 1))
    ids = np.full((n, k), -1, dtype=np.int64)
    dists = np.full((n, k), np.inf, dtype=np.float32)
    if k_eff == 0:
        return ids, dists
    x = index.vectors.astype(np.float32)
    sq = index.squared_norms
    full = np.ones(n, dtype=bool)
    if previous is not None:
        kept = _update_from(previous, index, x, sq, k, k_eff, block)
        if kept is not None:
            rows, kept_ids, kept_d = kept
            ids[rows, :k_eff], dists[rows, :k_eff] = kept_ids, kept_d
            full[rows] = False
    rows = np.flatnonzero(full)
    for lo in range(0, rows.size, block):
        r = rows[lo:lo + block]
        d2 = sq[r, None] - 2.0 * (x[r] @ x.T) + sq[None, :]
        d2[np.arange(r.size), r] = np.inf
        part = np.argpartition(d2, k_eff - 1, axis=1)[:, :k_eff]
        ids[r, :k_eff], dists[r, :k_eff] = _ordered(part, np.take_along_axis(d2, part, axis=1))
    return ids, dists


def _ordered(cand: np.ndarray, d2: np.ndarray, k: int | None = None):
    """Candidates sorted by squared distance (ties: position), the first ``k``; distances rooted."""
    order = np.lexsort((cand, d2), axis=1)[:, :k]
    return (np.take_along_axis(cand, order, axis=1),
            np.sqrt(np.maximum(np.take_along_axis(d2, order, axis=1), 0.0)).astype(np.float32))


def _update_from(previous, index: SearchIndex, x, sq, k: int, k_eff: int, block: int):
    """The rows whose earlier neighbours still stand, with those merged with the changed clips:
    ``(rows, ids, dists)``, or None when ``previous`` does not fit this index."""
    keys0, x0, ids0, d0 = previous
    if ids0.ndim != 2 or ids0.shape[1] != k or x0.ndim != 2 or x0.shape[1] != x.shape[1]:
        return None
    pos0 = {key: j for j, key in enumerate(keys0)}
    old = np.array([pos0.get(key, -1) for key in index.keys], dtype=np.int64)
    same = old >= 0
    same[same] = np.all(x0[old[same]] == x[same], axis=1)
    new_of_old = np.full(len(keys0) + 1, -1, dtype=np.int64)  # the last slot: an empty neighbour
    new_of_old[old[same]] = np.flatnonzero(same)
    new_of_old[-1] = -2
    neighbours = new_of_old[np.where(ids0[old[same]] >= 0, ids0[old[same]], len(keys0))]
    clean = np.all(neighbours != -1, axis=1)  # every earlier neighbour still stands (or the slot was empty)
    rows = np.flatnonzero(same)[clean]
    if rows.size == 0:
        return None
    kept = neighbours[clean]
    kept_d2 = np.where(kept >= 0, d0[old[rows]].astype(np.float64) ** 2, np.inf)
    kept = np.where(kept >= 0, kept, -1)
    changed = np.flatnonzero(~same)
    out_ids = np.empty((rows.size, k_eff), dtype=np.int64)
    out_d = np.empty((rows.size, k_eff), dtype=np.float32)
    for lo in range(0, rows.size, max(block, 4096)):
        r = rows[lo:lo + max(block, 4096)]
        cand = kept[lo:lo + r.size]
        cand_d2 = kept_d2[lo:lo + r.size]
        if changed.size:
            d2 = sq[r, None] - 2.0 * (x[r] @ x[changed].T) + sq[None, changed]
            cand = np.concatenate((cand, np.broadcast_to(changed, (r.size, changed.size))), axis=1)
            cand_d2 = np.concatenate((cand_d2, d2), axis=1)
        cand_d2 = np.where(cand >= 0, cand_d2, np.inf)
        out_ids[lo:lo + r.size], out_d[lo:lo + r.size] = _ordered(cand, cand_d2, k_eff)
    return rows, out_ids, out_d


def build_index(entries: Iterable[Mapping]) -> SearchIndex:
    """An index from ``{"source", "clip", "content"}`` mappings (manifest records as dicts).

    ``content`` is :func:`kaihara_kf.content.content_report`'s JSON form; entries without a
    current one (:func:`kaihara_kf.content.is_current`: failed clips, archives made before tags
    existed or under other rules) are left out.
    """
    from . import is_current

    keys, names, vectors, tags, measures = [], [], [], [], []
    for e in entries:
        content = e.get("content") or {}
        if not is_current(content) or not isinstance(e.get("source"), str):
            continue
        vec = content["descriptor"]
        keys.append(e["source"])
        names.append(str(e.get("clip") or e["source"].rsplit("/", 1)[-1].rsplit(".", 1)[0]))
        vectors.append(vec)
        bits = 0
        for t in content.get("tags", ()):
            bits |= int(_TAG_BIT.get(t, 0))
        tags.append(bits)
        measures.append([_number(content.get(m)) for m in MEASURES])
    return SearchIndex(
        keys=tuple(keys), names=tuple(names),
        vectors=np.asarray(vectors, dtype=np.float32).reshape(len(keys), DIMENSIONS),
        tags=np.asarray(tags, dtype=np.uint32), measures=np.asarray(measures, dtype=np.float32).reshape(
            len(keys), len(MEASURES)))


def _number(v) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else float("nan")


def _meta(index: SearchIndex, stamp: Sequence[int]) -> bytes:
    return json.dumps({"format": _FORMAT, "dimensions": DIMENSIONS, "tags": list(TAG_NAMES),
                       "measures": list(MEASURES), "stamp": list(stamp), "keys": list(index.keys),
                       "names": list(index.names)}).encode("utf-8")


def manifest_stamp(manifest: Path) -> tuple[int, int]:
    """What identifies a manifest's version: its size and modification time (ns)."""
    st = os.stat(manifest)
    return int(st.st_size), int(st.st_mtime_ns)


def save_index(path: Path, index: SearchIndex, stamp: Sequence[int] = ()) -> None:
    """Write the index atomically (``stamp``: the manifest's :func:`manifest_stamp`)."""
    import io

    from ..io.fsutil import atomic_write_bytes

    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(_meta(index, stamp), dtype=np.uint8), vectors=index.vectors,
             tags=index.tags, measures=index.measures)
    atomic_write_bytes(path, buf.getvalue())


def save_neighbours(path: Path, index: SearchIndex, ids: np.ndarray, dists: np.ndarray) -> None:
    """Keep :func:`nearest_all`'s answer beside the archive, for the next call's ``previous``."""
    import io

    from ..io.fsutil import atomic_write_bytes

    buf = io.BytesIO()
    meta = json.dumps({"format": _FORMAT, "keys": list(index.keys)}).encode("utf-8")
    np.savez(buf, meta=np.frombuffer(meta, dtype=np.uint8), vectors=index.vectors, ids=ids, dists=dists)
    atomic_write_bytes(path, buf.getvalue())


def load_neighbours(path: Path) -> tuple | None:
    """``(keys, vectors, ids, dists)`` saved by :func:`save_neighbours`, or None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode("utf-8"))
            keys = tuple(meta["keys"]) if meta.get("format") == _FORMAT else None
            vectors, ids, dists = z["vectors"], z["ids"], z["dists"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if keys is None or not (len(keys) == len(vectors) == len(ids) == len(dists)) or ids.shape != dists.shape:
        return None
    if ids.size and (ids.min() < -1 or ids.max() >= len(keys)):
        return None
    return keys, vectors, ids, dists


def load_index(path: Path, stamp: Sequence[int] | None = None) -> SearchIndex | None:
    """The saved index, or None when it is missing, unreadable, of another layout, or (given
    ``stamp``) made from another version of the manifest."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode("utf-8"))
            if (meta.get("format") != _FORMAT or meta.get("dimensions") != DIMENSIONS
                    or meta.get("tags") != list(TAG_NAMES) or meta.get("measures") != list(MEASURES)):
                return None
            if stamp is not None and list(stamp) != meta.get("stamp"):
                return None
            index = SearchIndex(keys=tuple(meta["keys"]), names=tuple(meta["names"]), vectors=z["vectors"],
                                tags=z["tags"], measures=z["measures"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    n = len(index.keys)
    if index.vectors.shape != (n, DIMENSIONS) or index.tags.shape != (n,) or len(index.names) != n:
        return None
    return index
