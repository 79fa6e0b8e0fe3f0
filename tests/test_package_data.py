"""Every folder of the package is in pyproject's package list, data-only folders too.

setuptools warns about (and a later release will drop) an importable folder that is
not listed — shaders, templates, static files — so the list must name them all.
"""

from __future__ import annotations

import tomllib

import pytest

from conftest import REPO


def test_every_folder_of_the_package_is_listed():
    pyproject = REPO / "pyproject.toml"
    if not pyproject.is_file():
        pytest.skip("pyproject.toml is not part of this tree")
    listed = set(tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["packages"])
    folders = {".".join(p.relative_to(REPO).parts) for p in (REPO / "kaihara_kf").rglob("*")
               if p.is_dir() and p.name != "__pycache__" and any(f.is_file() for f in p.iterdir())}
    assert "kaihara_kf.render.backend.shaders" in folders
    assert folders <= listed, f"add {sorted(folders - listed)} to [tool.setuptools] packages"
