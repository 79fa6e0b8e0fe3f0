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
           "load_index"]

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
        positions = {k: i for i, k in enumerate(self.keys)}
        if text in positions:
            return positions[text]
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


def nearest_all(index: SearchIndex, k: int = 5, *, block: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Every clip's ``k`` nearest other clips: ``(N, k)`` int64 positions (-1 where fewer) and
    ``(N, k)`` float32 distances, computed in blocks of ``block`` rows (memory ``block × N``)."""
    n = len(index)
    k_eff = max(0, min(k, n - 1))
    ids = np.full((n, k), -1, dtype=np.int64)
    dists = np.full((n, k), np.inf, dtype=np.float32)
    if k_eff == 0:
        return ids, dists
    x = index.vectors.astype(np.float32)
    sq = index.squared_norms
    for lo in range(0, n, block):
        hi = min(n, lo + block)
        d2 = sq[lo:hi, None] - 2.0 * (x[lo:hi] @ x.T) + sq[None, :]
        d2[np.arange(hi - lo), np.arange(lo, hi)] = np.inf
        part = np.argpartition(d2, k_eff - 1, axis=1)[:, :k_eff] if k_eff < n else np.argsort(d2, axis=1)
        vals = np.take_along_axis(d2, part, axis=1)
        order = np.lexsort((part, vals), axis=1)
        ids[lo:hi, :k_eff] = np.take_along_axis(part, order, axis=1)
        dists[lo:hi, :k_eff] = np.sqrt(np.maximum(np.take_along_axis(vals, order, axis=1), 0.0))
    return ids, dists


def build_index(entries: Iterable[Mapping]) -> SearchIndex:
    """An index from ``{"source", "clip", "content"}`` mappings (manifest records as dicts).

    ``content`` is :func:`kaihara_kf.content.describe`'s JSON form; entries without a
    descriptor of the right length (failed clips, archives of an older version) are left out.
    """
    keys, names, vectors, tags, measures = [], [], [], [], []
    for e in entries:
        content = e.get("content") or {}
        vec = content.get("descriptor")
        if not isinstance(vec, list) or len(vec) != DIMENSIONS or not isinstance(e.get("source"), str):
            continue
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
