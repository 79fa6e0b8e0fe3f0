"""Score keyframe selections: events hit, interpolation error, gaps, closest pair, count.

    python benchmarks/score_events.py [--clips] [--time] [--long FRAMES] [--sweep] [--cmu DIR] [--external DIR]

For every clip in ``../shared/data/cmu/`` and ``../shared/data/external/`` (files that do
not read are listed with the reason) and each method in ``selection.METHODS``, at two
counts — the events' own count (as many keyframes as detected events) and the adaptive
count — against evenly spaced frames of the same count:

* hit — detected events (``kaihara_kf/events.py``) with a keyframe within ±0.1 s: all, and
  contact (touch-down, lift-off) / apex / crouch (deepest, start) / pass / chest (raise,
  lower) separately;
* held-out hit — events of the same definitions with other thresholds (:data:`HELD_OUT`,
  never seen by any selection) hit within ±0.1 s, and the events hit within ±0.05 s: a
  selection that only matched its own detector's frames would fall on these;
* err ÷ even — mean root-relative joint error of linear interpolation between keyframes
  (held before the first and after the last; computed here, not by the library) over that
  of evenly spaced frames: mean and worst clip;
* gap — largest gap between consecutive keyframes in even spacings (frames / count);
  closest — smallest distance between two keyframes (s); K ÷ events.

``--clips`` prints the per-clip tables; ``--time`` times selection on a 16,000-frame clip
(CMU clips joined end to end) against ``uniform`` in the same run; ``--long FRAMES`` times
every method (and its peak traced memory) on one CMU clip tiled to FRAMES frames, and
exits; ``--sweep`` prints ``logical``'s totals over a range of its two weights.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from kaihara_kf import selection  # noqa: E402
from kaihara_kf.errors import KaiharaError  # noqa: E402
from kaihara_kf.events import GROUPS, Thresholds, detect_events  # noqa: E402
from kaihara_kf.features import compute_features  # noqa: E402
from kaihara_kf.kinematics import forward_kinematics  # noqa: E402
from kaihara_kf.pipeline import body_relative_positions, load_clip  # noqa: E402
from kaihara_kf.selection import logical as logical_method  # noqa: E402

TOLERANCE_S = 0.1
TIGHT_S = 0.05
#: The held-out detector: the same definitions with other, equally plausible constants.
HELD_OUT = Thresholds(foot_on_m=0.08, foot_off_m=0.12, foot_slow_m_s=0.5, foot_fast_m_s=0.8, hand_on_m=0.08,
                      hand_off_m=0.12, pass_m=0.05, min_phase_s=0.1, flight_low_g=0.6, flight_high_g=1.4,
                      crouch_drop_m=0.10, dip_m=0.05, onset_fraction=0.2, crouch_window_s=1.0)


def _skeleton_for(path: Path):
    """HDM05 names its skeleton by subject (HDM_bd.asf for HDM_bd_*.amc): find it."""
    if path.suffix.lower() != ".amc":
        return None
    parts = path.stem.split("_")
    for n in range(len(parts) - 1, 0, -1):
        asf = path.with_name("_".join(parts[:n]) + ".asf")
        if asf.is_file():
            return asf
    return None


def load_all(folders):
    clips, skipped = [], []
    for folder, group in folders:
        if folder is None or not Path(folder).is_dir():
            continue
        files = sorted(p for p in Path(folder).rglob("*") if p.suffix.lower() in (".amc", ".bvh"))
        for f in files:
            name = f.stem if group == "cmu" else f"{f.parent.name}/{f.stem}"
            try:
                clip = load_clip(f, _skeleton_for(f))
                poses = forward_kinematics(clip)
                feats = compute_features(poses)
            except KaiharaError as exc:
                skipped.append((name, str(exc)[:110]))
                continue
            clips.append(dict(name=name, group=group, clip=clip, feats=feats, rel=body_relative_positions(poses),
                              events=detect_events(poses, feats), held_out=detect_events(poses, feats, HELD_OUT)))
    return clips, skipped


def interp_error_cm(rel, keys) -> float:
    """Mean over frames and points of |point − its linear interpolation| (cm)."""
    keys = np.unique(keys)
    t = np.arange(rel.shape[0])
    i = np.clip(np.searchsorted(keys, t, side="right") - 1, 0, keys.size - 1)
    j = np.minimum(i + 1, keys.size - 1)
    a, b = keys[i], keys[j]
    u = np.clip((t - a) / np.maximum(b - a, 1), 0.0, 1.0)[:, None, None]
    return float(np.linalg.norm(rel - (rel[a] + u * (rel[b] - rel[a])), axis=2).mean() * 100.0)


def hits(events, keys, tol: int, kinds=None) -> tuple[int, int]:
    at = np.array([e.frame for e in events if kinds is None or e.kind in kinds], dtype=np.int64)
    if at.size == 0:
        return 0, 0
    keys = np.sort(np.asarray(keys))
    pos = np.searchsorted(keys, at)
    near = np.minimum(np.abs(at - keys[np.clip(pos - 1, 0, keys.size - 1)]), np.abs(at - keys[np.clip(pos, 0, keys.size - 1)]))
    return int(np.sum(near <= tol)), int(at.size)


def measure(c, keys):
    fps, n = c["clip"].fps, c["clip"].n_frames
    keys = np.sort(np.asarray(keys))
    tol, tight = int(round(TOLERANCE_S * fps)), int(round(TIGHT_S * fps))
    spacing = n / keys.size
    row = dict(k=int(keys.size), err=interp_error_cm(c["rel"], keys),
               gap=float(np.diff(keys).max() / spacing) if keys.size > 1 else 0.0,
               closest=float(np.diff(keys).min() / fps) if keys.size > 1 else np.inf)
    row["hit"] = hits(c["events"], keys, tol)
    row["tight"] = hits(c["events"], keys, tight)
    row["held"] = hits(c["held_out"], keys, tol)
    for group, kinds in GROUPS.items():
        row[group] = hits(c["events"], keys, tol, kinds)
    return row


def events_count(c):
    return max(1, len(c["events"]))


def run(clips, methods, count_rule):
    """rows[name][method] = measurement, with 'even': evenly spaced frames of the same count."""
    rows = {}
    for c in clips:
        r = rows.setdefault(c["name"], {})
        for m in methods:
            sel = selection.select_keyframes(c["feats"].values, count=count_rule(c), fps=c["clip"].fps, method=m,
                                             positions=c["rel"], events=c["events"])
            r[m] = measure(c, sel.keyframes)
            r[m]["even"] = measure(c, selection.uniform_frames(c["clip"].n_frames, sel.count))
    return rows


def _rate(pairs):
    h, n = sum(p[0] for p in pairs), sum(p[1] for p in pairs)
    return h / n if n else float("nan"), n


def totals(rows, clips, method, group):
    names = [c["name"] for c in clips if c["group"] == group and c["events"]]
    rs = [rows[n][method] for n in names]
    ratios = [r["err"] / max(r["even"]["err"], 1e-9) for r in rs]
    per_clip_hit = [r["hit"][0] / r["hit"][1] for r in rs]
    out = dict(clips=len(rs), ratio_mean=float(np.mean(ratios)), ratio_max=float(np.max(ratios)),
               gap=max(r["gap"] for r in rs), closest=min(r["closest"] for r in rs),
               k_per_event=float(np.mean([r["k"] / r["hit"][1] for r in rs])),
               clip_hit=float(np.mean(per_clip_hit)), worst_hit=float(np.min(per_clip_hit)))
    for key in ("hit", "tight", "held") + tuple(GROUPS):
        out[key] = _rate([r[key] for r in rs])[0]
    out["even_hit"] = _rate([r["even"]["hit"] for r in rs])[0]
    return out


def _pct(x):
    return "–" if x != x else f"{x:.0%}"


def print_totals(title, rows, clips, methods):
    print(f"#### {title}")
    print()
    print("| clips | method | hit | per clip (mean, worst) | even hit | contact | apex | crouch | pass | chest "
          "| ±0.05 s | held-out | err ÷ even (mean, worst) | max gap | closest s | K ÷ events |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for group in ("cmu", "external", "sample"):
        if not any(c["group"] == group and c["events"] for c in clips):
            continue
        for m in methods:
            t = totals(rows, clips, m, group)
            print(f"| {group} ({t['clips']}) | {m} | {_pct(t['hit'])} | {_pct(t['clip_hit'])}, {_pct(t['worst_hit'])} | "
                  f"{_pct(t['even_hit'])} | {_pct(t['contact'])} | {_pct(t['apex'])} | {_pct(t['crouch'])} | "
                  f"{_pct(t['pass'])} | {_pct(t['chest'])} | {_pct(t['tight'])} | {_pct(t['held'])} | "
                  f"{t['ratio_mean']:.2f}, {t['ratio_max']:.2f} | {t['gap']:.2f} | {t['closest']:.3f} | "
                  f"{t['k_per_event']:.2f} |")
    print()


def print_clips(title, rows, clips, methods):
    print(f"<details><summary>Per clip, {title}</summary>")
    print()
    print("| clip | frames | events | method | K | hit | even hit | held-out | err cm | even err cm | err ÷ even "
          "| max gap | closest s |")
    print("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for c in clips:
        for m in methods:
            r = rows[c["name"]][m]
            e = r["even"]

            def frac(p):
                return f"{p[0]}/{p[1]}" if p[1] else "–"
            print(f"| {c['name']} | {c['clip'].n_frames} | {len(c['events'])} | {m} | {r['k']} | {frac(r['hit'])} | "
                  f"{frac(e['hit'])} | {frac(r['held'])} | {r['err']:.2f} | {e['err']:.2f} | "
                  f"{r['err'] / max(e['err'], 1e-9):.2f} | {r['gap']:.2f} | {r['closest']:.3f} |")
    print()
    print("</details>")
    print()


def sweep(clips):
    """``logical``'s totals on the CMU clips over its two weights, at the events' count and adaptive."""
    cmu = [c for c in clips if c["group"] == "cmu"]
    saved = (logical_method.HIT_REWARD, logical_method.DISTANCE_COST)
    print("logical sweep on CMU (events' count | adaptive count):")
    print()
    print("| hit reward | distance cost | hit | held-out | ±0.05 s | err ÷ even mean | worst | hit (adaptive) "
          "| held-out | err ÷ even mean |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for reward in (0.5, 1.0, 2.0, 4.0, 8.0, 32.0):
        for cost in (0.0, 0.25, 1.0):
            if cost >= reward:
                continue
            logical_method.HIT_REWARD, logical_method.DISTANCE_COST = reward, cost
            te = totals(run(cmu, ["logical"], events_count), cmu, "logical", "cmu")
            ta = totals(run(cmu, ["logical"], lambda c: None), cmu, "logical", "cmu")
            print(f"| {reward:g} | {cost:g} | {_pct(te['hit'])} | {_pct(te['held'])} | {_pct(te['tight'])} | "
                  f"{te['ratio_mean']:.3f} | {te['ratio_max']:.3f} | {_pct(ta['hit'])} | {_pct(ta['held'])} | "
                  f"{ta['ratio_mean']:.3f} |", flush=True)
    logical_method.HIT_REWARD, logical_method.DISTANCE_COST = saved
    print()


def _joined(clips, frames: int):
    cmu = [c for c in clips if c["group"] == "cmu" and c["rel"].shape[1] == clips[0]["rel"].shape[1]]
    feats, rel, events, start = [], [], [], 0
    for c in cmu:
        feats.append(c["feats"].values)
        rel.append(c["rel"])
        events += [replace(e, frame=e.frame + start) for e in c["events"]]
        start += c["rel"].shape[0]
    events = [e for e in events if e.frame < frames]
    return np.concatenate(feats)[:frames], np.concatenate(rel)[:frames], events


def timing(clips):
    """Selection time on 16,000 frames of CMU clips joined end to end, their events shifted along.

    Wall time on a shared machine is inflated by other processes; the process's CPU time is
    printed beside it, and every method against ``uniform`` in the same run.
    """
    feats, rel, events = _joined(clips, 16000)
    print(f"selection on {feats.shape[0]} frames ({len(events)} events), adaptive count (best of 3):")
    print()
    print("| method | K | wall ms | CPU ms | CPU / uniform |")
    print("|---|---:|---:|---:|---:|")
    base = None
    for m in ("uniform",) + tuple(x for x in selection.METHODS if x != "uniform"):
        wall = cpu = np.inf
        for _ in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            sel = selection.select_keyframes(feats, fps=120.0, method=m, positions=rel, events=events)
            wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
        base = base or cpu
        print(f"| {m} | {sel.count} | {wall * 1000:.0f} | {cpu * 1000:.0f} | {cpu / base:.1f} |")
    print()


def timing_long(clips, frames: int):
    """Selection time and peak traced memory on a ``frames``-long clip: one CMU clip tiled
    (played forwards then backwards, so the joins are continuous) with its events tiled the
    same way, every method in the same run. The peak (tracemalloc) is what the selection
    allocates beyond its inputs.
    """
    import tracemalloc

    c = next(c for c in clips if c["group"] == "cmu")
    n = c["rel"].shape[0]
    reps = -(-frames // n)
    idx = np.concatenate([np.arange(n)[:: 1 if r % 2 == 0 else -1] for r in range(reps)])[:frames]
    feats, rel = np.ascontiguousarray(c["feats"].values[idx]), np.ascontiguousarray(c["rel"][idx])
    base_ev = np.array([e.frame for e in c["events"]], dtype=np.int64)
    events = np.concatenate([r * n + (base_ev if r % 2 == 0 else n - 1 - base_ev) for r in range(reps)])
    events = np.sort(events[events < frames])
    print(f"selection on {frames} frames ({c['name']} tiled; positions {rel.nbytes / 1e6:.0f} MB; "
          f"{events.size} events), adaptive count:")
    print()
    print("| method | wall s | CPU s | CPU / uniform | peak MB |")
    print("|---|---:|---:|---:|---:|")
    base = None
    for m in ("uniform",) + tuple(x for x in selection.METHODS if x != "uniform"):
        tracemalloc.start()
        t0, c0 = time.perf_counter(), time.process_time()
        selection.select_keyframes(feats, fps=120.0, method=m, positions=rel, events=events)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        base = base or cpu
        print(f"| {m} | {wall:.2f} | {cpu:.2f} | {cpu / base:.1f} | {peak / 1e6:.0f} |")
    print()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cmu", default=str(REPO.parent / "shared" / "data" / "cmu"))
    ap.add_argument("--external", default=str(REPO.parent / "shared" / "data" / "external"))
    ap.add_argument("--clips", action="store_true", help="per-clip tables")
    ap.add_argument("--time", action="store_true")
    ap.add_argument("--sweep", action="store_true")
    ap.add_argument("--long", type=int, metavar="FRAMES", help="time selection on a tiled clip this long and exit")
    args = ap.parse_args()
    clips, skipped = load_all([(args.cmu, "cmu"), (args.external, "external"), (str(REPO / "assets"), "sample")])
    methods = list(selection.METHODS)
    if args.long:
        timing_long(clips, args.long)
        return 0
    if args.time:
        timing(clips)
    if args.sweep:
        sweep(clips)
    print(f"logical: hit reward {logical_method.HIT_REWARD:g}, distance cost {logical_method.DISTANCE_COST:g}, "
          f"min separation {selection.MIN_SEPARATION_S:g} s; gap ≤ {selection.MAX_GAP_SPACINGS:g}, ends ≤ "
          f"{selection.MAX_END_SPACINGS:g} spacings; hit = event with a keyframe within ±{TOLERANCE_S} s")
    print()
    for name, why in skipped:
        print(f"skipped {name}: {why}")
    if skipped:
        print()
    at_events = run(clips, methods, events_count)
    adaptive = run(clips, methods, lambda c: None)
    print_totals("At the events' count (K = detected events)", at_events, clips, methods)
    print_totals("At the adaptive count", adaptive, clips, methods)
    if args.clips:
        print_clips("the events' count", at_events, clips, methods)
        print_clips("the adaptive count", adaptive, clips, methods)
    return 0


if __name__ == "__main__":
    sys.exit(main())
