"""kaihara_kf — logical keyframes of motion-capture clips, rendered headless.

Importing the package loads numpy and nothing heavier; rendering, Dask and the
HTTP service are imported only when used. On the built-in sample:

>>> import kaihara_kf as kk
>>> analysis = kk.analyze_file(kk.sample_path("sample_02"))   # finds sample.asf beside it
>>> analysis.clip.n_frames, analysis.clip.fps
(300, 120.0)
>>> bool(analysis.selection.count >= 1)
True

Stage by stage, the same thing (each function is arrays in, frozen dataclass out):

>>> clip = kk.load_clip(kk.sample_path("sample_02"))
>>> poses = kk.forward_kinematics(clip)                        # positions : (F, P, 3) metres, +y up
>>> features = kk.compute_features(poses)                      # values : (F, 17) metres
>>> selection = kk.select_keyframes(features.values, fps=clip.fps)
>>> poses.positions.shape[0] == features.values.shape[0] == clip.n_frames
True

Rendering (needs the ``render`` extra and OSMesa or EGL) returns a
:class:`Summary` that Jupyter displays as its contact sheet::

    summary = kk.summarize(kk.sample_path(), scene="thumbnail")   # backend="egl" | "osmesa"
    kk.write_summary(summary, "sheet.png", "sheet.json")
"""

from __future__ import annotations

__version__ = "0.2.0"

from .errors import (  # noqa: E402
    AmcError,
    AsfError,
    BvhError,
    InputError,
    KaiharaError,
    MappingError,
    RenderBackendError,
    SceneError,
    UsageError,
)
from .io.export import features_csv, positions_csv, write_features, write_positions  # noqa: E402
from .features import compute_features  # noqa: E402
from .kinematics import forward_kinematics  # noqa: E402
from .model import LANDMARKS, Clip, FeatureMatrix, Poses, Selection, Skeleton  # noqa: E402
from .pipeline import (  # noqa: E402
    Analysis,
    Summary,
    analyse,
    analyse_file,
    analyze,
    analyze_file,
    keyframes_report,
    load_clip,
    render_analysis,
    summarize,
    write_summary,
)
from .render.backend import FakeRenderer, Renderer, get_renderer  # noqa: E402
from .resources import SAMPLE_CLIPS, assets_dir, sample_path, sample_paths, scenes_dir  # noqa: E402
from .render.scenes import Scene, load_scene, scene_names  # noqa: E402
from .selection import METHODS, select_keyframes  # noqa: E402

#: British spellings kept for this release; prefer ``analyze``/``analyze_file``.
summarise = summarize

__all__ = [
    "__version__",
    # data between stages
    "LANDMARKS",
    "Skeleton",
    "Clip",
    "Poses",
    "FeatureMatrix",
    "Selection",
    "Analysis",
    "Summary",
    # stages
    "load_clip",
    "forward_kinematics",
    "compute_features",
    "select_keyframes",
    "METHODS",
    "analyze",
    "analyze_file",
    "keyframes_report",
    # rendering
    "Scene",
    "load_scene",
    "scene_names",
    "Renderer",
    "FakeRenderer",
    "get_renderer",
    "render_analysis",
    "summarize",
    "write_summary",
    # export
    "positions_csv",
    "features_csv",
    "write_positions",
    "write_features",
    # bundled files
    "SAMPLE_CLIPS",
    "sample_path",
    "sample_paths",
    "assets_dir",
    "scenes_dir",
    # aliases (0.2 only)
    "analyse",
    "analyse_file",
    "summarise",
    # errors
    "KaiharaError",
    "UsageError",
    "InputError",
    "AsfError",
    "AmcError",
    "BvhError",
    "MappingError",
    "SceneError",
    "RenderBackendError",
]
