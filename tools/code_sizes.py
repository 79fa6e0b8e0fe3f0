"""Module and function sizes (the house limits: 500 lines a module, 120 a function).

    python tools/code_sizes.py kaihara_kf/render kaihara_kf/pipeline.py [--top 10]

Prints every module's line count (as ``wc -l`` counts) and the longest functions
(first line of the ``def``, decorators excluded, to its last line), and exits 1 if
a limit is broken.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

MODULE_LIMIT = 500
FUNCTION_LIMIT = 120


def python_files(paths):
    for p in map(Path, paths):
        yield from sorted(p.rglob("*.py")) if p.is_dir() else [p]


def function_lengths(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--top", type=int, default=10, help="longest functions to list")
    args = ap.parse_args(argv)
    bad = 0
    funcs = []
    for path in python_files(args.paths):
        n = len(path.read_bytes().splitlines())
        flag = "  over the limit" if n > MODULE_LIMIT else ""
        bad += bool(flag)
        print(f"{n:6d}  {path}{flag}")
        funcs += [(length, f"{path}:{line} {name}") for name, line, length in function_lengths(path)]
    funcs.sort(reverse=True)
    print(f"\nlongest functions (limit {FUNCTION_LIMIT}):")
    for length, where in funcs[:args.top]:
        print(f"{length:6d}  {where}")
    bad += sum(length > FUNCTION_LIMIT for length, _ in funcs)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
