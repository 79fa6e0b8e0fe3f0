"""A diff as data (JSON) and as a Markdown block for a pull-request comment.

:func:`diff_report` is the JSON-able dict ``--json`` prints and writes;
:func:`markdown_block` the Markdown: one verdict line, a table of the changed ranges
(frames, time, largest change, body parts, joints, bones turned), the picture by a
relative link, then details (placement, skeleton, timing) folded away. Pure
functions of a :class:`~kaihara_kf.diff.model.MotionDiff`; no rendering imports.
"""

from __future__ import annotations

import html
from urllib.parse import quote

from .model import ChangedRange, MotionDiff

__all__ = ["diff_report", "markdown_block", "verdict_line", "md_text", "picture_link", "batch_markdown", "batch_report",
           "FORMAT"]

#: The JSON's ``format`` (a reader checks it before trusting the keys).
FORMAT = "kaihara_kf.diff/1"
_MAX_ROWS = 12
_MAX_NAMES = 8


def _m(x: float) -> float:
    return round(float(x), 5)


def _s(x: float) -> float:
    return round(float(x), 6)


def _cm(x: float) -> str:
    return f"{float(x) * 100:.1f} cm"


def md_text(text) -> str:
    """Text for Markdown (a table cell too): one line, HTML-escaped, specials and pipes backslashed."""
    s = html.escape(" ".join(str(text).split()), quote=False)
    return "".join("\\" + c if c in "\\`*_[]#|~!" else c for c in s)


def _code(text) -> str:
    """Inline code for a file name (backticks inside become quotes; pipes escaped for tables)."""
    return "`" + " ".join(str(text).split()).replace("`", "'").replace("|", "\\|") + "`"


# --- JSON -------------------------------------------------------------------------------------


def _version(v) -> dict:
    return {"label": v.label, "source": v.clip.source, "format": v.clip.skeleton.convention,
            "frames": v.n_frames, "fps": v.fps, "duration_s": _s(v.duration_s), "points": len(v.poses.names)}


def _range(r: ChangedRange) -> dict:
    return {"start": r.start, "end": r.end, "frames": r.n_frames, "start_s": _s(r.start_s), "end_s": _s(r.end_s),
            "peak_m": _m(r.peak_m), "peak_frame": r.peak_frame,
            "joints": [{"name": j.name, "old_name": j.old_name, "part": j.part, "peak_m": _m(j.peak_m),
                        "frame": j.frame} for j in r.joints],
            "parts": [{"part": p.part, "peak_m": _m(p.peak_m), "frame": p.frame, "frames_over": p.frames_over}
                      for p in r.parts],
            "bones": [{"bone": b.bone, "part": b.part, "turn_deg": round(b.turn_deg, 3), "frame": b.frame}
                      for b in r.bones]}


def diff_report(result: MotionDiff, *, picture: str | None = None, plot: str | None = None,
                per_frame: bool = True) -> dict:
    """The JSON-able report of a diff (``picture``/``plot``: paths to record, as given)."""
    r, t, sk, pl = result, result.timing, result.skeleton, result.placement
    per = r.pose_per_frame
    top = r.joints[0] if r.joints else None
    out = {
        "format": FORMAT,
        "verdict": "same" if r.same else "different",
        "exit_status": r.exit_status,
        "summary": verdict_line(r),
        "reasons": list(r.reasons),
        "tolerance_m": r.tolerance_m,
        "old": _version(r.old),
        "new": _version(r.new),
        "timing": {"rate_changed": t.rate_changed, "duration_changed": t.duration_changed,
                   "compared_moments": t.compared_frames, "compared_fps": r.timeline.rate,
                   "offset_s": _s(t.offset_s), "old_only_s": [_s(x) for x in t.old_only_s],
                   "new_only_s": [_s(x) for x in t.new_only_s]},
        "pose": {"max_m": _m(per.max()) if per.size else 0.0,
                 "frame": int(r.timeline.frames[per.argmax()]) if per.size else None,
                 "joint": top.name if top else None,
                 "frames_over": int((per > r.tolerance_m).sum()),
                 "raw_max_m": _m(r.raw_pose_deviation.max()) if r.raw_pose_deviation.size else 0.0},
        "placement": {"max_m": _m(pl.max_m), "frame": pl.frame, "root_max_m": _m(pl.root_max_m),
                      "facing_max_deg": round(pl.facing_max_deg, 3),
                      "fit": {"yaw_deg": round(pl.fit.yaw_deg, 4),
                              "translation_m": [_m(x) for x in pl.fit.translation_m],
                              "scale": round(pl.fit.scale, 6), "residual_m": _m(pl.fit.residual_m),
                              "scaled_residual_m": _m(pl.fit.scaled_residual_m)},
                      "ranges": [{"start": x.start, "end": x.end, "start_s": _s(x.start_s), "end_s": _s(x.end_s),
                                  "peak_m": _m(x.peak_m), "peak_frame": x.peak_frame} for x in pl.ranges]},
        "ranges": [_range(x) for x in r.ranges],
        "joints": [{"name": j.name, "old_name": j.old_name, "part": j.part, "peak_m": _m(j.peak_m), "frame": j.frame}
                   for j in r.joints],
        "parts": [{"part": p.part, "peak_m": _m(p.peak_m), "frame": p.frame, "frames_over": p.frames_over}
                  for p in r.parts],
        "skeleton": {"matched_by": sk.matched_by, "matched": sk.matched, "old_points": sk.old_points,
                     "new_points": sk.new_points, "renamed": [{"old": a, "new": b} for a, b in sk.renamed],
                     "removed": list(sk.removed), "added": list(sk.added),
                     "lengths_checked": sk.lengths_checked,
                     "lengths": [{"bone": c.bone, "new_bone": c.new_bone, "part": c.part, "old_m": _m(c.old_m),
                                  "new_m": _m(c.new_m), "change_m": _m(c.change_m)} for c in sk.lengths]},
    }
    if picture is not None:
        out["picture"] = picture
    if plot is not None:
        out["plot"] = plot
    if per_frame:
        out["per_frame"] = {"frames": [int(f) for f in r.timeline.frames],
                            "pose_m": [_m(x) for x in per], "placement_m": [_m(x) for x in r.placement_deviation]}
    return out


