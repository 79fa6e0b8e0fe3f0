"""The suite on several processes (pytest-xdist), each expensive shared part made once.

``make test`` runs ``pytest -n 2 --dist loadgroup``. Two rules make that fast without
any list of tests to keep up to date:

**Groups.** A fixture of ``module`` or ``class`` scope (a server, a Dask cluster, a
rendered archive, a browser) is made once per process that runs a test using it. So
every test that uses such a fixture gets ``xdist_group`` named after the fixture's
module and the fixtures it shares with other tests there (tests linked through any
shared fixture land in one group): one worker runs them all, the fixture is made
once per run. Tests without such a fixture are spread one by one. A module may still
mark itself ``pytest.mark.xdist_group("name")`` to keep all its tests together.

**Order** (on workers only; a plain run keeps the file order). Longest first, so no
big unit starts last and leaves the other core idle: each unit (a group, or one
ungrouped test) is weighed by the seconds its tests took last time when pytest's
cache has them (:func:`record_durations` stores them), else by the seconds committed in
``tests/durations.json`` (a fresh clone, as in CI, has no cache; ``make test-durations``
writes the file from the cache after a full run), else by a guess (a group:
its size, an ungrouped ``slow`` test: heavy, any other: light), and units run
heaviest first; ties keep the file order.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

__all__ = ["group_by_shared_fixtures", "order_longest_first", "record_durations", "stored_durations",
           "DURATIONS_KEY", "STORED_DURATIONS"]

#: ``{nodeid: seconds}`` committed with the tests: the order where pytest's cache is empty.
STORED_DURATIONS = Path(__file__).with_name("durations.json")

#: pytest cache key of ``{nodeid: seconds}`` from the last run that had the cache plugin on.
DURATIONS_KEY = "kaihara_kf/durations"
_SHARED_SCOPES = ("module", "class")
_GUESS_S = {"group_test": 1.0, "slow": 20.0, "other": 0.3}


def _shared_fixtures(item) -> list[str]:
    """Names of the module- or class-scoped fixtures ``item`` uses (directly or through others)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    names = []
    for name in item.fixturenames:
        defs = info.name2fixturedefs.get(name)
        if defs and defs[-1].scope in _SHARED_SCOPES:
            names.append(name)
    return names


def group_by_shared_fixtures(items) -> None:
    """Give every test that uses a module/class fixture an ``xdist_group`` (see the module docstring)."""
    parent: dict[tuple, tuple] = {}

    def find(k):
        while parent.setdefault(k, k) != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    users = []
    for item in items:
        scope_id = item.nodeid.split("::", 1)[0]
        keys = [(scope_id, name) for name in _shared_fixtures(item)]
        if not keys:
            continue
        for k in keys[1:]:
            parent[find(k)] = find(keys[0])
        users.append((item, keys[0]))
    for item, key in users:
        root = find(key)
        item.add_marker(pytest.mark.xdist_group(f"{root[0]}::{root[1]}"))


def _group_of(item) -> str | None:
    names = sorted({str(m.args[0] if m.args else m.kwargs.get("name", "default"))
                    for m in item.iter_markers("xdist_group")})
    return "_".join(names) or None


def order_longest_first(items, durations: dict | None) -> None:
    """Reorder ``items`` in place: heaviest unit (group, or ungrouped test) first."""
    durations = durations or {}
    units: dict[str, list] = {}
    for item in items:
        units.setdefault(_group_of(item) or item.nodeid, []).append(item)

    def guess(item, grouped: bool) -> float:
        if grouped:
            return _GUESS_S["group_test"]
        return _GUESS_S["slow" if item.get_closest_marker("slow") else "other"]

    def weight(key: str, members: list) -> float:
        grouped = _group_of(members[0]) is not None
        return sum(durations.get(i.nodeid, guess(i, grouped)) for i in members)

    ranked = sorted(enumerate(units.items()), key=lambda e: (-weight(*e[1]), e[0]))
    items[:] = [item for _, (_, members) in ranked for item in members]


def record_durations(cache, reports) -> None:
    """Store ``{nodeid: setup + call + teardown seconds}`` of this run in the pytest cache (merged)."""
    if cache is None or not reports:
        return
    old = cache.get(DURATIONS_KEY, {})
    new: dict[str, float] = {}
    for rep in reports:
        new[rep.nodeid] = new.get(rep.nodeid, 0.0) + float(getattr(rep, "duration", 0.0) or 0.0)
    old.update({k: round(v, 3) for k, v in new.items()})
    cache.set(DURATIONS_KEY, old)


def on_worker(config) -> bool:
    """True in an xdist worker process (where the collection order is the schedule)."""
    return hasattr(config, "workerinput") or bool(os.environ.get("PYTEST_XDIST_WORKER"))


def stored_durations() -> dict:
    """:data:`STORED_DURATIONS` as a dict (empty when the file is absent or unreadable)."""
    try:
        data = json.loads(STORED_DURATIONS.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


if __name__ == "__main__":  # make test-durations: pytest's cached durations -> STORED_DURATIONS
    cached = Path(sys.argv[1] if len(sys.argv) > 1 else ".pytest_cache") / "v" / DURATIONS_KEY
    durations = json.loads(cached.read_text())
    if not sys.stdin.isatty():  # the collected test ids: entries of tests gone (or repeated runs) left out
        ids = set(sys.stdin.read().split())
        durations = {k: v for k, v in durations.items() if k in ids}
    STORED_DURATIONS.write_text(json.dumps({k: round(v, 1) for k, v in sorted(durations.items())}, indent=0) + "\n")
    print(f"{STORED_DURATIONS}: {len(durations)} tests, {sum(durations.values()):.0f} s")
