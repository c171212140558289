"""Antipodal sampling: 2000 valid grasps of the ACRONYM Mug with the Panda's mesh hand model; prints the
time and rejection ratio, and for the hand-collision step (the bulk of the rejections) the batched check
against a naive per-candidate FCL mesh-vs-mesh check of the same candidates, as a ratio.

    python benchmarks/bench_sampling.py
"""

from __future__ import annotations

import time

import fcl
import numpy as np

from _common import MUG_H5, need_acronym
from labels import MeshCollider, bvh_model, panda, sample_antipodal
from labels.antipodal import grasp_frames, sample_surface
from scenegen import load_asset


def main() -> None:
    need_acronym()
    mug = load_asset(MUG_H5)
    for model in ("mesh", "boxes"):
        g = panda(model)
        sample_antipodal(mug.mesh, g, rng=np.random.default_rng(0), num=10)  # warm-up: imports, BVH, hand grids
        times = []
        for seed in range(3):
            t0 = time.perf_counter()
            res = sample_antipodal(mug.mesh, g, rng=np.random.default_rng(seed), num=2000)
            times.append(time.perf_counter() - t0)
        print(f"antipodal sampling, ACRONYM Mug, 2000 valid grasps, hand model {g.hand_model} (median of 3 seeds)")
        print(f"  time: {np.median(times):.3f} s  ({2000 / np.median(times):.0f} valid grasps/s)")
        print(f"  candidates: {res.candidates}, rejection ratio: {res.rejection_ratio:.3f}")
        print("  rejected by reason: " + ", ".join(f"{k} {v}" for k, v in res.rejected.items()))

    # the hand-collision step alone: 4096 candidate poses around the mug, batched vs one at a time
    rng = np.random.default_rng(1)
    pts, faces = sample_surface(mug.mesh, 4096, rng)
    T = grasp_frames(pts - 0.02 * mug.mesh.face_normals[faces], -mug.mesh.face_normals[faces], rng.random(4096) * 2 * np.pi, panda())
    collider = MeshCollider([mug.mesh], [np.eye(4)])
    collider.in_collision(panda(), T[:10])
    t0 = time.perf_counter()
    hit = collider.in_collision(panda(), T)
    t_fast = time.perf_counter() - t0
    obj = fcl.CollisionObject(bvh_model(mug.mesh), fcl.Transform())
    pieces = [bvh_model(p) for p in panda().collision_pieces()]
    t0 = time.perf_counter()
    ref = np.array([any(fcl.collide(fcl.CollisionObject(b, fcl.Transform(Ti[:3, :3], Ti[:3, 3])), obj, fcl.CollisionRequest(), fcl.CollisionResult()) for b in pieces) for Ti in T])
    t_ref = time.perf_counter() - t0
    print(f"hand-collision check of {len(T)} candidates: batched {len(T) / t_fast:,.0f}/s, per-candidate FCL {len(T) / t_ref:,.0f}/s, "
          f"ratio {t_ref / t_fast:.1f}x, identical: {bool((hit == ref).all())} ({hit.mean():.2f} colliding)")


if __name__ == "__main__":
    main()
