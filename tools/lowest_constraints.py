"""Print pip constraints pinning every direct dependency to its lower bound.

    python tools/lowest_constraints.py [EXTRA ...]  > lowest.txt
    pip install -c lowest.txt 'kaihara_kf[EXTRA,...]'

The requirements of ``[project] dependencies`` and of the named extras (and the extras
they include) become ``name==X`` for each ``name>=X``: the oldest versions the ranges
admit, so that a test run against them shows the lower bounds are true. Dependencies
of the dependencies are left to the resolver (pip's form of uv's
``--resolution lowest-direct``). A requirement without a lower bound is an error:
every range starts at a version that was tested.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"
_REQ = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*)$")


def requirements(project: dict, extras: list[str]) -> list[str]:
    name = project["name"]
    optional = project.get("optional-dependencies", {})
    out, seen, todo = list(project.get("dependencies", [])), set(), list(extras)
    while todo:
        extra = todo.pop()
        if extra in seen:
            continue
        seen.add(extra)
        if extra not in optional:
            raise SystemExit(f"lowest_constraints: no extra '{extra}' in {PYPROJECT.name}")
        for req in optional[extra]:
            m = _REQ.match(req.split(";")[0])
            if m and m.group(1).lower().replace("_", "-") == name.lower().replace("_", "-"):
                todo.extend(e.strip() for e in (m.group(2) or "[]")[1:-1].split(",") if e.strip())
            else:
                out.append(req)
    return out


def lower_bound(req: str) -> str:
    m = _REQ.match(req.split(";")[0])
    if not m:
        raise SystemExit(f"lowest_constraints: cannot read the requirement '{req}'")
    name, spec = m.group(1), m.group(3)
    low = re.search(r">=\s*([^,\s]+)", spec)
    if not low:
        raise SystemExit(f"lowest_constraints: '{req}' has no lower bound (>=): give the oldest version tested")
    return f"{name}=={low.group(1)}"


def main(argv: list[str]) -> int:
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    pins = dict.fromkeys(lower_bound(r) for r in requirements(project, argv))
    print("\n".join(pins))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
