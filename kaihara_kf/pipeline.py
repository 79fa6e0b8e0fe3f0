"""The composition of the stages; the one place the CLI, archive and service call.

read → kinematics → features → selection   (:func:`analyze`)
                 → plan (camera, figures) → atlas → compose → page → png   (:func:`render_analysis`,
                   :func:`kaihara_kf.render.sheet.render_sheet`)

The shells each make one call: the CLI :func:`summarize` (or :func:`analyze_file`)
on paths; the archive's workers and the service's workers :func:`summarize_bytes`
(or :func:`analyze_bytes`) on the bytes they were sent, with the options of one
request as a :class:`kaihara_kf.options.RequestOptions`. :func:`jsonable` is the
one JSON encoder for what they return (numpy values to Python, non-finite to null).

Each analysis stage's output is checked before the next stage sees it: values
must be finite, and positions within :data:`MAX_POSITION_M` of the origin (an
AMC root translation of 1e300 is finite but would blank every tile and break the
camera's linear algebra). A failure is a one-line
:class:`kaihara_kf.errors.NumericError` naming the file, the stage and the first
bad frame. numpy's floating-point warnings are silenced inside the stages
(``np.errstate``): the checks report the result instead.

The sheet (``kaihara_kf.render.sheet``: Pillow, trimesh, pyrender behind it) is
imported inside the render calls only, being heavy and an optional extra.
"""

from __future__ import annotations

import json
import math
import os
import struct
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from .calibration import calibration_warning, detect_calibration_frames
from .content import content_report
from .errors import NumericError
from .events import detect_events
from .features import compute_features
from .io import ReadOptions, read_motion, read_motion_bytes
from .io.fsutil import atomic_write_text
from .kinematics import forward_kinematics
from .model import Clip, FeatureMatrix, Poses, Selection, frames_text
from .options import FPS_RANGE, RequestOptions, check_option
from .render.backend import get_renderer
from .render.camera import parse_view
from .render.scenes import resolve_scene
from .selection import DEFAULT_METHOD, select_keyframes

if TYPE_CHECKING:
    from .render.backend import Renderer
    from .render.scenes import Scene

PathLike = Union[str, "os.PathLike[str]"]
SceneLike = Union[str, "os.PathLike[str]", "Scene", None]
ViewLike = Union[str, tuple]

__all__ = [
    "MAX_POSITION_M", "check_clip", "check_poses", "check_features", "check_selection",
    "run_kinematics", "run_features",
    "Analysis", "load_clip", "analyze", "analyze_file", "analyze_bytes", "keyframes_report", "features_report",
    "Summary", "sheet_input", "render_analysis", "summarize", "summarize_bytes", "write_summary",
    "jsonable", "sidecar_json",
    "analyse", "analyse_file",
]


@dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the selection stage knows about one clip."""

    clip: Clip
    poses: Poses
    features: FeatureMatrix
    selection: Selection
    calibration_frames: int = 0  # leading T-pose frames left out of the selection

    def __repr__(self) -> str:
        clip, sel = self.clip, self.selection
        return (f"Analysis({clip.name!r}, {clip.n_frames} frames at {float(clip.fps):g} fps, {sel.method}: "
                f"{sel.count} keyframe{'' if sel.count == 1 else 's'} {frames_text(sel.keyframes)})")


#: Largest distance from the origin a point may have, in metres (10 km: any capture
#: volume, and a clip read with a wrong unit by a factor of 100 still passes).
MAX_POSITION_M = 1e4


def _where(source) -> str | None:
    return str(source) if source else None


def check_clip(clip: Clip) -> Clip:
    """Raise :class:`NumericError` unless the clip's frame rate (a file's own, e.g. BVH ``Frame Time``)
    is within :data:`kaihara_kf.options.FPS_RANGE`: every later stage scales by it."""
    lo, hi = FPS_RANGE
    fps = float(clip.fps)
    if not (math.isfinite(fps) and lo <= fps <= hi):
        raise NumericError(_where(clip.source), "read", None,
                           f"frame rate {fps:.3g} Hz is outside {lo:g} to {hi:g} Hz; check the file's frame time "
                           "or give the frame rate", option="fps")
    return clip


def check_poses(poses: Poses) -> Poses:
    """Raise :class:`NumericError` unless every position is finite and within :data:`MAX_POSITION_M`."""
    pos = poses.positions
    with np.errstate(invalid="ignore", over="ignore"):
        bad = ~np.isfinite(pos).all(axis=2)
        far = ~bad & (np.abs(pos) > MAX_POSITION_M).any(axis=2)
    for mask, what in ((bad, "non-finite position"), (far, None)):
        if mask.any():
            f, j = (int(i) for i in np.argwhere(mask)[0])
            name = poses.names[j] if j < len(poses.names) else str(j)
            if what is None:
                size = float(np.abs(pos[f, j]).max())
                what = f"position {size:.3g} m from the origin (more than {MAX_POSITION_M:g} m)"
            raise NumericError(_where(poses.source), "kinematics", f,
                               f"{what} at frame {f} (point {name}); "
                               "check the values in the motion and skeleton files and the length unit",
                               option="unit")
    return poses


def check_features(features: FeatureMatrix, source: str | None = None) -> FeatureMatrix:
    """Raise :class:`NumericError` unless every feature value (and the ground height) is finite."""
    if not np.isfinite(features.ground):
        raise NumericError(_where(source), "features", None, "the ground height is not finite; check the file's values")
    bad = ~np.isfinite(features.values)
    if bad.any():
        f, c = (int(i) for i in np.argwhere(bad)[0])
        raise NumericError(_where(source), "features", f,
                           f"non-finite value at frame {f} (feature {features.names[c]}); check the file's values")
    return features


def check_selection(selection: Selection, n_frames: int, source: str | None = None) -> Selection:
    """Raise :class:`NumericError` unless the score is finite and every keyframe is a frame of the clip."""
    score = np.asarray(selection.score, dtype=float)
    bad = ~np.isfinite(score)
    if bad.any():
        f = int(np.argwhere(bad.reshape(len(score), -1).any(axis=1))[0][0])
        raise NumericError(_where(source), "selection", f,
                           f"non-finite smoothed score at frame {f}; try other smoothing widths (delta, gamma)",
                           option="delta")
    for name in ("keyframes", "uniform"):
        ks = np.asarray(getattr(selection, name))
        if ks.size and (ks.min() < 0 or ks.max() >= n_frames):
            raise NumericError(_where(source), "selection", None,
                               f"{name} outside frames 0..{n_frames - 1}: this is a bug, please report it")
    return selection


def run_kinematics(clip: Clip) -> Poses:
    """Forward kinematics with its output checked (:func:`check_poses`)."""
    with np.errstate(all="ignore"):
        poses = forward_kinematics(clip)
    return check_poses(poses)


def run_features(poses: Poses) -> FeatureMatrix:
    """The 17 features of checked poses, with their output checked (:func:`check_features`)."""
    with np.errstate(all="ignore"):
        features = compute_features(poses)
    return check_features(features, poses.source)


def load_clip(motion: PathLike, skeleton: PathLike | None = None, *, fps: float | None = None,
              unit: str | float | None = None, up: str | None = None, mapping: PathLike | None = None) -> Clip:
    """Read a motion file (and its skeleton) into a checked :class:`Clip`; the ``read`` options."""
    fps = check_option("fps", fps)  # the same ranges as the CLI and the service, for library callers
    with np.errstate(all="ignore"):  # absurd file values are reported by the stage checks, not as warnings
        clip = read_motion(motion, skeleton, ReadOptions(fps=fps, unit=unit, up=up, mapping=mapping))
    return check_clip(clip)


def _load_bytes(motion: bytes, name: str, skeleton: bytes | None, skeleton_name: str | None,
                options: RequestOptions, max_bytes: int | None, max_frames: int | None) -> Clip:
    check_option("fps", options.fps)
    read = ReadOptions.of(options, max_bytes=max_bytes, max_frames=max_frames)
    with np.errstate(all="ignore"):
        clip = read_motion_bytes(motion, name, skeleton=skeleton, skeleton_name=skeleton_name, options=read)
    return check_clip(clip)


def body_relative_positions(poses: Poses) -> np.ndarray:
    """What the covering selection reconstructs: the drawn body's points relative to the root.

    Returns
    -------
    (F, B, 3) float64, metres — B = the points in ``poses.body`` (all when None); finger
    tips, face points and a floor-level root node are not what a viewer reconstructs.
    """
    drawn = poses.positions if poses.body is None else poses.positions[:, poses.body]
    return drawn - poses.point("root")[:, None, :]


def analyze(clip: Clip, *, count: int | None = None, delta: float | None = None, gamma: float | None = None,
            max_count: int | None = None, method: str | None = None) -> Analysis:
    """Kinematics, features and keyframe selection for a clip.

    ``delta``/``gamma`` are in frames (see :mod:`kaihara_kf.selection` for the
    measured defaults); ``count=None`` chooses the count adaptively.
    """
    # The option ranges bound the selection's work and keep its arithmetic finite
    # (δ = 1e300 overflows the Gaussian): checked here for library callers too.
    count, delta, gamma = (check_option(n, v) for n, v in (("count", count), ("delta", delta), ("gamma", gamma)))
    method = check_option("method", method)
    poses = run_kinematics(clip)
    features = run_features(poses)
    calibration = detect_calibration_frames(clip, poses)
    ignore = None
    if calibration:
        ignore = np.arange(clip.n_frames) < calibration
        clip = replace(clip, warnings=(*clip.warnings, calibration_warning(clip.name, calibration)))
    # The paper's method does not use positions: skip the (F, P, 3) copy.
    relative = None if (method or DEFAULT_METHOD) == "kaihara" else body_relative_positions(poses)
    with np.errstate(all="ignore"):
        selection = select_keyframes(
            features.values, count=count, delta=delta, gamma=gamma, fps=clip.fps, max_count=max_count,
            method=method, positions=relative, ignore=ignore, events=detect_events(poses, features),
        )
    check_selection(selection, poses.positions.shape[0], clip.source)
    return Analysis(clip=clip, poses=poses, features=features, selection=selection,
                    calibration_frames=calibration)


def analyze_file(motion: PathLike, skeleton: PathLike | None = None, *, fps: float | None = None,
                 unit: str | float | None = None, up: str | None = None, mapping: PathLike | None = None,
                 **select: Any) -> Analysis:
    """:func:`load_clip` then :func:`analyze`; ``select`` takes analyze's keywords."""
    return analyze(load_clip(motion, skeleton, fps=fps, unit=unit, up=up, mapping=mapping), **select)


