"""Shake simulator fidelity and speed on the real ACRONYM Mug: its 2000 grasps labelled by our Warp
simulator, compared with the FleX labels stored in the file (grasps/qualities/flex/object_in_gripper).

Prints accuracy, precision, recall, F1, the Spearman rank correlation of each motion metric with FleX's,
and grasps per second.

    python benchmarks/bench_shake.py [FILE.h5 ...] [--mesh-root DIR] [--device cpu|cuda] [--num N]
    python benchmarks/bench_shake.py F.h5 --speed --device cuda  # speed only: any grasp file, no FleX labels

With no files it runs the ACRONYM sample's Mug (../shared/acronym); given other ACRONYM grasp files (with
FleX labels) it reports each and all of them pooled, so the defaults can be checked on other objects.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from _common import MUG_H5, need_acronym
from labels import GraspFileError, load_grasps, panda
from labels.antipodal import sample_surface
from scenegen import load_asset
from scenegen.errors import MeshError
from sim import ShakeConfig, agreement, shake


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


def timed_labels(gf, path, mesh_root, args):
    """Label the first ``args.num`` grasps of a loaded grasp file on ``args.device`` after a warm-up (kernel
    compile / load); returns the asset, the ``(N, 4, 4)`` grasps, the config, the qualities and the time (s)."""
    asset = load_asset(path, mesh_root=mesh_root)
    T = gf.grasps.transforms[: args.num]
    config = ShakeConfig() if args.trials is None else ShakeConfig(trials=args.trials)
    shake(asset, T[:4], config=config, device=args.device, workers=1)
    t0 = time.perf_counter()
    q = shake(asset, T, config=config, device=args.device, workers=args.workers)
    return asset, T, config, q, time.perf_counter() - t0


def report(path, mesh_root, args) -> tuple[np.ndarray, np.ndarray]:
    """Label one ACRONYM file's grasps and print how they agree with its FleX labels; returns (ours, FleX)."""
    gf = load_grasps(path)
    if "flex" not in gf.grasps.qualities:
        sys.exit(f"{path}: no FleX labels (grasps/qualities/flex) to compare with")
    flex = gf.grasps.qualities["flex"]
    ref = flex["object_in_gripper"][: args.num] > 0
    obj, T, config, q, dt = timed_labels(gf, path, mesh_root, args)
    ours = q["object_in_gripper"] > 0
    a = agreement(ours.astype(int), ref.astype(int))
    print(f"shake simulator vs FleX, {Path(path).name}, device {args.device}")
    print(f"accuracy {a.accuracy:.3f}  precision {a.precision:.3f}  recall {a.recall:.3f}  F1 {a.f1:.3f}")
    print(f"success rate: ours {ours.mean():.3f}, FleX {ref.mean():.3f}; started in collision {q['started_in_collision'].mean():.3f}; non-finite {int(q['non_finite'].sum())}")
    for k in ("object_motion_during_closing_linear", "object_motion_during_closing_angular",
              "object_motion_during_shaking_linear", "object_motion_during_shaking_angular"):
        rho = spearmanr(q[k], flex[k][: args.num]).statistic
        print(f"spearman {k}: {rho:.3f}")
    # where the two disagree: grasps across an object that nearly fills the aperture
    full = span_across_fingers(obj.mesh, T, panda()) >= 0.92 * panda().max_aperture
    rest = agreement(ours[~full].astype(int), ref[~full].astype(int))
    print(f"object spans >= 92% of the aperture: {int(full.sum())} grasps, success FleX {ref[full].mean() if full.any() else 0:.3f} ours {ours[full].mean() if full.any() else 0:.3f}, agreement {np.mean(ours[full] == ref[full]) if full.any() else 1:.3f}")
    # among those, by how far the object's z axis (through its centre of mass; a mug's axis) passes from the grasp centre
    T_g_o = np.linalg.inv(T)
    axis, d = T_g_o[:, :3, 2], T_g_o[:, :3, :3] @ obj.com + T_g_o[:, :3, 3] - [0.0, 0.0, panda().tcp_depth]
    offset = np.linalg.norm(d - np.sum(d * axis, axis=1)[:, None] * axis, axis=1)
    rows = []
    for lo, hi in [(0, 3), (3, 6), (6, 9), (9, 12), (12, 1000)]:
        m = full & (offset >= lo / 1000) & (offset < hi / 1000)
        if m.any():
            rows.append(f"{lo}-{hi if hi < 1000 else ''} mm: n {int(m.sum())} FleX {ref[m].mean():.2f} ours {ours[m].mean():.2f}")
    if rows:
        print("  by offset of the object's z axis: " + "; ".join(rows))
    print(f"the other {rest.n} grasps: precision {rest.precision:.3f}  recall {rest.recall:.3f}  accuracy {rest.accuracy:.3f}")
    print(f"speed: {len(T) / dt:.1f} grasps/s ({dt:.1f} s){f', up to {config.trials} runs per grasp' if config.trials > 1 else ''}")
    if config.trials > 1:  # how the fraction held over the runs predicts FleX's label
        frac = q["success_fraction"]
        rows = [f"{v:.2f}: n {int((frac == v).sum())} FleX {ref[frac == v].mean():.2f}" for v in np.unique(frac)]
        print("FleX success by our success_fraction: " + "; ".join(rows))
        for th in np.unique(frac)[1:]:
            print(f"  called a success at fraction >= {th:.2f}: {agreement((frac >= th).astype(int), ref.astype(int)).summary()}")
        # the same grasps, one run each (the label of the grasp as given, no vote)
        t0 = time.perf_counter()
        one = shake(obj, T, config=dataclasses.replace(config, trials=1), device=args.device, workers=args.workers)
        t_one = time.perf_counter() - t0
        print(f"one run per grasp: {agreement(one['object_in_gripper'], ref.astype(int)).summary()}; {len(T) / t_one:.1f} grasps/s")
        if config.trial_variation == "cloud" and config.firm_hold_rotation is not None:
            # the same vote without the firm holds' early decision: every grasp gets its second run
            t0 = time.perf_counter()
            full = shake(obj, T, config=dataclasses.replace(config, firm_hold_rotation=None), device=args.device, workers=args.workers)
            t_full = time.perf_counter() - t0
            same = (full["object_in_gripper"] == q["object_in_gripper"]).mean()
            print(f"the full vote (no firm holds): {agreement(full['object_in_gripper'], ref.astype(int)).summary()}; "
                  f"{len(T) / t_full:.1f} grasps/s, the firm holds {t_full / dt:.2f}x faster; labels the same on {same:.3f}")
    if args.reference:
        # the same kernels scanning every point at every step (no skipping of far points), on a subset
        m = min(args.reference, len(T))
        slow_cfg = dataclasses.replace(config, skip_distance=1e-9)
        t0 = time.perf_counter()
        slow = shake(obj, T[:m], config=slow_cfg, device=args.device, workers=args.workers)
        t_slow = time.perf_counter() - t0
        t0 = time.perf_counter()
        fast = shake(obj, T[:m], config=config, device=args.device, workers=args.workers)
        t_fast = time.perf_counter() - t0
        same = all(np.array_equal(slow[k], fast[k]) for k in slow)
        print(f"reference, every point every step, {m} grasps: {m / t_slow:.1f} grasps/s vs {m / t_fast:.1f}: {t_slow / t_fast:.1f}x; identical results: {same}")
    return ours, ref


