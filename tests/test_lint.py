"""The package stays clean under its type checker and linter (configured in pyproject.toml).

The package ships ``py.typed``: a caller's type checker reads our annotations, so
they have to be right. Both run on the checkout's source; mypy keeps its cache in
``.mypy_cache`` (a warm run takes a few seconds).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import REPO

pytestmark = pytest.mark.skipif(
    bool(os.environ.get("KAIHARA_KF_EXPECT_INSTALLED")) or not (REPO / "pyproject.toml").is_file(),
    reason="checks the checkout's source, not an installed wheel")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True, text=True, timeout=900)


def test_package_passes_mypy():
    r = _run("mypy")  # files and flags from [tool.mypy]
    assert r.returncode == 0, (r.stdout + r.stderr)[-6000:]
    assert "Success: no issues found" in r.stdout


def test_package_passes_ruff():
    r = _run("ruff", "check", "--no-cache", "kaihara_kf")  # rules from [tool.ruff.lint]
    assert r.returncode == 0, (r.stdout + r.stderr)[-6000:]


def test_modules_and_functions_stay_within_the_house_limits():
    """500 lines a module, 120 a function (tools/code_sizes.py: exit 1 and the offenders past them)."""
    r = subprocess.run([sys.executable, str(REPO / "tools" / "code_sizes.py"), "kaihara_kf"], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
