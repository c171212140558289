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
from labels import load_grasps, panda
from labels.antipodal import sample_surface
from scenegen import load_asset
from sim import ShakeConfig, shake


def span_across_fingers(mesh, T: np.ndarray, gripper) -> np.ndarray:
    """``(N,)`` the object's extent along the closing axis inside the region the finger pads sweep (m)."""
    pts, _ = sample_surface(mesh, 20000, np.random.default_rng(0))
    half_w = gripper.finger_size[1] / 2
    out = np.zeros(len(T))
    for i, Ti in enumerate(np.linalg.inv(T)):
        p = pts @ Ti[:3, :3].T + Ti[:3, 3]
        m = (np.abs(p[:, 1]) < half_w) & (p[:, 2] > gripper.finger_z[0]) & (p[:, 2] < gripper.finger_z[1]) & (np.abs(p[:, 0]) < gripper.max_aperture / 2)
        out[i] = np.ptp(p[m, 0]) if m.any() else 0.0
    return out


def _pr(ours: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    tp, fp, fn = int((ours & ref).sum()), int((ours & ~ref).sum()), int((~ours & ref).sum())
    return tp / max(tp + fp, 1), tp / max(tp + fn, 1)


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
    precision, recall = _pr(ours, ref)
    print(f"shake simulator vs FleX, ACRONYM Mug, {len(T)} grasps, device {args.device}")
    print(f"accuracy {np.mean(ours == ref):.3f}  precision {precision:.3f}  recall {recall:.3f}  F1 {2 * precision * recall / max(precision + recall, 1e-9):.3f}")
    print(f"success rate: ours {ours.mean():.3f}, FleX {ref.mean():.3f}; started in collision {q['started_in_collision'].mean():.3f}; non-finite {int(q['non_finite'].sum())}")
    for k in ("object_motion_during_closing_linear", "object_motion_during_closing_angular",
              "object_motion_during_shaking_linear", "object_motion_during_shaking_angular"):
        rho = spearmanr(q[k], flex[k][: args.num]).statistic
        print(f"spearman {k}: {rho:.3f}")
    # where the two disagree: grasps across an object that nearly fills the aperture
    full = span_across_fingers(mug.mesh, T, panda()) >= 0.92 * panda().max_aperture
    p_rest, r_rest = _pr(ours[~full], ref[~full])
    print(f"object spans >= 92% of the aperture: {int(full.sum())} grasps, success FleX {ref[full].mean():.3f} ours {ours[full].mean():.3f}, agreement {np.mean(ours[full] == ref[full]):.3f}")
    # among those, by how far the mug's axis (object z through its centre of mass) passes from the grasp centre
    T_g_o = np.linalg.inv(T)
    axis, d = T_g_o[:, :3, 2], T_g_o[:, :3, :3] @ mug.com + T_g_o[:, :3, 3] - [0.0, 0.0, panda().tcp_depth]
    offset = np.linalg.norm(d - np.sum(d * axis, axis=1)[:, None] * axis, axis=1)
    rows = []
    for lo, hi in [(0, 3), (3, 6), (6, 9), (9, 12), (12, 1000)]:
        m = full & (offset >= lo / 1000) & (offset < hi / 1000)
        if m.any():
            rows.append(f"{lo}-{hi if hi < 1000 else ''} mm: n {int(m.sum())} FleX {ref[m].mean():.2f} ours {ours[m].mean():.2f}")
    print("  by axis offset: " + "; ".join(rows))
    print(f"the other {int((~full).sum())} grasps: precision {p_rest:.3f}  recall {r_rest:.3f}  accuracy {np.mean(ours[~full] == ref[~full]):.3f}")
    print(f"speed: {len(T) / dt:.1f} grasps/s ({dt:.1f} s)")


if __name__ == "__main__":
    main()
