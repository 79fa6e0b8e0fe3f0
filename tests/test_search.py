"""Query by example (kaihara_kf.content.search): ranking, tag filters, the saved index.

CMU trials (``../shared/data/cmu/SOURCES.md``): 02_01 and 16_15 are walks, 09_06 and
16_35 runs (16_35 "run/jog"), 13_39 a jump.
"""

from __future__ import annotations

import numpy as np
import pytest

from kaihara_kf.content import CONTENT_FORMAT, DIMENSIONS, content_report
from kaihara_kf.content.search import (
    build_index,
    load_index,
    manifest_stamp,
    nearest_all,
    rank,
    save_index,
    tag_mask,
)
from kaihara_kf.errors import UsageError
from kaihara_kf.pipeline import analyze_file

FIVE = ("02_01", "16_15", "09_06", "16_35", "13_39")


@pytest.fixture(scope="module")
def five(cmu_dir):
    entries = []
    for trial in FIVE:
        analysis = analyze_file(cmu_dir / f"{trial}.amc", method="uniform")
        entries.append({"source": f"subjects/{trial}.amc", "clip": trial, "content": content_report(analysis)})
    return build_index(entries)


def _order(index, trial, **kw):
    return [hit.name for hit in rank(index, index.find(trial), limit=None, **kw)]


def test_a_walk_ranks_another_walk_above_the_runs_and_the_jump(five):
    order = _order(five, "02_01")
    assert "02_01" not in order and len(order) == 4
    assert order[0] == "16_15", order
    order = _order(five, "16_15")
    assert order[0] == "02_01", order


def test_a_run_ranks_another_run_above_the_walks(five):
    for run, other in (("09_06", "16_35"), ("16_35", "09_06")):
        order = _order(five, run)
        assert run not in order
        assert order.index(other) < min(order.index("02_01"), order.index("16_15")), (run, order)


def test_tags_filter_and_listing(five):
    flying = _order(five, "02_01", tags=["flight"])
    assert set(flying) == {"09_06", "16_35", "13_39"}
    assert _order(five, "09_06", tags=["flight", "travels"]) == ["16_35"]
    listed = [h.name for h in rank(five, None, tags=["in_place"], limit=None)]
    assert listed == ["13_39"]
    hit = rank(five, five.find("02_01"), limit=1)[0]
    d = hit.to_dict()
    assert d["rank"] == 1 and d["source"] == "subjects/16_15.amc" and "steps" in d["tags"] and d["steps"] >= 4
    with pytest.raises(UsageError) as err:
        tag_mask(["flying"])
    assert err.value.option == "tag" and "flight" in str(err.value) and "--" not in str(err.value)


def test_find_by_path_stem_or_unique_name(five):
    assert five.find("subjects/16_15.amc") == five.find("subjects/16_15") == five.find("./16_15")
    with pytest.raises(UsageError) as err:
        five.find("99_99")
    assert err.value.option == "like" and "--" not in str(err.value)
    twice = build_index([{"source": f"{d}/02_01.amc", "clip": "02_01",
                          "content": {"descriptor": [0.0] * DIMENSIONS, "tags": [], "format": CONTENT_FORMAT}}
                         for d in ("a", "b")])
    with pytest.raises(UsageError, match="names 2 clips") as err:
        twice.find("02_01")
    assert err.value.option == "like"
    assert twice.find("b/02_01") == 1


def test_entries_without_a_descriptor_are_left_out():
    entries = [{"source": "a.amc", "clip": "a",
                "content": {"descriptor": [0.1] * DIMENSIONS, "tags": ["still"], "format": CONTENT_FORMAT}},
               {"source": "old.amc", "clip": "old"},  # an archive made before tags existed
               {"source": "bad.amc", "clip": "bad", "content": {"descriptor": [0.1] * 3, "tags": []}},
               {"source": "other.amc", "clip": "other",  # made under other rules
                "content": {"descriptor": [0.1] * DIMENSIONS, "tags": [], "format": CONTENT_FORMAT + 1}}]
    index = build_index(entries)
    assert index.keys == ("a.amc",) and index.tag_names(0) == ["still"]
    assert rank(index, 0) == []


def _synthetic(n, seed=0):
    rng = np.random.default_rng(seed)
    vecs = rng.random((n, DIMENSIONS), dtype=np.float32)
    tags = rng.integers(0, 2, size=(n, 3)).astype(bool)
    names = ["flight", "turns", "still"]
    return build_index([{"source": f"c{i:05d}.amc", "clip": f"c{i:05d}",
                         "content": {"descriptor": vecs[i].tolist(), "format": CONTENT_FORMAT,
                                     "tags": [t for t, on in zip(names, tags[i]) if on]}}
                        for i in range(n)]), vecs, tags


def test_ranking_equals_brute_force_and_nearest_all_agrees():
    index, vecs, tags = _synthetic(700)
    q = 123
    brute = np.linalg.norm(vecs - vecs[q], axis=1)
    brute[q] = np.inf
    hits = rank(index, q, limit=25)
    assert [h.index for h in hits] == list(np.argsort(brute, kind="stable")[:25])
    np.testing.assert_allclose([h.distance for h in hits], np.sort(brute)[:25], rtol=1e-4, atol=1e-5)
    with_flight = np.where(tags[:, 0], brute, np.inf)
    assert [h.index for h in rank(index, q, tags=["flight"], limit=10)] == list(np.argsort(with_flight,
                                                                                          kind="stable")[:10])
    ids, dists = nearest_all(index, k=5, block=64)  # blocks smaller than N: the seams are checked
    for row in (0, 63, 64, 123, 699):
        assert list(ids[row]) == [h.index for h in rank(index, row, limit=5)], row
        assert row not in ids[row] and np.all(np.diff(dists[row]) >= 0)


