"""The comparison itself: two :class:`Version` s in, one :class:`MotionDiff` out.

1. Time (:func:`kaihara_kf.diff.align.line_up`): NEW's frames, OLD resampled at them.
2. Each pose is split into placement (root path, facing) and pose (root-relative,
   facing removed: :func:`kaihara_kf.diff.align.body_frames`).
3. Points are matched (:func:`kaihara_kf.diff.match.match_points`).
4. **Pose deviation** per frame and matched point: NEW's pose is laid on OLD's bone
   lengths — from the root outwards each matched point is put at its matched parent
   plus OLD's segment length along NEW's segment direction — and compared with OLD's
   point. With equal bone lengths this is exactly the distance between the two
   root-relative points; with a retarget, the length change is reported once, under
   the skeleton, instead of as a pose change in every frame.
5. **Placement deviation** per frame: how far OLD's pose moves when placed by NEW's
   root and facing instead of OLD's.
6. Frame ranges over the tolerance; the joints, body parts and bones (where a change
   starts: a bone that turned more than its parent bone) that moved most; skeleton
   and timing changes; the verdict's reasons.

numpy only; per matched point (about 25) one vectorised step over all frames.
"""

from __future__ import annotations

import numpy as np

from .align import body_frames, line_up, resample, turn
from .match import bone_name, match_points
from .model import (DEFAULT_TOLERANCE_M, PARTS, BoneTurn, ChangedRange, Correspondence, JointChange,
                    LengthChange, MotionDiff, PartChange, PlacementChange, PlacementFit, SkeletonChange,
                    TimingChange, Version)

__all__ = ["compare", "changed_ranges", "relay_on_old_lengths"]

#: Frames sampled for matching and for bone lengths (evenly over the compared span).
_SAMPLE = 600
#: Runs over the tolerance this many frames apart or closer are one range.
_MERGE_GAP = 2
#: How many joints / bones a range lists.
_TOP_JOINTS, _TOP_BONES = 5, 3


def _sample(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, max(n - 1, 0), min(max(n, 1), _SAMPLE)).astype(np.int64))


