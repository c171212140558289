"""Scene grasp culling: ACRONYM Table + 10 Mugs with the Mug's 2000 grasps each, against a per-grasp
FCL reference (the same hand geometry, one grasp at a time) in the same run. Prints grasps/s, the ratio
and how many grasps differ, for the Panda's mesh model (FCL mesh-vs-mesh, BVH against BVH) and its
box model (FCL box-vs-mesh).

The batched path is one Warp launch per CPU core (triangle trees, separating axes, the hand's convex
pieces with their inside/outside grids); FCL decides only the triples within a micrometre of touching.

    python benchmarks/bench_cull.py [--model mesh|boxes|both]
"""

from __future__ import annotations

import argparse
import logging
import os
import time

import fcl
import numpy as np

from _common import ACRONYM, MUG_H5, TABLE_OBJ, need_acronym
from labels import MeshCollider, bvh_model, collision_free_grasps, panda, shared_bvh
from scenegen import PlacementOptions, load_asset, make_scene


def per_grasp_reference(gripper, scene, T_all, owners):
    """Each grasp alone: each hand piece as an FCL object (BVH of its surface, or a box) against each mesh."""
    objs = [fcl.CollisionObject(shared_bvh(o.asset.work_mesh), fcl.Transform(o.T_world_object[:3, :3], o.T_world_object[:3, 3])) for o in scene.objects]
    pieces = gripper.collision_pieces()
    if gripper.collision == "boxes":
        shapes = [(fcl.Box(*p.extents), p.bounds.mean(axis=0)) for p in pieces]
    else:
        shapes = [(bvh_model(p), np.zeros(3)) for p in pieces]
    free = np.ones(len(T_all), bool)
    for i, (T, own) in enumerate(zip(T_all, owners)):
        for geom, centre in shapes:
            piece = fcl.CollisionObject(geom, fcl.Transform(T[:3, :3], T[:3, :3] @ centre + T[:3, 3]))
            if any(k != own and fcl.collide(piece, o, fcl.CollisionRequest(), fcl.CollisionResult()) for k, o in enumerate(objs)):
                free[i] = False
                break
    return free


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=["mesh", "boxes", "both"], default="both")
    args = ap.parse_args()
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
    T_all = np.concatenate(T)
    own_all = np.repeat(owners, [len(t) for t in T])
    collider = MeshCollider([o.asset.mesh for o in scene.objects], [o.T_world_object for o in scene.objects], bvhs=[shared_bvh(o.asset.work_mesh) for o in scene.objects])
    print(f"scene grasp culling: ACRONYM Table + {len(placed)} Mugs placed (10 asked), {n} grasps, {collider.threads} CPU threads ({os.cpu_count()} cores)")
    results = {}
    for model in ["mesh", "boxes"] if args.model == "both" else [args.model]:
        g = panda(model)
        collision_free_grasps(g, collider, T[:1], owners[:1])  # warm-up (kernel compile, hand geometry)
        times = []
        for _ in range(9):
            t0 = time.perf_counter()
            free = np.concatenate(collision_free_grasps(g, collider, T, owners))
            times.append(time.perf_counter() - t0)
        t_fast = float(np.median(times))
        t0 = time.perf_counter()
        ref = per_grasp_reference(g, scene, T_all, own_all)
        t_ref = time.perf_counter() - t0
        results[model] = free
        print(f"[{g.hand_model}] batched:   {t_fast:.3f} s  {n / t_fast:,.0f} grasps/s  (median of 9; best {n / min(times):,.0f})")
        print(f"[{g.hand_model}] per-grasp FCL ({'mesh-vs-mesh' if model == 'mesh' else 'box-vs-mesh'}): {t_ref:.3f} s  {n / t_ref:,.0f} grasps/s")
        print(f"[{g.hand_model}] ratio: {t_ref / t_fast:.1f}x   identical labels: {bool((free == ref).all())} ({int((free != ref).sum())} differ)")
        print(f"[{g.hand_model}] collision-free: {free.mean():.3f}; FCL calls for undecided triples: {collider.fcl_calls}")
    gripper_stl = ACRONYM / "franka_gripper_collision_mesh.stl"
    if gripper_stl.exists():
        # outside check: ACRONYM's own Panda collision mesh, FCL mesh-vs-mesh, per grasp
        import trimesh

        real = trimesh.load(gripper_stl)
        objs = [fcl.CollisionObject(shared_bvh(o.asset.work_mesh), fcl.Transform(o.T_world_object[:3, :3], o.T_world_object[:3, 3])) for o in scene.objects]
        hand = bvh_model(real)
        truth = np.ones(n, bool)
        for i, (T, own) in enumerate(zip(T_all, own_all)):
            h = fcl.CollisionObject(hand, fcl.Transform(T[:3, :3], T[:3, 3]))
            truth[i] = not any(k != own and fcl.collide(h, o, fcl.CollisionRequest(), fcl.CollisionResult()) for k, o in enumerate(objs))
        print(f"ACRONYM's Panda mesh (FCL mesh-vs-mesh): {int(truth.sum())} of {n} grasps free")
        for model, free in results.items():
            lost, extra = truth & ~free, free & ~truth
            print(f"  [{model}] free by ACRONYM's mesh but culled: {int(lost.sum())} ({lost.sum() / max(truth.sum(), 1):.1%}); "
                  f"colliding by ACRONYM's mesh but kept: {int(extra.sum())}")
    if len(results) == 2:
        extra = results["mesh"] & ~results["boxes"]
        print(f"free with the mesh but not with the boxes: {int(extra.sum())} of {int(results['mesh'].sum())} "
              f"({extra.sum() / max(results['mesh'].sum(), 1):.1%}); free with the boxes but not the mesh: {int((results['boxes'] & ~results['mesh']).sum())}")


if __name__ == "__main__":
    main()
