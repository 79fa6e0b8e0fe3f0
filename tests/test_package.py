"""Package hygiene: light import, no environment changes, a pinned public API."""

from __future__ import annotations

import json
import os

import pytest

from conftest import REPO, run_python


pytestmark = pytest.mark.wheel  # what the installed package ships (make wheel-check)

def _run(code: str) -> str:
    return run_python(code, check=True).stdout


def test_import_is_light_and_sets_no_environment():
    out = _run(
        "import os, sys, json; before = dict(os.environ); import kaihara_kf; "
        "heavy = [m for m in ('OpenGL', 'pyrender', 'trimesh', 'PIL', 'dask', 'distributed', "
        "'fastapi', 'uvicorn', 'starlette', 'scipy') if m in sys.modules]; "
        "print(json.dumps({'heavy': heavy, 'env_changed': dict(os.environ) != before}))"
    )
    result = json.loads(out)
    assert result == {"heavy": [], "env_changed": False}


def test_analysis_does_not_load_rendering_stack(cmu_dir):
    out = _run(
        "import sys, json, kaihara_kf as kk; "
        f"kk.analyze_file({str(cmu_dir / '02_01.amc')!r}); "
        "print(json.dumps([m for m in ('OpenGL', 'pyrender', 'trimesh', 'PIL') if m in sys.modules]))"
    )
    assert json.loads(out) == []


#: The public API of this release. A change here is a change users see: update the
#: README and the version with it.
PUBLIC_API = {
    "__version__",
    "LANDMARKS", "Skeleton", "Clip", "Poses", "FeatureMatrix", "Selection", "Analysis", "Summary",
    "load_clip", "forward_kinematics", "compute_features", "select_keyframes", "METHODS",
    "analyze", "analyze_file", "keyframes_report",
    "Scene", "load_scene", "scene_names", "Renderer", "FakeRenderer", "get_renderer",
    "render_analysis", "summarize", "write_summary",
    "positions_csv", "features_csv", "write_positions", "write_features",
    "SAMPLE_CLIPS", "sample_path", "sample_paths", "assets_dir", "scenes_dir",
    "analyse", "analyse_file", "summarise",
    "KaiharaError", "UsageError", "InputError", "AsfError", "AmcError", "BvhError", "MappingError",
    "SceneError", "RenderBackendError",
}


def test_public_api_is_pinned():
    import kaihara_kf

    assert len(kaihara_kf.__all__) == len(set(kaihara_kf.__all__))
    assert set(kaihara_kf.__all__) == PUBLIC_API
    for name in kaihara_kf.__all__:
        assert hasattr(kaihara_kf, name), name
    # One spelling; the British one is the same object, for this release only.
    assert kaihara_kf.analyse is kaihara_kf.analyze and kaihara_kf.summarise is kaihara_kf.summarize


def test_docstring_examples_run_on_the_bundled_sample():
    import doctest

    import kaihara_kf
    from kaihara_kf import resources

    for module in (kaihara_kf, resources):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_readme_python_example_runs():
    import doctest

    readme = REPO / "README.md"
    if not readme.is_file():
        pytest.skip("README.md is not part of this tree")
    result = doctest.testfile(str(readme), module_relative=False, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 3 and result.failed == 0


def test_every_source_package_ships_in_the_wheel():
    """pyproject lists packages by hand (the data folders are mapped in): none may be forgotten."""
    import tomllib

    pyproject = REPO / "pyproject.toml"
    if not pyproject.is_file():
        pytest.skip("pyproject.toml is not part of this tree")
    listed = set(tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["packages"])
    source = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "kaihara_kf").rglob("__init__.py")}
    assert source <= listed, f"add {sorted(source - listed)} to [tool.setuptools] packages"
    assert {"kaihara_kf._scenes", "kaihara_kf._assets"} <= listed


def test_presets_and_sample_are_found_through_the_package():
    import kaihara_kf as kk

    assert {"default", "thumbnail", "paper"} <= set(kk.scene_names())
    assert [p.name for p in kk.sample_paths()] == [f"{n}.amc" for n in kk.SAMPLE_CLIPS]
    assert all(p.is_file() for p in kk.sample_paths()) and (kk.assets_dir() / "sample.asf").is_file()
    with pytest.raises(kk.UsageError, match="choose one of sample_01"):
        kk.sample_path("nope")
    if os.environ.get("KAIHARA_KF_EXPECT_INSTALLED"):
        # tools/check_wheel.sh runs these tests against the installed wheel.
        assert "site-packages" in kk.__file__ and "site-packages" in str(kk.scenes_dir())


def test_export_writes_positions_and_features(tmp_path):
    import numpy as np

    import kaihara_kf as kk

    clip = kk.load_clip(kk.sample_path("sample_02"))
    poses = kk.forward_kinematics(clip)
    feats = kk.compute_features(poses)
    kk.write_positions(poses, tmp_path / "p.npz")
    with np.load(tmp_path / "p.npz") as z:
        assert np.array_equal(z["positions"], poses.positions) and float(z["fps"]) == clip.fps
    kk.write_features(feats, tmp_path / "f.csv", clip.fps)
    lines = (tmp_path / "f.csv").read_text().splitlines()
    assert lines[0].split(",")[:2] == ["frame", "time_s"] and len(lines) == clip.n_frames + 1
    assert kk.positions_csv(poses).count("\n") == clip.n_frames + 1


def test_summary_displays_itself_in_jupyter():
    import kaihara_kf as kk

    summary = kk.summarize(kk.sample_path("sample_02"), scene="thumbnail", backend="fake")
    png = summary._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png == summary.png


def test_error_tree():
    from kaihara_kf import errors as e

    assert issubclass(e.AsfError, e.InputError) and issubclass(e.AmcError, e.InputError)
    assert issubclass(e.BvhError, e.InputError) and issubclass(e.InputError, e.KaiharaError)
    err = e.AmcError("/x/02_01.amc", 1187, "bone 'lfemur' expects 3 values,\n got 2")
    assert str(err) == "02_01.amc:1187: bone 'lfemur' expects 3 values, got 2"
    assert err.exit_code == 2 and err.line == 1187


def test_public_functions_are_annotated():
    """py.typed promises real annotations on the public API."""
    import inspect

    import kaihara_kf

    missing = []
    for name in kaihara_kf.__all__:
        obj = getattr(kaihara_kf, name)
        if inspect.isfunction(obj):
            sig = inspect.signature(obj)
            missing += [f"{name}({p})" for p, v in sig.parameters.items() if v.annotation is inspect.Parameter.empty]
            if sig.return_annotation is inspect.Signature.empty:
                missing.append(f"{name} -> ?")
    assert not missing
