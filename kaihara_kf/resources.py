"""Files that ship with the package: the render presets and the built-in sample.

In the repository they live at the top level (``scenes/``, ``assets/``), where a
newcomer looks for them; the wheel maps them into the package at build time
(``kaihara_kf/_scenes``, ``kaihara_kf/_assets``, see ``pyproject.toml``), and
they are found there with :mod:`importlib.resources`. A source checkout (the
package sits beside ``pyproject.toml``) reads its own folders, so an edit to a
preset shows at once without reinstalling.
"""

from __future__ import annotations

from pathlib import Path

from .errors import UsageError
from .io import motion_suffixes

__all__ = ["scenes_dir", "assets_dir", "SAMPLE_CLIPS", "sample_path", "sample_paths"]

_PACKAGE_DIR = Path(__file__).resolve().parent
_CHECKOUT = _PACKAGE_DIR.parent

#: The built-in sample's clips (``assets/``): walk, jump, bend down with hands on the floor.
SAMPLE_CLIPS: tuple[str, ...] = ("sample_01", "sample_02", "sample_03")


def _data_dir(top_level: str, package: str) -> Path:
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / top_level).is_dir():
        return _CHECKOUT / top_level
    from importlib.resources import files  # only in an installed wheel (and a sixth of the package's import time)

    # The data folders have no __init__.py: ask for the package's own files, since
    # files() of a namespace package is a MultiplexedPath, not a folder.
    found = files("kaihara_kf") / package
    # pip unpacks wheels, so this is a real folder; the readers take paths.
    return Path(str(found))


def scenes_dir() -> Path:
    """The folder of the named render presets (``default.toml``, ``thumbnail.toml``, …)."""
    return _data_dir("scenes", "_scenes")


def assets_dir() -> Path:
    """The folder of the built-in sample (``sample.asf`` and ``sample_0N.amc``)."""
    return _data_dir("assets", "_assets")


def sample_path(name: str = "sample_01") -> Path:
    """Path of one sample clip's motion file (any format of :data:`kaihara_kf.io.FORMATS`; the
    sample's are ``.amc``, their skeleton ``sample.asf`` beside them).

    >>> sample_path().name
    'sample_01.amc'
    """
    if name not in SAMPLE_CLIPS:
        raise UsageError(f"no sample clip named '{name}'; choose one of {', '.join(SAMPLE_CLIPS)}")
    folder = assets_dir()
    for suffix in motion_suffixes():
        if (folder / f"{name}{suffix}").is_file():
            return folder / f"{name}{suffix}"
    raise UsageError(f"the sample clip {name} is missing from {folder}: reinstall kaihara_kf "
                     f"(pip install --force-reinstall kaihara_kf)")


def sample_paths() -> tuple[Path, ...]:
    """Every sample clip's motion file, in order."""
    return tuple(sample_path(n) for n in SAMPLE_CLIPS)
