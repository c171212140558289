"""Scene building: ACRONYM Table (scale 0.025) + 5, 10, 20 Mugs, against a naive reference.

The reference does what older tools do: stable poses recomputed for every placement and a fresh FCL
collision manager (every mesh's BVH rebuilt) for every check. Both draw from the same seeded
generators and place on the same surfaces. Prints medians, objects placed and the ratio.

Then the same workload (Table + 10 Mugs) against scene_synthesizer 1.15 (NVIDIA's scene generation library,
``pip install scene_synthesizer==1.15.0``, a benchmark dependency) in the same run: its ``label_support`` on the
table and ``place_object`` for each Mug, with its defaults (uniform positions on the support, a uniform yaw
about the object's up axis), against ``make_scene`` with the same choices (``placement="uniform"``,
``orientation="upright"``) and with its own defaults (Gaussian around the centroid, stable poses). Prints the
median time, the Mugs placed, those on the table top, and the ratio.

    python benchmarks/bench_scene.py [--skip-naive]
"""

from __future__ import annotations

import logging
import time

import numpy as np
import shapely
import trimesh

from _common import MUG_H5, TABLE_OBJ, need_acronym
from scenegen import load_asset, make_scene
from scenegen.placement import PlacementOptions, yaw_matrix
from scenegen.support import find_support_surfaces, select_surfaces


def naive_scene(table, mug, n, rng, options=PlacementOptions()):
    surfaces = select_surfaces(find_support_surfaces(table.mesh))
    areas = np.array([s.area for s in surfaces])
    placed = [(table.mesh, np.eye(4))]
    for _ in range(n):
        for _ in range(options.max_attempts):
            k = int(rng.choice(len(surfaces), p=areas / areas.sum()))
            s = surfaces[k]
            T_s, p = trimesh.poses.compute_stable_poses(mug.mesh, center_mass=mug.com, sigma=0.0, n_samples=1)
            R = T_s[int(rng.choice(len(p), p=p / p.sum()))].copy()
            R[:3, 3] = 0
            T = yaw_matrix(rng.uniform(0, 2 * np.pi)) @ R
            c = s.polygon.centroid
            xy = rng.normal([c.x, c.y], options.gaussian_std)
            com = T[:3, :3] @ mug.com
            z = (mug.mesh.vertices @ T[:3, :3].T)[:, 2].min()
            T[:3, 3] = [xy[0] - com[0], xy[1] - com[1], s.height + options.lift - z]
            if not shapely.contains_xy(s.polygon, *(T[:3, :3] @ mug.com + T[:3, 3])[:2]):
                continue
            manager = trimesh.collision.CollisionManager()
            for i, (m, P) in enumerate(placed):
                manager.add_object(str(i), m, transform=P)
            if manager.in_collision_single(mug.mesh, transform=T):
                continue
            placed.append((mug.mesh, T))
            break
    return len(placed) - 1


def synth_scene(table, mug, n: int, seed: int) -> tuple[float, list[float]]:
    """scene_synthesizer on the workload: seconds, and the placed Mugs' lowest z (world, m)."""
    import scene_synthesizer as synth

    t0 = time.perf_counter()
    s = synth.Scene(seed=seed)
    s.add_object(synth.TrimeshAsset(table.mesh, origin=("com", "com", "bottom")), "table")
    s.label_support("support", obj_ids=["table"])
    asset = synth.TrimeshAsset(mug.mesh, origin=("com", "com", "bottom"))
    placed = [f"mug{i}" for i in range(n) if s.place_object(f"mug{i}", asset, support_id="support")]
    dt = time.perf_counter() - t0
    return dt, [float(s.get_bounds(query=f"{p}/.*")[0][2]) for p in placed]


