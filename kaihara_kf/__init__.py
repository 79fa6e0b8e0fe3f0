"""kaihara_kf — logical keyframes of motion-capture clips, rendered headless.

Importing the package loads numpy and nothing heavier; rendering, Dask and the
HTTP service are imported only when used.

    >>> import kaihara_kf as kk
    >>> a = kk.analyse_file("02_01.amc")          # finds 02.asf beside it
    >>> a.selection.keyframes                     # sorted 0-based frame indices
    >>> kk.write_summary(kk.summarize("02_01.amc"), "sheet.png", "sheet.json")
"""

from __future__ import annotations

__version__ = "0.1.0"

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
from .model import LANDMARKS, Clip, FeatureMatrix, Poses, Selection, Skeleton  # noqa: E402
from .pipeline import (  # noqa: E402
    Analysis,
    Summary,
    analyse,
    analyse_file,
    keyframes_report,
    load_clip,
    render_analysis,
    summarize,
    write_summary,
)

__all__ = [
    "__version__",
    "LANDMARKS",
    "Skeleton",
    "Clip",
    "Poses",
    "FeatureMatrix",
    "Selection",
    "Analysis",
    "load_clip",
    "analyse",
    "analyse_file",
    "keyframes_report",
    "Summary",
    "render_analysis",
    "summarize",
    "write_summary",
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
