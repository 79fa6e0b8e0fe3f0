"""Shared fixtures: where the real CMU data lives, and the rule for when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))
CMU = SHARED / "data" / "cmu"
CMU_BVH = SHARED / "data" / "cmu-bvh"
REFERENCE = SHARED / "reference"


def _require(path: Path) -> Path:
    if path.is_dir():
        return path
    if os.environ.get("CI") == "true":
        pytest.fail(f"{path} is missing: CI must have ../shared beside the checkout")
    pytest.skip(f"{path} not present (set KAIHARA_KF_SHARED to the shared folder)")


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    return _require(CMU)


@pytest.fixture(scope="session")
def cmu_bvh_dir() -> Path:
    return _require(CMU_BVH)


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    return _require(REFERENCE)


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    return REPO / "assets"