def speed_report(path, mesh_root, args) -> None:
    """Speed only, for any grasp file (no FleX labels needed): grasps/s on ``args.device`` and, on a device
    other than the CPU, how its labels agree with CPU labels on the first ``args.compare`` grasps."""
    from labels.warp_init import init_warp

    asset, T, config, q, dt = timed_labels(load_grasps(path), path, mesh_root, args)
    name = init_warp().get_device(args.device).name
    print(f"{Path(path).name}: {len(T)} grasps, runs per grasp {config.trials}, device {args.device} ({name}): "
          f"{len(T) / dt:.1f} grasps/s ({dt:.2f} s); success {q['object_in_gripper'].mean():.3f}")
    if args.device != "cpu" and args.compare:
        m = min(args.compare, len(T))
        t0 = time.perf_counter()
        ref = shake(asset, T[:m], config=config, device="cpu", workers=args.workers)
        t_cpu = time.perf_counter() - t0
        same = np.mean(ref["object_in_gripper"] == q["object_in_gripper"][:m])
        print(f"cpu ({args.workers or 'all'} workers) on the first {m}: {m / t_cpu:.1f} grasps/s; "
              f"{args.device} is {t_cpu / m * len(T) / dt:.1f}x faster; labels agree on {same:.3f}")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("files", nargs="*", help="ACRONYM grasp files with FleX labels (default: the sample's Mug)")
    p.add_argument("--mesh-root", default=None, help="root their object/file is relative to (default: the dataset layout)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--num", type=int, default=2000, help="grasps per file")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--trials", type=int, default=None, help="runs per grasp (default ShakeConfig.trials, 3); > 1 prints success_fraction vs FleX and a one-run comparison")
    p.add_argument("--reference", type=int, default=200, help="grasps for the no-skipping reference run (0: none)")
    p.add_argument("--speed", action="store_true", help="speed only: the files need no FleX labels (e.g. `scenegen sample-grasps demo:mug --out F.h5`)")
    p.add_argument("--compare", type=int, default=256, help="with --speed on a device other than cpu: grasps also labelled on the CPU")
    args = p.parse_args()
    if args.speed and not args.files:
        sys.exit("bench_shake: --speed needs grasp files")
    if not args.files:
        need_acronym()
    files = args.files or [MUG_H5]
    try:
        pooled = [(speed_report if args.speed else report)(f, args.mesh_root, args) for f in files]
    except (GraspFileError, MeshError) as e:
        sys.exit(f"bench_shake: {e}")
    if len(files) > 1 and not args.speed:
        ours, ref = (np.concatenate(x) for x in zip(*pooled))
        print(f"all {len(files)} files: {agreement(ours.astype(int), ref.astype(int)).summary()}")


if __name__ == "__main__":
    main()
