"""Shared fixtures and helpers: where the real data lives, the CLI runner, and the walk/jump clips.

Data
----
``cmu_dir``, ``cmu_bvh_dir``, ``reference_dir`` are the real CMU data in ``../shared``:
absent, they skip (and fail under ``CI=true``). Tests that need *a* real walk or
jump rather than one particular CMU trial take ``walk_path`` / ``jump_path`` and
the fixtures built on them: CMU 02_01 / 13_39 when ``../shared`` is there, else
the physically checked sample in ``assets/`` (``sample_01`` walk, ``sample_02``
jump), so the core, render, archive and service paths run without ``../shared``.

One name per type:

============== =========================================== =======================
fixture        type                                        built from
============== =========================================== =======================
walk_path      Path of the walk's .amc                     CMU 02_01 or sample_01
walk_clip      :class:`kaihara_kf.model.Clip`              walk_path
walk_poses     :class:`kaihara_kf.model.Poses`             walk_clip
walk_features  :class:`kaihara_kf.model.FeatureMatrix`     walk_poses
walk_analysis  :class:`kaihara_kf.pipeline.Analysis`       walk_clip
analysis_of    path -> :class:`~kaihara_kf.pipeline.Analysis`  analyze_file, once a file
walk_upload    {"motion"|"skeleton": (name, bytes)}        walk_path + its .asf
jump_path      Path of the jump's .amc                     CMU 13_39 or sample_02
============== =========================================== =======================

Markers and parallel runs
-------------------------
``slow`` (long soak and property runs: ``make test`` leaves them out, ``make test-slow`` (CI)
runs them once) and ``wheel`` (what the wheel changes: the commands, the package data,
the import and API; ``make wheel-check`` runs only these against the installed wheel).
Under pytest-xdist, tests sharing a module- or class-scoped fixture run on one worker and
the longest units start first (:mod:`_parallel`); the README's "Tests" section says how
to keep new tests fast and safe to run in parallel.

Helpers (import them: ``from conftest import run_cli``)
-------------------------------------------------------
``run_cli(*args, ...)`` runs ``python -m kaihara_kf ARGS`` in a subprocess with
the tested package first on ``PYTHONPATH``; ``run_python(code, ...)`` runs ``python -c``
the same way; ``cli_env(...)`` is the environment both use.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import settings as _hypothesis_settings

import _parallel

# Every property test is derandomised: CI runs the same examples each time, so a
# failure is a bug to find, not a flake (a test's own @settings adds to this).
_hypothesis_settings.register_profile("kaihara", derandomize=True, database=None)
_hypothesis_settings.load_profile("kaihara")

REPO = Path(__file__).resolve().parent.parent
ASSETS = REPO / "assets"
SHARED = Path(os.environ.get("KAIHARA_KF_SHARED", REPO.parent / "shared"))
CMU = SHARED / "data" / "cmu"
CMU_BVH = SHARED / "data" / "cmu-bvh"
REFERENCE = SHARED / "reference"
PY = sys.executable


# --- collection: groups and order for parallel runs (see _parallel) ------------------


def pytest_configure(config):
    # pytest-xdist registers it; without xdist (-p no:xdist) the groups are just labels.
    config.addinivalue_line("markers", "xdist_group(name): run on the worker that runs this group")


def pytest_collection_modifyitems(config, items):
    _parallel.group_by_shared_fixtures(items)
    if _parallel.on_worker(config):
        cache = getattr(config, "cache", None)
        durations = {**_parallel.stored_durations(), **(cache.get(_parallel.DURATIONS_KEY, {}) if cache else {})}
        _parallel.order_longest_first(items, durations)


def pytest_runtest_logreport(report):
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller (or a plain run) sees every report
        _REPORTS.append(report)


def pytest_sessionfinish(session):
    _parallel.record_durations(getattr(session.config, "cache", None), _REPORTS)


_REPORTS: list = []


# --- subprocess helpers -----------------------------------------------------------


def _package_root() -> str:
    """The folder holding the ``kaihara_kf`` these tests import (the checkout, or site-packages)."""
    import kaihara_kf

    return str(Path(kaihara_kf.__file__).resolve().parent.parent)


def cli_env(env: dict | None = None) -> dict:
    """``os.environ`` with the tested package first on PYTHONPATH and no inherited PYOPENGL_PLATFORM.

    Children import the same ``kaihara_kf`` as this process: the checkout, or the
    installed wheel under ``tools/check_wheel.sh``. ``env`` entries are added; an
    entry whose value is None removes that variable.
    """
    e = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    e["PYTHONPATH"] = os.pathsep.join(p for p in (_package_root(), os.environ.get("PYTHONPATH", "")) if p)
    for k, v in (env or {}).items():
        if v is None:
            e.pop(k, None)
        else:
            e[k] = str(v)
    return e


def run_cli(*args, cwd=None, env: dict | None = None, timeout: float = 300, input: str | None = None):
    """``python -m kaihara_kf ARGS`` -> :class:`subprocess.CompletedProcess` (text stdout/stderr)."""
    return subprocess.run([PY, "-m", "kaihara_kf", *map(str, args)], capture_output=True, text=True,
                          cwd=REPO if cwd is None else cwd, env=cli_env(env), timeout=timeout, input=input)


def run_python(code: str, *args, cwd=None, env: dict | None = None, timeout: float = 300, check: bool = False):
    """``python -c CODE ARGS`` with the same environment as :func:`run_cli`."""
    return subprocess.run([PY, "-c", code, *map(str, args)], capture_output=True, text=True,
                          cwd=REPO if cwd is None else cwd, env=cli_env(env), timeout=timeout, check=check)


# --- the real data ------------------------------------------------------------------


def _require(path: Path) -> Path:
    if path.is_dir():
        return path
    if os.environ.get("CI") == "true":
        pytest.fail(f"{path} is missing: CI must have ../shared beside the checkout")
    pytest.skip(f"{path} not present (set KAIHARA_KF_SHARED to the shared folder)")


def _cmu_or_sample(trial: str, sample: str) -> Path:
    if CMU.is_dir():
        return CMU / f"{trial}.amc"
    if os.environ.get("CI") == "true":
        pytest.fail(f"{CMU} is missing: CI must have ../shared beside the checkout")
    return ASSETS / f"{sample}.amc"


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
    return ASSETS


# --- the walk and the jump (CMU, or the bundled sample) ---------------------------------


@pytest.fixture(scope="session")
def walk_path() -> Path:
    return _cmu_or_sample("02_01", "sample_01")


@pytest.fixture(scope="session")
def jump_path() -> Path:
    return _cmu_or_sample("13_39", "sample_02")


@pytest.fixture(scope="session")
def walk_clip(walk_path):
    from kaihara_kf.pipeline import load_clip

    return load_clip(walk_path)


@pytest.fixture(scope="session")
def analysis_of():
    """``analysis_of(path)``: :func:`kaihara_kf.pipeline.analyze_file` of ``path`` with the
    default options, made once per file per test process (an ``Analysis`` is frozen, so
    tests share it; sweeps over every CMU clip in several files analyse each clip once)."""
    from kaihara_kf.pipeline import analyze_file

    done: dict = {}

    def analysis_of(path):
        key = Path(path).resolve()
        if key not in done:
            done[key] = analyze_file(key)
        return done[key]

    return analysis_of


@pytest.fixture(scope="session")
def walk_analysis_6(walk_clip):
    """The walk's :class:`Analysis` with exactly six keyframes."""
    from kaihara_kf.pipeline import analyze

    return analyze(walk_clip, count=6)


@pytest.fixture(scope="session")
def walk_poses(walk_clip):
    from kaihara_kf.pipeline import run_kinematics

    return run_kinematics(walk_clip)


@pytest.fixture(scope="session")
def walk_features(walk_poses):
    from kaihara_kf.pipeline import run_features

    return run_features(walk_poses)


@pytest.fixture(scope="session")
def walk_analysis(walk_clip):
    from kaihara_kf.pipeline import analyze

    return analyze(walk_clip)


@pytest.fixture(scope="session")
def walk_upload(walk_path, walk_clip) -> dict:
    skeleton = Path(walk_clip.skeleton.source)
    return {"motion": (walk_path.name, walk_path.read_bytes()),
            "skeleton": (skeleton.name, skeleton.read_bytes())}