def analyze_bytes(motion: bytes, name: str, *, skeleton: bytes | None = None, skeleton_name: str | None = None,
                  options: RequestOptions | None = None, max_bytes: int | None = None,
                  max_frames: int | None = None) -> Analysis:
    """Read a motion held in memory and analyse it: the workers' call for the keyframes alone.

    name, skeleton_name : the files' names (the suffix picks the format; messages name them).
    options : the request's read and select options (render ones are ignored here).
    max_bytes, max_frames : the reader's limits (:class:`kaihara_kf.io.ReadOptions`).
    """
    options = options or RequestOptions()
    clip = _load_bytes(motion, name, skeleton, skeleton_name, options, max_bytes, max_frames)
    return analyze(clip, **options.of("select"))


#: British spellings, kept as aliases for this release (0.2); use ``analyze``.
analyse = analyze
analyse_file = analyze_file


def keyframes_report(analysis: Analysis) -> dict:
    """The JSON-able keyframe summary shared by ``select --json``, sidecars and the service; ``content``
    is the clip's tags, measures and descriptor (:func:`kaihara_kf.content.content_report`)."""
    clip, sel = analysis.clip, analysis.selection
    return {
        "clip": clip.name,
        "source": clip.source,
        "frames": clip.n_frames,
        "fps": clip.fps,
        "duration_s": round(clip.n_frames / clip.fps, 6),
        "keyframes": [int(k) for k in sel.keyframes],
        "pick_order": [int(k) for k in sel.pick_order],
        "uniform": [int(k) for k in sel.uniform],
        "times_s": [round(int(k) / clip.fps, 6) for k in sel.keyframes],
        "params": {
            "count": sel.count,
            "auto_count": sel.auto_count,
            "delta_frames": sel.delta,
            "gamma_frames": sel.gamma,
            "method": sel.method,
        },
        "ground_m": round(float(analysis.features.ground), 6),
        "calibration_frames": int(analysis.calibration_frames),
        "warnings": list(clip.warnings) + list(getattr(sel, "warnings", ())),
        # What the body does: tags, measures, descriptor (kaihara_kf.content); a few ms per clip.
        "content": content_report(analysis),
    }