def compare_scene_synthesizer(table, mug, n: int = 10, seeds: int = 5) -> None:
    try:
        import scene_synthesizer  # noqa: F401
    except ImportError:
        print("scene_synthesizer is not installed (pip install scene_synthesizer==1.15.0): comparison skipped")
        return
    top = float(table.mesh.bounds[1][2]) - float(table.mesh.bounds[0][2])  # the table top's height above its base
    synth_scene(table, mug, 1, 0)  # its first call loads and prepares the meshes
    rows = []
    for label, fn in (
        ("scene_synthesizer (uniform, upright)", lambda seed: synth_scene(table, mug, n, seed)),
        ("scenegen, uniform + upright", lambda seed: ours(table, mug, n, seed, PlacementOptions(placement="uniform", orientation="upright"))),
        ("scenegen, defaults (gaussian + stable)", lambda seed: ours(table, mug, n, seed, PlacementOptions())),
    ):
        runs = [fn(seed) for seed in range(seeds)]
        t = float(np.median([r[0] for r in runs]))
        placed = float(np.median([len(r[1]) for r in runs]))
        on_top = float(np.median([sum(z > top - 0.01 for z in r[1]) for r in runs]))
        rows.append((label, t, placed, on_top))
    ref = rows[0][1]
    print(f"\nTable + {n} Mugs against scene_synthesizer 1.15, median of {seeds} seeds (the table top is {top:.3f} m up):")
    print(f"{'':40} {'s':>8} {'placed':>7} {'on top':>7} {'speed-up':>9}")
    for label, t, placed, on_top in rows:
        print(f"{label:40} {t:>8.4f} {placed:>7.1f} {on_top:>7.1f} {ref / t:>8.1f}x")


def ours(table, mug, n: int, seed: int, options) -> tuple[float, list[float]]:
    t0 = time.perf_counter()
    scene = make_scene(table, [mug] * n, rng=np.random.default_rng(seed), options=options)
    dt = time.perf_counter() - t0
    zs = []
    for o in scene.placed:
        v = o.asset.mesh.vertices @ o.T_world_object[:3, :3].T + o.T_world_object[:3, 3]
        zs.append(float(v[:, 2].min()) - float(scene.support.T_world_object[2, 3] + table.mesh.bounds[0][2]))
    return dt, zs


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--skip-naive", action="store_true", help="only the scene_synthesizer comparison")
    args = p.parse_args()
    need_acronym()
    logging.disable(logging.WARNING)
    table = load_asset(TABLE_OBJ, scale=0.025)
    mug = load_asset(MUG_H5)
    make_scene(table, [mug], rng=np.random.default_rng(0))  # stable poses and BVHs, once (cached)
    if args.skip_naive:
        compare_scene_synthesizer(table, mug)
        return
    print("scene building: ACRONYM Table (scale 0.025) + N Mugs, median over seeds (5 for scenegen; 3, 1, 1 for the naive reference)")
    print(f"{'N':>4} {'scenegen s':>11} {'placed':>7} {'naive s':>9} {'placed':>7} {'ratio':>7}")
    for n, naive_runs in ((5, 3), (10, 1), (20, 1)):
        fast_t, fast_n, slow_t, slow_n = [], [], [], []
        for seed in range(5):
            t0 = time.perf_counter()
            scene = make_scene(table, [mug] * n, rng=np.random.default_rng(seed))
            fast_t.append(time.perf_counter() - t0)
            fast_n.append(len(scene.placed))
        for seed in range(naive_runs):
            t0 = time.perf_counter()
            slow_n.append(naive_scene(table, mug, n, np.random.default_rng(seed)))
            slow_t.append(time.perf_counter() - t0)
        f, sl = np.median(fast_t), np.median(slow_t)
        print(f"{n:>4} {f:>11.4f} {np.median(fast_n):>7.1f} {sl:>9.3f} {np.median(slow_n):>7.1f} {sl / f:>6.1f}x")
    print("(the first call of an asset also computes its stable poses and BVH once; excluded above, as cached)")
    compare_scene_synthesizer(table, mug)


if __name__ == "__main__":
    main()
