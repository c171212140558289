"""Scene grasp culling: ACRONYM Table + 10 Mugs with the Mug's 2000 grasps each, against a per-grasp
FCL reference (same geometry, one grasp at a time) in the same run. Prints grasps/s, ratio, agreement.
The batched path is one Warp launch (triangle tree + box-triangle separating axes); FCL decides only the
triples within a micrometre of touching.

    python benchmarks/bench_cull.py
"""

from __future__ import annotations

import logging
import time

import fcl
import numpy as np

from _common import MUG_H5, TABLE_OBJ, need_acronym
from labels import MeshCollider, collision_free_grasps, panda
from scenegen import PlacementOptions, load_asset, make_scene


def per_grasp_reference(scene, T_all, owners):
    g = panda()
    boxes = g.collision_boxes()
    objs = [fcl.CollisionObject(o.asset.bvh, fcl.Transform(o.T_world_object[:3, :3], o.T_world_object[:3, 3])) for o in scene.objects]
    shapes = [fcl.Box(*(hi - lo)) for lo, hi in boxes]
    free = np.ones(len(T_all), bool)
    for i, (T, own) in enumerate(zip(T_all, owners)):
        for (lo, hi), shape in zip(boxes, shapes):
            t = T[:3, :3] @ ((lo + hi) / 2) + T[:3, 3]
            box = fcl.CollisionObject(shape, fcl.Transform(T[:3, :3], t))
            if any(k != own and fcl.collide(box, o, fcl.CollisionRequest(), fcl.CollisionResult()) for k, o in enumerate(objs)):
                free[i] = False
                break
    return free


def main() -> None:
    need_acronym()
    logging.disable(logging.WARNING)
    table = load_asset(TABLE_OBJ, scale=0.025)
    mug = load_asset(MUG_H5)
    rng = np.random.default_rng(0)
    scene = make_scene(table, [mug] * 10, rng=rng, options=PlacementOptions(placement="uniform", orientation="upright", max_attempts=300))
    placed = scene.placed
    T = [o.T_world_object @ mug.grasps.transforms for o in placed]
    owners = [scene.objects.index(o) for o in placed]
    n = sum(len(t) for t in T)
    collider = MeshCollider([o.asset.mesh for o in scene.objects], [o.T_world_object for o in scene.objects], bvhs=[o.asset.bvh for o in scene.objects])
    collision_free_grasps(panda(), collider, T[:1], owners[:1])  # warm-up (open3d scenes, imports)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        free = np.concatenate(collision_free_grasps(panda(), collider, T, owners))
        times.append(time.perf_counter() - t0)
    t_fast = float(np.median(times))
    T_all = np.concatenate(T)
    own_all = np.repeat(owners, [len(t) for t in T])
    t0 = time.perf_counter()
    ref = per_grasp_reference(scene, T_all, own_all)
    t_ref = time.perf_counter() - t0
    print(f"scene grasp culling: ACRONYM Table + {len(placed)} Mugs placed (10 asked), {n} grasps")
    print(f"batched:   {t_fast:.3f} s  {n / t_fast:,.0f} grasps/s  (median of 3)")
    print(f"per-grasp: {t_ref:.3f} s  {n / t_ref:,.0f} grasps/s")
    print(f"ratio: {t_ref / t_fast:.1f}x   identical labels: {bool((free == ref).all())} ({int((free != ref).sum())} differ)")
    print(f"collision-free: {free.mean():.3f}; FCL calls for undecided (grasp, box, mesh) triples: {collider.fcl_calls}")


if __name__ == "__main__":
    main()