def features_report(analysis: Analysis) -> dict:
    """Per-feature minimum, maximum and mean over the clip (metres), and the ground height."""
    feats = analysis.features
    v = feats.values
    mins, maxs, means = v.min(axis=0), v.max(axis=0), v.mean(axis=0)
    return {
        "ground_m": round(float(feats.ground), 6),
        "units": "m",
        "features": {
            name: {"min": round(float(lo), 6), "max": round(float(hi), 6), "mean": round(float(mu), 6)}
            for name, lo, hi, mu in zip(feats.names, mins, maxs, means)
        },
    }


def jsonable(value):
    """A result made JSON-safe: numpy arrays and scalars to Python, non-finite floats to None.

    The one encoder of the shells' results (sidecars, the service's answers).
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def sidecar_json(sidecar: dict) -> str:
    """A sidecar as the JSON text written beside each sheet (two-space indent, one final newline)."""
    return json.dumps(jsonable(sidecar), indent=2, sort_keys=False) + "\n"


# --- rendering composition -------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Summary:
    """A rendered summary: the analysis, the sheet PNG and its JSON-able sidecar.

    ``sidecar`` = :func:`keyframes_report` + ``camera``, ``scene``, ``layout``,
    ``view``, ``image`` (size), ``tiles`` (each tile's frame and box in the sheet; with
    trails on, the trails drawn in it, with ghosts the ghosts' frames) and ``motion``
    (which motion cues were drawn).
    """

    analysis: Analysis
    png: bytes
    sidecar: dict
    #: (H, W, 3) uint8, the sheet's pixels (the archive scales its thumbnail from them), or None.
    rgb: np.ndarray | None = None

    def _repr_png_(self) -> bytes:
        """Jupyter shows a summary as its sheet."""
        return self.png

    def __repr__(self) -> str:
        """One line: the clip, the image's size, the keyframes (never the bytes)."""
        width, height = struct.unpack(">II", self.png[16:24]) if len(self.png) >= 24 else (0, 0)
        sel = self.analysis.selection
        return (f"Summary({self.analysis.clip.name!r}, {width}x{height} PNG of {len(self.png) / 1024:.0f} KiB, "
                f"{sel.method}: {sel.count} keyframe{'' if sel.count == 1 else 's'} {frames_text(sel.keyframes)})")


def sheet_input(analysis: Analysis):
    """The :class:`kaihara_kf.render.sheet.SheetInput` of an analysis."""
    from .render.sheet import SheetInput  # Pillow and trimesh behind it: only when rendering

    poses, sel, clip = analysis.poses, analysis.selection, analysis.clip
    return SheetInput(
        name=clip.name or "clip", fps=float(clip.fps), positions=poses.positions, names=tuple(poses.names),
        parents=poses.parents, landmarks=dict(poses.landmarks), keyframes=sel.keyframes, uniform=sel.uniform,
        score=sel.score, ground=float(analysis.features.ground), body=poses.body, pick_order=sel.pick_order,
        params={"count": sel.count, "auto_count": bool(sel.auto_count), "method": sel.method,
                "delta_frames": float(sel.delta), "gamma_frames": float(sel.gamma)})


def render_analysis(analysis: Analysis, *, scene: SceneLike = "default", layout: str | None = None,
                    view: ViewLike = "auto", renderer: Renderer | None = None,
                    backend: str | None = None, trails: bool | None = None, ghosts: int | None = None) -> Summary:
    """The contact sheet of an analysis (:func:`kaihara_kf.render.sheet.render_sheet`) and its sidecar.

    ``scene``: a preset name, a path to a TOML file or a :class:`kaihara_kf.render.scenes.Scene`;
    ``layout``: grid | strip | overlay | card (default: the scene's); ``view``: auto | front |
    side | top | "AZ,EL"; ``renderer``: a :class:`kaihara_kf.render.backend.Renderer`,
    or ``backend``: osmesa | egl | fake (default: the process-wide OSMesa one);
    ``trails``, ``ghosts``: the motion cues (None: the scene's; see :mod:`kaihara_kf.render.cues`).
    """
    from .render.sheet import render_sheet  # Pillow, trimesh and the GL backend: only when rendering

    sc = resolve_scene(scene)
    if renderer is None:
        renderer = get_renderer(backend)
    trails, ghosts = check_option("trails", trails), check_option("ghosts", ghosts)
    result = render_sheet(sheet_input(analysis), sc, layout=layout, view=view, renderer=renderer, trails=trails,
                          ghosts=ghosts)
    sidecar = keyframes_report(analysis)
    sidecar.update(
        camera=result.camera,
        scene=sc.to_dict(),
        layout=result.layout,
        view=str(view) if not isinstance(view, str) else view,
        image={"width": result.size[0], "height": result.size[1], "format": "png"},
        tiles=[_tile_record(t, result.motion) for t in result.tiles],
        motion=result.motion,
    )
    return Summary(analysis=analysis, png=result.png, sidecar=sidecar, rgb=result.rgb)


def _tile_record(tile, motion: dict) -> dict:
    """A tile as the sidecar lists it: frame, row, box, and the trails and ghosts drawn in it."""
    out = {"frame": tile.frame, "row": tile.row, "box": list(tile.box)}
    if motion.get("trails"):
        out["trails"] = [dict(t) for t in tile.trails]
    if motion.get("ghosts"):
        out["ghosts"] = list(tile.ghosts)
    return out


def summarize(motion: PathLike, skeleton: PathLike | None = None, *, fps: float | None = None,
              unit: str | float | None = None, up: str | None = None, mapping: PathLike | None = None,
              count: int | None = None, delta: float | None = None, gamma: float | None = None,
              method: str | None = None, scene: SceneLike = "default", layout: str | None = None,
              view: ViewLike = "auto", renderer: Renderer | None = None, backend: str | None = None,
              trails: bool | None = None, ghosts: int | None = None) -> Summary:
    """Read, analyse and render one clip file: the command line's call (:func:`summarize_bytes`
    is the workers')."""
    # The cheap checks before the work.
    trails, ghosts = check_option("trails", trails), check_option("ghosts", ghosts)
    sc, renderer = _render_setup(scene, view, renderer, backend)
    analysis = analyze_file(motion, skeleton, fps=fps, unit=unit, up=up, mapping=mapping,
                            count=count, delta=delta, gamma=gamma, method=method)
    return render_analysis(analysis, scene=sc, layout=layout, view=view, renderer=renderer, trails=trails,
                           ghosts=ghosts)


def summarize_bytes(motion: bytes, name: str, *, skeleton: bytes | None = None, skeleton_name: str | None = None,
                    options: RequestOptions | None = None, scene: SceneLike = None,
                    renderer: Renderer | None = None, max_bytes: int | None = None,
                    max_frames: int | None = None) -> Summary:
    """Read a motion held in memory, analyse and render it: the archive's and the service's call.

    options : the request's read, select and render options.
    scene : a resolved :class:`~kaihara_kf.render.scenes.Scene` (the archive ships it
        whole) or None for ``options.scene``; ``renderer``: one the worker keeps, or None
        for ``options.backend``'s process-wide one.
    """
    options = options or RequestOptions()
    render = options.of("render")
    sc, renderer = _render_setup(scene if scene is not None else render["scene"], render["view"], renderer,
                                 render["backend"])
    analysis = analyze_bytes(motion, name, skeleton=skeleton, skeleton_name=skeleton_name, options=options,
                             max_bytes=max_bytes, max_frames=max_frames)
    return render_analysis(analysis, scene=sc, layout=render["layout"], view=render["view"], renderer=renderer,
                           trails=render["trails"], ghosts=render["ghosts"])


def _render_setup(scene: SceneLike, view: ViewLike, renderer, backend):
    """The scene resolved, the view checked and the renderer made, before any clip is read."""
    sc = resolve_scene(scene)
    if isinstance(view, str):
        parse_view(view)
    return sc, renderer if renderer is not None else get_renderer(backend)


def write_summary(summary: Summary, png_path: PathLike, json_path: PathLike | None = None) -> None:
    """Write the sheet (and the sidecar as JSON when ``json_path`` is given), atomically.

    The image's format is the one its suffix names: ``.png``, ``.jpg``/``.jpeg`` or
    ``.webp`` (:mod:`kaihara_kf.render.imagefile`); any other is a :class:`UsageError`
    before anything is written.
    """
    from .render.imagefile import write_image

    write_image(png_path, summary.png)
    if json_path is not None:
        atomic_write_text(json_path, sidecar_json(summary.sidecar))
