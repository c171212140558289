"""Scene building: ACRONYM Table (scale 0.025) + 5, 10, 20 Mugs, against a naive reference.

The reference does what older tools do: stable poses recomputed for every placement and a fresh FCL
collision manager (every mesh's BVH rebuilt) for every check. Both draw from the same seeded
generators and place on the same surfaces. Prints medians, objects placed and the ratio.

    python benchmarks/bench_scene.py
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


def main() -> None:
    need_acronym()
    logging.disable(logging.WARNING)
    table = load_asset(TABLE_OBJ, scale=0.025)
    mug = load_asset(MUG_H5)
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


if __name__ == "__main__":
    main()