# --- the verdict line -----------------------------------------------------------------------


def _parts_text(parts, limit: int = 3) -> str:
    return ", ".join(p.part for p in parts[:limit]) or "no single part"


def _pose_text(r: MotionDiff) -> str:
    if not r.ranges:
        return "unchanged"
    n = len(r.ranges)
    where = f"frames {r.ranges[0].start}–{r.ranges[0].end}" if n == 1 else f"{n} ranges"
    peak = max(x.peak_m for x in r.ranges)
    return f"{where}, up to {_cm(peak)} ({_parts_text(r.parts)})"


def _placement_text(r: MotionDiff) -> str:
    pl, tol, fit = r.placement, r.tolerance_m, r.placement.fit
    if pl.max_m <= tol:
        return "unchanged"
    root = f"root up to {_cm(pl.root_max_m)}"
    if pl.root_max_m <= tol:
        root = ""
    elif fit.residual_m <= tol:  # one turn and shift of the whole path explains it
        bits = [f"turned {fit.yaw_deg:+.1f}°"] if abs(fit.yaw_deg) >= 0.1 else []
        shift = sum(x * x for x in fit.translation_m) ** 0.5
        if shift > tol:
            bits.append(f"moved {shift:.2f} m")
        root = " and ".join(bits) + " as a whole" if bits else root
    elif fit.scaled_residual_m <= tol and abs(fit.scale - 1.0) > 1e-3:
        root = f"root path scaled ×{fit.scale:.3f}"
    # Facing left over once the whole-path turn is taken out.
    left = r.facing_change_deg - fit.yaw_deg if fit.residual_m <= tol else r.facing_change_deg
    left = abs(((left + 180.0) % 360.0) - 180.0)
    facing = f"facing up to {left.max():.1f}°" if left.size and left.max() >= 0.5 else ""
    return ", ".join(x for x in (root, facing) if x) or f"up to {_cm(pl.max_m)}"


def _skeleton_text(r: MotionDiff) -> str:
    sk = r.skeleton
    bits = []
    if sk.lengths:
        bits.append(f"{len(sk.lengths)} bone length{'s' if len(sk.lengths) != 1 else ''}")
    if sk.removed:
        bits.append(f"{len(sk.removed)} removed")
    if sk.added:
        bits.append(f"{len(sk.added)} added")
    text = ", ".join(bits) if bits else "unchanged"
    if sk.renamed and sk.matched_by != "geometry":
        text += f" ({len(sk.renamed)} renamed)"
    return text


