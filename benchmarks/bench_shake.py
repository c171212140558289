"""Shake simulator fidelity and speed on the real ACRONYM Mug: its 2000 grasps labelled by our Warp
simulator, compared with the FleX labels stored in the file (grasps/qualities/flex/object_in_gripper).

Prints accuracy, precision, recall, F1, the Spearman rank correlation of each motion metric with FleX's,
and grasps per second.

    python benchmarks/bench_shake.py [--device cpu|cuda] [--num N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import spearmanr

from _common import MUG_H5, need_acronym
from labels import load_grasps
from scenegen import load_asset
from sim import ShakeConfig, shake


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cpu")
    p.add_argument("--num", type=int, default=2000)
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args()
    need_acronym()
    gf = load_grasps(MUG_H5)
    mug = load_asset(MUG_H5)
    T = gf.grasps.transforms[: args.num]
    flex = gf.grasps.qualities["flex"]
    ref = flex["object_in_gripper"][: args.num] > 0
    config = ShakeConfig()
    shake(mug, T[:4], config=config, device=args.device, workers=1)  # warm-up: kernel compile / load
    t0 = time.perf_counter()
    q = shake(mug, T, config=config, device=args.device, workers=args.workers)
    dt = time.perf_counter() - t0
    ours = q["object_in_gripper"] > 0
    tp, fp, fn = int((ours & ref).sum()), int((ours & ~ref).sum()), int((~ours & ref).sum())
    precision, recall = tp / max(tp + fp, 1), tp / max(tp + fn, 1)
    print(f"shake simulator vs FleX, ACRONYM Mug, {len(T)} grasps, device {args.device}")
    print(f"accuracy {np.mean(ours == ref):.3f}  precision {precision:.3f}  recall {recall:.3f}  F1 {2 * precision * recall / max(precision + recall, 1e-9):.3f}")
    print(f"success rate: ours {ours.mean():.3f}, FleX {ref.mean():.3f}; started in collision {q['started_in_collision'].mean():.3f}; non-finite {int(q['non_finite'].sum())}")
    for k in ("object_motion_during_closing_linear", "object_motion_during_closing_angular",
              "object_motion_during_shaking_linear", "object_motion_during_shaking_angular"):
        rho = spearmanr(q[k], flex[k][: args.num]).statistic
        print(f"spearman {k}: {rho:.3f}")
    print(f"speed: {len(T) / dt:.1f} grasps/s ({dt:.1f} s)")


if __name__ == "__main__":
    main()