def relay_on_old_lengths(old: np.ndarray, new: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """NEW's pose on OLD's bone lengths.

    ``old``, ``new`` : (T, M, 3) matched root-relative positions; ``parent`` (M,) index of
    each point's matched parent (-1: placed where NEW has it). Returns (T, M, 3).
    """
    out = np.empty_like(new)
    for k in range(parent.size):  # parents come first
        p = parent[k]
        if p < 0:
            out[:, k] = new[:, k]
            continue
        seg_new = new[:, k] - new[:, p]
        length_new = np.linalg.norm(seg_new, axis=-1, keepdims=True)
        length_old = np.linalg.norm(old[:, k] - old[:, p], axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            laid = np.where(length_new > 1e-9, seg_new * (length_old / np.where(length_new > 0, length_new, 1.0)),
                            seg_new)
        out[:, k] = out[:, p] + laid
    return out


def changed_ranges(over: np.ndarray, gap: int = _MERGE_GAP) -> list[tuple[int, int]]:
    """Inclusive (start, end) index runs where ``over`` (T,) bool holds, runs ``gap`` apart merged."""
    idx = np.flatnonzero(over)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > gap + 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    ends = np.r_[idx[breaks], idx[-1]]
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def _segment_angles(old: np.ndarray, new: np.ndarray, parent: np.ndarray) -> np.ndarray:
    """(T, M) degrees each matched segment's direction turned, less its parent segment's turn (≥ 0)."""
    T, M = old.shape[:2]
    own = np.zeros((T, M))
    has = parent >= 0
    if has.any():
        so = old[:, has] - old[:, parent[has]]
        sn = new[:, has] - new[:, parent[has]]
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = (so * sn).sum(-1) / (np.linalg.norm(so, axis=-1) * np.linalg.norm(sn, axis=-1))
        own[:, has] = np.degrees(np.arccos(np.clip(np.nan_to_num(cos, nan=1.0), -1.0, 1.0)))
    up = np.where(has, parent, 0)
    rel = own - np.where(has, own[:, up], 0.0)
    rel[:, ~has] = 0.0
    return np.maximum(rel, 0.0)


def _bone_label(version: Version, points, stop: int) -> str:
    """OLD's bone names from ``points[0]`` up to (not including) ``stop``, joined with '+'."""
    names, p = [], int(points)
    parents = version.poses.parents
    while p >= 0 and p != stop:
        names.append(bone_name(version, p))
        p = int(parents[p])
    return "+".join(dict.fromkeys(names[::-1]))


class _Context:
    """The arrays one comparison shares between its report sections (not public)."""

    def __init__(self, old, new, match, dev, turns, lengths, new_frames, fps, tol):
        self.old, self.new, self.match = old, new, match
        self.dev, self.turns, self.lengths = dev, turns, lengths
        self.new_frames, self.fps, self.tol = new_frames, fps, tol

    def joints(self, rows: slice, top: int) -> tuple:
        dev = self.dev[rows]
        if not dev.size:
            return ()
        peak, at = dev.max(axis=0), dev.argmax(axis=0)
        order = [k for k in np.argsort(-peak, kind="stable") if peak[k] > self.tol][:top]
        m = self.match
        return tuple(JointChange(name=self.new.poses.names[m.new[k]], old_name=self.old.poses.names[m.old[k]],
                                 part=m.part[k], peak_m=float(peak[k]),
                                 frame=int(self.new_frames[rows][at[k]])) for k in order)

    def parts(self, rows: slice) -> tuple:
        dev = self.dev[rows]
        out = []
        for part in PARTS:
            cols = [k for k, p in enumerate(self.match.part) if p == part]
            if not cols or not dev.size:
                continue
            per_frame = dev[:, cols].max(axis=1)
            if per_frame.max() > self.tol:
                out.append(PartChange(part=part, peak_m=float(per_frame.max()),
                                      frame=int(self.new_frames[rows][int(per_frame.argmax())]),
                                      frames_over=int((per_frame > self.tol).sum())))
        return tuple(sorted(out, key=lambda c: -c.peak_m))

    def bones(self, rows: slice) -> tuple:
        turns = self.turns[rows]
        if not turns.size:
            return ()
        peak, at = turns.max(axis=0), turns.argmax(axis=0)
        # A turn matters when it moves the bone's end by more than the tolerance.
        moved = np.radians(peak) * self.lengths
        order = [k for k in np.argsort(-peak, kind="stable") if moved[k] > self.tol and peak[k] >= 1.0][:_TOP_BONES]
        m = self.match
        return tuple(BoneTurn(bone=_bone_label(self.old, m.old[k], m.old[m.parent[k]] if m.parent[k] >= 0 else -1),
                              part=m.part[k], turn_deg=float(peak[k]), frame=int(self.new_frames[rows][at[k]]))
                     for k in order)

    def range(self, a: int, b: int, per_frame: np.ndarray, detail: bool = True) -> ChangedRange:
        rows = slice(a, b + 1)
        k = a + int(per_frame[rows].argmax())
        f0, f1 = int(self.new_frames[a]), int(self.new_frames[b])
        return ChangedRange(start=f0, end=f1, start_s=f0 / self.fps, end_s=f1 / self.fps,
                            peak_m=float(per_frame[k]), peak_frame=int(self.new_frames[k]),
                            joints=self.joints(rows, _TOP_JOINTS) if detail else (),
                            parts=self.parts(rows) if detail else (),
                            bones=self.bones(rows) if detail else ())


def _partner_landmarks(old: Version, new: Version, match: Correspondence) -> dict:
    """NEW's landmarks, with each one OLD has a matched partner for replaced by that partner."""
    partner = {int(a): int(b) for a, b in zip(match.old, match.new)}
    out = dict(new.poses.landmarks)
    for name, a in old.poses.landmarks.items():
        if int(a) in partner:
            out[name] = partner[int(a)]
    return out


def _placement_fit(root_old: np.ndarray, root_new: np.ndarray, dyaw: np.ndarray) -> PlacementFit:
    """Rigid (turn about +y, shift) and similarity fits of OLD's root path onto NEW's."""
    if root_old.shape[0] == 0:
        return PlacementFit(0.0, (0.0, 0.0, 0.0), 1.0, 0.0, 0.0)
    mo, mn = root_old.mean(axis=0), root_new.mean(axis=0)
    co, cn = root_old - mo, root_new - mn
    spread = np.sqrt((co[:, [0, 2]] ** 2).sum(axis=1).mean())
    if spread > 0.1:  # a path to turn: Procrustes in the floor plane
        cross = (cn[:, 0] * co[:, 2] - cn[:, 2] * co[:, 0]).sum()
        phi = np.arctan2(cross, (cn[:, 0] * co[:, 0] + cn[:, 2] * co[:, 2]).sum())
    else:  # standing about: the facing says how it was turned
        phi = float(np.angle(np.exp(1j * dyaw).mean())) if dyaw.size else 0.0
    turned = turn(co[None], np.array([phi]))[0]
    t = mn - turn(mo[None, None], np.array([phi]))[0, 0]
    residual = float(np.linalg.norm(cn - turned, axis=-1).max())
    denom = float((turned ** 2).sum())
    scale = float((cn * turned).sum() / denom) if denom > 1e-12 else 1.0
    scaled_residual = float(np.linalg.norm(cn - scale * turned, axis=-1).max())
    return PlacementFit(yaw_deg=float(np.degrees(phi)), translation_m=tuple(float(v) for v in t), scale=scale,
                        residual_m=residual, scaled_residual_m=scaled_residual)


def _skeleton_change(old: Version, new: Version, match: Correspondence, o: np.ndarray, n: np.ndarray,
                     tol: float) -> tuple[SkeletonChange, np.ndarray]:
    """Bone-length changes of matched segments (medians over the sampled frames) and the lists."""
    par = match.parent
    lengths_old = np.zeros(par.size)
    changes = []
    has = np.flatnonzero(par >= 0)
    if has.size:
        lo = np.median(np.linalg.norm(o[:, has] - o[:, par[has]], axis=-1), axis=0)
        ln = np.median(np.linalg.norm(n[:, has] - n[:, par[has]], axis=-1), axis=0)
        lengths_old[has] = lo
        for k, a, b in zip(has, lo, ln):
            if abs(b - a) > tol:
                up_old = match.old[par[k]]
                changes.append(LengthChange(bone=_bone_label(old, match.old[k], up_old),
                                            new_bone=_bone_label(new, match.new[k], match.new[par[k]]),
                                            part=match.part[k], old_m=float(a), new_m=float(b)))
    changes.sort(key=lambda c: -abs(c.change_m))
    sk = SkeletonChange(matched_by=match.method, matched=match.n_matched, old_points=len(old.poses.names),
                        new_points=len(new.poses.names), renamed=match.renamed, removed=match.removed,
                        added=match.added, lengths=tuple(changes), lengths_checked=int(has.size))
    return sk, lengths_old


def _timing(old: Version, new: Version, timeline) -> TimingChange:
    nf, of = timeline.new_frames, timeline.old_frames
    if nf.size:
        old_only = (float(of[0]) / old.fps, float(old.n_frames - 1 - of[-1]) / old.fps)
        new_only = (float(nf[0]) / new.fps, float(new.n_frames - 1 - nf[-1]) / new.fps)
    else:
        old_only, new_only = (old.duration_s, 0.0), (new.duration_s, 0.0)
    return TimingChange(old_frames=old.n_frames, new_frames=new.n_frames, old_fps=old.fps, new_fps=new.fps,
                        old_duration_s=old.duration_s, new_duration_s=new.duration_s, offset_s=timeline.offset_s,
                        compared_frames=timeline.n_frames, old_only_s=old_only, new_only_s=new_only)


def _reasons(pose_max, ranges, placement: PlacementChange, skeleton: SkeletonChange, timing: TimingChange,
             tol: float) -> tuple:
    out = []
    if timing.compared_frames == 0:
        out.append("the versions share no moment to compare")
    if skeleton.matched < 2:
        out.append(f"the skeletons share {skeleton.matched} body point(s): nothing to compare the poses by")
    if pose_max > tol:
        out.append(f"pose changed by up to {pose_max * 100:.1f} cm in {len(ranges)} "
                   f"range{'s' if len(ranges) != 1 else ''}")
    if placement.max_m > tol:
        out.append(f"placement changed by up to {placement.max_m * 100:.1f} cm "
                   f"(root {placement.root_max_m * 100:.1f} cm, facing {placement.facing_max_deg:.1f}°)")
    if skeleton.lengths:
        out.append(f"{len(skeleton.lengths)} bone length{'s' if len(skeleton.lengths) != 1 else ''} changed")
    if skeleton.removed or skeleton.added:
        out.append(f"skeleton: {len(skeleton.removed)} point(s) removed, {len(skeleton.added)} added")
    if timing.duration_changed:
        out.append(f"duration {timing.old_duration_s:.3f} s -> {timing.new_duration_s:.3f} s")
    return tuple(out)


def compare(old: Version, new: Version, *, tolerance: float = DEFAULT_TOLERANCE_M) -> MotionDiff:
    """Compare two versions of a motion (see the module docstring for what is measured)."""
    from ..options import check_option

    tol = float(check_option("tolerance", tolerance))  # the option table's range, for library callers too
    tl = line_up(old.poses.positions, old.poses.landmarks, old.fps,
                 new.poses.positions, new.poses.landmarks, new.fps)
    old_pos, new_pos = resample(old.poses.positions, tl.old_frames), resample(new.poses.positions, tl.new_frames)
    ob = body_frames(old_pos, old.poses.landmarks)
    nb = body_frames(new_pos, new.poses.landmarks)
    s = _sample(tl.n_frames)
    match = match_points(old, new, ob.local[s], nb.local[s])
    # NEW's facing from the partners of OLD's landmarks: two resolvers may pick different
    # points for a hip, and the facing must mean the same in both versions.
    nb = body_frames(new_pos, _partner_landmarks(old, new, match))
    o, n = ob.local[:, match.old], nb.local[:, match.new]
    dev = np.linalg.norm(relay_on_old_lengths(o, n, match.parent) - o, axis=-1)
    raw = np.linalg.norm(n - o, axis=-1).max(axis=1) if match.n_matched else np.zeros(tl.n_frames)
    # Placement: OLD's pose put where NEW's root and facing say, against where OLD's say.
    world_old = turn(o, ob.yaw) + ob.root[:, None]
    world_new = turn(o, nb.yaw) + nb.root[:, None]
    place = np.linalg.norm(world_new - world_old, axis=-1).max(axis=1) if match.n_matched else np.zeros(tl.n_frames)
    root_offset = nb.root - ob.root
    dyaw = np.angle(np.exp(1j * (nb.yaw - ob.yaw)))
    skeleton, lengths_old = _skeleton_change(old, new, match, o[s], n[s], tol)
    ctx = _Context(old, new, match, dev, _segment_angles(o, n, match.parent), lengths_old, tl.frames,
                   new.fps, tol)
    per_frame = dev.max(axis=1) if dev.size else np.zeros(tl.n_frames)
    ranges = tuple(ctx.range(a, b, per_frame) for a, b in changed_ranges(per_frame > tol))
    everything = slice(0, tl.n_frames)
    placement = PlacementChange(
        max_m=float(place.max()) if place.size else 0.0, frame=int(tl.frames[place.argmax()]) if place.size else 0,
        root_max_m=float(np.linalg.norm(root_offset, axis=-1).max()) if place.size else 0.0,
        facing_max_deg=float(np.degrees(np.abs(dyaw)).max()) if place.size else 0.0,
        fit=_placement_fit(ob.root, nb.root, dyaw),
        ranges=tuple(ctx.range(a, b, place, detail=False) for a, b in changed_ranges(place > tol)))
    timing = _timing(old, new, tl)
    pose_max = float(per_frame.max()) if per_frame.size else 0.0
    return MotionDiff(old=old, new=new, tolerance_m=tol, timeline=tl, match=match, pose_deviation=dev,
                      raw_pose_deviation=raw, placement_deviation=place, root_offset=root_offset,
                      facing_change_deg=np.degrees(dyaw), ranges=ranges, joints=ctx.joints(everything, 8),
                      parts=ctx.parts(everything), placement=placement, skeleton=skeleton, timing=timing,
                      reasons=_reasons(pose_max, ranges, placement, skeleton, timing, tol))