def _timing_text(r: MotionDiff) -> str:
    t = r.timing
    bits = []
    if t.rate_changed:
        bits.append(f"rate {t.old_fps:g} → {t.new_fps:g} fps")
    slack = 1.0 / min(t.old_fps, t.new_fps)
    for what, (before, after) in (("cut", t.old_only_s), ("added", t.new_only_s)):
        if before >= slack - 1e-9:
            bits.append(f"{before:.2f} s {what} at the start")
        if after >= slack - 1e-9:
            bits.append(f"{after:.2f} s {what} at the end")
    if not bits and t.duration_changed:
        bits.append(f"duration {t.old_duration_s:.2f} → {t.new_duration_s:.2f} s")
    return ", ".join(bits) or "unchanged"


def verdict_line(r: MotionDiff, name: str | None = None) -> str:
    """One line: same or changed, then pose · placement · skeleton · timing."""
    who = f"{name}: " if name else ""
    if r.same:
        extra = _timing_text(r)
        return (f"{who}same motion within {_cm(r.tolerance_m)}"
                + (f" ({extra})" if extra != "unchanged" else ""))
    return (f"{who}changed — pose: {_pose_text(r)} · placement: {_placement_text(r)} · "
            f"skeleton: {_skeleton_text(r)} · timing: {_timing_text(r)}")


# --- Markdown ------------------------------------------------------------------------------------


def _range_row(x: ChangedRange) -> str:
    joints = ", ".join(f"{md_text(j.name)} {_cm(j.peak_m)}" for j in x.joints[:3]) or "—"
    bones = ", ".join(f"{md_text(b.bone)} {b.turn_deg:.0f}°" for b in x.bones) or "—"
    parts = ", ".join(md_text(p.part) for p in x.parts) or "—"
    frames = f"{x.start}–{x.end}" if x.end > x.start else f"{x.start}"
    return (f"| {frames} | {x.start_s:.2f}–{x.end_s:.2f} s | {_cm(x.peak_m)} at {x.peak_frame} | {parts} | "
            f"{joints} | {bones} |")


def _details(r: MotionDiff) -> list[str]:
    sk, pl, t = r.skeleton, r.placement, r.timing
    out = [f"- versions: OLD {_code(r.old.label)} ({t.old_frames} frames at {t.old_fps:g} fps), "
           f"NEW {_code(r.new.label)} ({t.new_frames} frames at {t.new_fps:g} fps); "
           f"{t.compared_frames} moments compared at {r.timeline.rate:g} fps"
           + (f", OLD {t.offset_s:+.3f} s" if t.offset_s else ""),
           f"- points matched by {sk.matched_by}: {sk.matched}"]
    fit = pl.fit
    if pl.max_m <= r.tolerance_m:
        out.append(f"- placement: unchanged (root within {_cm(pl.root_max_m)}, facing {pl.facing_max_deg:.1f}°)")
    else:
        out.append(f"- placement: up to {_cm(pl.max_m)} (root {_cm(pl.root_max_m)}, facing "
                   f"{pl.facing_max_deg:.1f}°); the best turn {fit.yaw_deg:+.2f}° and shift "
                   f"({', '.join(f'{v:.3f}' for v in fit.translation_m)}) m leave {_cm(fit.residual_m)}, "
                   f"with the path scaled ×{fit.scale:.4f} {_cm(fit.scaled_residual_m)}")
    if sk.lengths:
        shown = ", ".join(f"{md_text(c.bone)} {c.old_m * 100:.1f} → {c.new_m * 100:.1f} cm"
                          for c in sk.lengths[:_MAX_NAMES])
        more = f" (and {len(sk.lengths) - _MAX_NAMES} more)" if len(sk.lengths) > _MAX_NAMES else ""
        out.append(f"- bone lengths: {shown}{more}")
    for what, names in (("removed (no place in NEW)", sk.removed), ("added (no place in OLD)", sk.added)):
        if names:
            out.append(f"- {what}: {', '.join(md_text(n) for n in names)}")
    if sk.renamed:
        shown = ", ".join(f"{md_text(a)} → {md_text(b)}" for a, b in sk.renamed[:_MAX_NAMES])
        more = f" (and {len(sk.renamed) - _MAX_NAMES} more)" if len(sk.renamed) > _MAX_NAMES else ""
        out.append(f"- renamed: {shown}{more}")
    raw = float(r.raw_pose_deviation.max()) if r.raw_pose_deviation.size else 0.0
    if sk.lengths:
        out.append(f"- joint positions without the bone-length change taken out differ by up to {_cm(raw)}")
    return out


