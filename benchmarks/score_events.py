"""Score logical keyframes against detectable motion events, versus evenly spaced frames.

    python benchmarks/score_events.py [--grid] [--data ../shared/data/cmu]

For each clip: detect events (foot/hand touch-down and lift-off, flight apex,
deepest crouch, a foot passing the other leg, a hand passing the body plane),
select keyframes, and count the events that have a keyframe within ±0.1 s.
The uniform baseline gets the same number of frames. ``--grid`` sweeps δ and γ
(at a fixed three keyframes per second) to justify the defaults.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from kaihara_kf import selection  # noqa: E402
from kaihara_kf.events import detect_events, score_frames  # noqa: E402
from kaihara_kf.features import compute_features  # noqa: E402
from kaihara_kf.kinematics import forward_kinematics  # noqa: E402
from kaihara_kf.pipeline import load_clip  # noqa: E402

TOLERANCE_S = 0.1


def load_all(data: Path):
    out = []
    for amc in sorted(data.glob("*.amc")):
        clip = load_clip(amc)
        poses = forward_kinematics(clip)
        feats = compute_features(poses)
        out.append((amc.stem, clip, poses, feats, detect_events(poses, feats)))
    return out


def evaluate(clips, *, delta_s, gamma_s, count_rule):
    rows = []
    for name, clip, poses, feats, events in clips:
        count = count_rule(clip)
        sel = selection.select_keyframes(feats.values, count=count, delta=delta_s * clip.fps,
                                         gamma=gamma_s * clip.fps, fps=clip.fps)
        tol = int(round(TOLERANCE_S * clip.fps))
        logical = score_frames(events, sel.keyframes, tol)
        uniform = score_frames(events, sel.uniform, tol)
        rows.append((name, clip, sel, events, logical, uniform))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "cmu"))
    ap.add_argument("--grid", action="store_true")
    args = ap.parse_args()
    clips = load_all(Path(args.data))
    per_second = lambda clip: int(min(selection.MAX_COUNT, max(3, round(3 * clip.n_frames / clip.fps))))  # noqa: E731

    if args.grid:
        print("delta_s gamma_s  mean hit rate logical (uniform) at 3 keyframes/s")
        for d in (0.05, 0.1, 0.15, 0.25, 0.4, 0.6):
            for g in (0.05, 0.1, 0.15, 0.25, 0.4):
                rows = evaluate(clips, delta_s=d, gamma_s=g, count_rule=per_second)
                lg = np.mean([r[4]["hit_rate"] for r in rows])
                un = np.mean([r[5]["hit_rate"] for r in rows])
                print(f"{d:7.2f} {g:7.2f}  {lg:.3f} ({un:.3f})")
        print()

    rows = evaluate(clips, delta_s=selection.DEFAULT_DELTA_S, gamma_s=selection.DEFAULT_GAMMA_S,
                    count_rule=lambda clip: None)
    print(f"defaults: delta={selection.DEFAULT_DELTA_S} s, gamma={selection.DEFAULT_GAMMA_S} s, "
          f"adaptive count (stop at {selection.STOP_FRACTION} of feature range, {selection.MIN_COUNT}..{selection.MAX_COUNT}); "
          f"hit = an event with a keyframe within ±{TOLERANCE_S} s")
    print()
    print("| clip | frames | keyframes | events | logical hits | uniform hits | logical mean dist (ms) | uniform mean dist (ms) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    tot = np.zeros(3)
    for name, clip, sel, events, lg, un in rows:
        ms = 1000.0 / clip.fps
        print(f"| {name} | {clip.n_frames} | {sel.count} | {lg['events']} | {lg['hits']} ({lg['hit_rate']:.0%}) | "
              f"{un['hits']} ({un['hit_rate']:.0%}) | {lg['mean_distance'] * ms:.0f} | {un['mean_distance'] * ms:.0f} |")
        tot += (lg["events"], lg["hits"], un["hits"])
    print(f"| **all** | | | {int(tot[0])} | {int(tot[1])} ({tot[1] / tot[0]:.0%}) | {int(tot[2])} ({tot[2] / tot[0]:.0%}) | | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
