"""The composition of the stages; the one place the CLI, archive and service call.

read → kinematics → features → selection   (:func:`analyse`)
                 → camera → meshing → rendering → sheet   (:func:`render_analysis`)
"""

from __future__ import annotations

from dataclasses import dataclass

from .model import Clip, FeatureMatrix, Poses, Selection

__all__ = ["Analysis", "load_clip", "analyse", "analyse_file", "keyframes_report"]


@dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the selection stage knows about one clip."""

    clip: Clip
    poses: Poses
    features: FeatureMatrix
    selection: Selection


def load_clip(motion, skeleton=None, *, fps=None, unit=None, up=None, mapping=None) -> Clip:
    from .io import ReadOptions, read_motion

    return read_motion(motion, skeleton, ReadOptions(fps=fps, unit=unit, up=up, mapping=mapping))


def analyse(clip: Clip, *, count=None, delta=None, gamma=None, max_count=None) -> Analysis:
    """Kinematics, features and keyframe selection for a clip.

    ``delta``/``gamma`` are in frames (see :mod:`kaihara_kf.selection` for the
    measured defaults); ``count=None`` chooses the count adaptively.
    """
    from .features import compute_features
    from .kinematics import forward_kinematics
    from .selection import select_keyframes

    poses = forward_kinematics(clip)
    features = compute_features(poses)
    selection = select_keyframes(
        features.values, count=count, delta=delta, gamma=gamma, fps=clip.fps, max_count=max_count
    )
    return Analysis(clip=clip, poses=poses, features=features, selection=selection)


def analyse_file(motion, skeleton=None, *, fps=None, unit=None, up=None, mapping=None, **select) -> Analysis:
    return analyse(load_clip(motion, skeleton, fps=fps, unit=unit, up=up, mapping=mapping), **select)


def keyframes_report(analysis: Analysis) -> dict:
    """The JSON-able keyframe summary shared by ``select --json``, sidecars and the service."""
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
        },
        "ground_m": round(float(analysis.features.ground), 6),
        "warnings": list(clip.warnings),
    }


# --- rendering composition (render_analysis, summarize) follows below ----------