def markdown_block(result: MotionDiff, *, name: str | None = None, picture: str | None = None,
                   heading: str = "####") -> str:
    """The Markdown for one diff. ``picture``: a link (relative path or URL) to the sheet image."""
    r = result
    name = name or r.new.clip.name or "motion"
    verdict = "same" if r.same else "changed"
    lines = [f"{heading} {_code(name)}: {verdict}", "", md_text(verdict_line(r)), ""]
    if r.ranges:
        lines += ["| frames | time | largest change | body parts | joints | bones turned |",
                  "|---|---|---|---|---|---|"]
        lines += [_range_row(x) for x in r.ranges[:_MAX_ROWS]]
        if len(r.ranges) > _MAX_ROWS:
            lines.append(f"| … | {len(r.ranges) - _MAX_ROWS} more ranges in the JSON report | | | | |")
        lines.append("")
    if picture:
        lines += [f"![what changed in {md_text(name)}]({quote(picture, safe='/:#?=&%')})", ""]
    lines += ["<details><summary>details</summary>", "", *_details(r), "", "</details>", ""]
    return "\n".join(lines)


# --- a batch against a base ------------------------------------------------------------------


def picture_link(picture, md_dir, *, image_url: str | None = None, image_root=None) -> str:
    """How the Markdown links a picture: relative to the Markdown's folder, or under ``image_url``."""
    import os
    from pathlib import Path

    if image_url:
        rel = os.path.relpath(picture, image_root) if image_root is not None else Path(picture).name
        return image_url.rstrip("/") + "/" + Path(rel).as_posix()
    return Path(os.path.relpath(picture, md_dir)).as_posix()


def batch_markdown(batch, md_dir, *, image_url: str | None = None, image_root=None) -> str:
    """One Markdown summary of a :class:`~kaihara_kf.diff.batch.BatchResult`: changed clips with
    their blocks, new and removed clips listed, unchanged clips counted, failures tabled."""
    by = {s: [i for i in batch.items if i.status == s] for s in ("changed", "new", "removed", "same", "failed")}
    n_changed = len(by["changed"]) + len(by["new"]) + len(by["removed"])
    title = (f"### What changed: {n_changed} of {len(batch.items)} clip{'s' if len(batch.items) != 1 else ''} "
             f"against {_code(batch.base.describe())}")
    counts = [f"{len(by['changed'])} changed", f"{len(by['new'])} new", f"{len(by['removed'])} removed",
              f"{len(by['same'])} unchanged (within {_cm(batch.tolerance_m)})"]
    if by["failed"]:
        counts.append(f"{len(by['failed'])} failed to read")
    lines = [title, "", ", ".join(counts) + ".", ""]
    if not batch.items:
        lines += ["No motion files changed.", ""]
    for item in by["changed"]:
        link = picture_link(item.picture, md_dir, image_url=image_url, image_root=image_root) if item.picture else None
        lines.append(markdown_block(item.result, name=item.path, picture=link, heading="####"))
    for status, title in (("new", "New clips"), ("removed", "Removed clips")):
        if by[status]:
            lines += [f"#### {title}", ""]
            for item in by[status]:
                v = item.version
                about = f" ({v.n_frames} frames at {v.fps:g} fps, {v.duration_s:.2f} s)" if v is not None else ""
                lines.append(f"- {_code(item.path)}{about}")
            lines.append("")
    if by["failed"]:
        lines += [f"**Failed ({len(by['failed'])})**", "", "| clip | message |", "|---|---|"]
        lines += [f"| {_code(i.path)} | {md_text(i.error)} |" for i in by["failed"]]
        lines.append("")
    lines += [f"- {md_text(n)}" for n in batch.notes]
    return "\n".join(lines).rstrip("\n") + "\n"


def batch_report(batch, *, pictures_relative_to=None) -> dict:
    """The JSON-able report of a batch: counts, and per clip its status and (changed) report."""
    import os

    items = []
    for item in batch.items:
        entry = {"path": item.path, "status": item.status}
        if item.error:
            entry["error"] = item.error
        if item.result is not None:
            pic = None
            if item.picture is not None:
                pic = (os.path.relpath(item.picture, pictures_relative_to) if pictures_relative_to
                       else str(item.picture))
            entry["diff"] = diff_report(item.result, picture=pic, per_frame=False)
        if item.version is not None:
            entry["frames"], entry["fps"] = item.version.n_frames, item.version.fps
        items.append(entry)
    return {"format": FORMAT, "base": {"kind": batch.base.kind, "spec": batch.base.spec,
                                       "commit": batch.base.commit},
            "tolerance_m": batch.tolerance_m, "exit_status": batch.exit_code,
            "counts": {s: batch.count(s) for s in ("changed", "new", "removed", "same", "failed")},
            "items": items, "notes": list(batch.notes)}