def test_nearest_all_updated_from_an_earlier_answer_equals_a_fresh_one():
    """The gallery's rerun: clips changed, added and removed since the last answer; the update
    (changed clips against all, the rest merged) is exactly the full computation."""
    from kaihara_kf.content.search import SearchIndex

    index, vecs, _ = _synthetic(600, seed=3)
    ids, dists = nearest_all(index, k=5, block=128)
    previous = (index.keys, index.vectors, ids, dists)
    rng = np.random.default_rng(9)
    vectors = index.vectors.copy()
    vectors[rng.choice(600, 7, replace=False)] = rng.random((7, DIMENSIONS), dtype=np.float32)  # changed
    keep = np.ones(600, dtype=bool)
    keep[rng.choice(600, 5, replace=False)] = False  # removed
    keys = [k for k, on in zip(index.keys, keep) if on] + [f"new{i}" for i in range(4)]  # added
    vectors = np.concatenate((vectors[keep], rng.random((4, DIMENSIONS), dtype=np.float32)))
    later = SearchIndex(keys=tuple(keys), names=tuple(keys), vectors=vectors,
                        tags=np.zeros(len(keys), dtype=np.uint32),
                        measures=np.zeros((len(keys), index.measures.shape[1]), dtype=np.float32))
    fresh_ids, fresh_d = nearest_all(later, k=5, block=128)
    upd_ids, upd_d = nearest_all(later, k=5, block=128, previous=previous)
    np.testing.assert_array_equal(upd_ids, fresh_ids)
    np.testing.assert_allclose(upd_d, fresh_d, rtol=1e-5, atol=1e-6)
    # nothing changed: the earlier answer stands as it is
    again_ids, _ = nearest_all(index, k=5, previous=previous)
    np.testing.assert_array_equal(again_ids, ids)
    # an answer for another k is not used (and not wrong)
    other = (index.keys, index.vectors, ids[:, :3], dists[:, :3])
    np.testing.assert_array_equal(nearest_all(later, k=5, previous=other)[0], fresh_ids)


def test_nearest_all_with_fewer_clips_than_k():
    index, _, _ = _synthetic(3)
    ids, dists = nearest_all(index, k=5)
    assert ids.shape == (3, 5) and (ids[:, 2:] == -1).all() and np.isinf(dists[:, 2:]).all()
    assert set(ids[0, :2]) == {1, 2}
    # grown from 3 to 8 clips: the empty slots fill from the new ones
    bigger, _, _ = _synthetic(8)
    upd = nearest_all(bigger, k=5, previous=(index.keys, index.vectors, ids, dists))[0]
    np.testing.assert_array_equal(upd, nearest_all(bigger, k=5)[0])


def test_saved_index_round_trips_and_knows_when_it_is_stale(tmp_path):
    index, _, _ = _synthetic(50)
    manifest = tmp_path / "manifest.jsonl"
    manifest.write_text("{}\n")
    path = tmp_path / "search-index.npz"
    save_index(path, index, manifest_stamp(manifest))
    again = load_index(path, manifest_stamp(manifest))
    assert again is not None and again.keys == index.keys
    np.testing.assert_array_equal(again.vectors, index.vectors)
    np.testing.assert_array_equal(again.tags, index.tags)
    manifest.write_text("{}\n{}\n")
    assert load_index(path, manifest_stamp(manifest)) is None
    path.write_bytes(b"not an npz")
    assert load_index(path) is None


def test_search_command_on_an_archive_folder(tmp_path, five):
    """``kaihara-kf search``: JSON and text output, the saved index, one-line errors (exit 2)."""
    import json

    from conftest import run_cli
    from kaihara_kf.content.search import INDEX_FILE

    lines = [{"source": key, "clip": name, "status": "ok",
              "content": {"descriptor": five.vectors[i].tolist(), "tags": five.tag_names(i), **five.measure(i),
                          "format": CONTENT_FORMAT}}
             for i, (key, name) in enumerate(zip(five.keys, five.names))]
    lines.append({"source": "subjects/broken.amc", "status": "failed", "error": "broken.amc:3: bad"})
    (tmp_path / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines) + '{"torn')
    proc = run_cli("search", str(tmp_path), "--like", "02_01", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["like"]["source"] == "subjects/02_01.amc" and result["searched"] == 5
    assert [r["clip"] for r in result["results"]][0] == "16_15" and len(result["results"]) == 4
    assert (tmp_path / INDEX_FILE).is_file()  # saved for the next search
    proc = run_cli("search", str(tmp_path), "--like", "subjects/09_06.amc", "--tag", "flight", "--tag", "travels")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert out[0].startswith("clips like subjects/09_06.amc (flight steps travels")
    assert len(out) == 2 and "subjects/16_35.amc" in out[1]
    for args, words in ((("--like", "02_01", "--tag", "flying"), "--tag: 'flying' is not one of flight"),
                        (("--like", "nothing"), "no clip 'nothing'")):  # said with the flag: (--like)
        proc = run_cli("search", str(tmp_path), *args)
        assert proc.returncode == 2 and proc.stdout == "", (args, proc.stdout)
        assert len(proc.stderr.splitlines()) == 1 and words in proc.stderr, proc.stderr
        assert "--like" in proc.stderr or "--tag" in proc.stderr  # the option said as this shell's flag
    proc = run_cli("search", str(tmp_path / "nowhere"), "--like", "02_01")
    assert proc.returncode == 2 and "no manifest.jsonl" in proc.stderr
