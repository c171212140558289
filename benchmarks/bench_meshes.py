"""Meshes from the wild: per case of the test corpus (``tests/test_mesh_corpus.py``), the outcome of the mesh intake
and the seconds it takes to load the object, find its stable poses and sample 200 grasps.

The naive reference: trimesh's stable poses on the full convex hull, against ours on the hull decimated to at
most ``STABLE_POSE_HULL_FACES`` faces, on spheres of growing size (the 327,680-face one is left out of the
reference: on the full hull it does not finish in minutes).

    python benchmarks/bench_meshes.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from scenegen import load_asset  # noqa: E402
from scenegen.assets import ObjectAsset, stable_pose_hull  # noqa: E402
from scenegen.errors import MeshError  # noqa: E402
from scenegen.app.pipeline import sample_object_grasps  # noqa: E402
from test_mesh_corpus import CASES, _write  # noqa: E402


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        print(f"{'case':<28} {'options':<22} {'outcome':<58} seconds")
        for name in sorted(CASES):
            _, options, _ = CASES[name]
            path = _write(Path(tmp), name)
            kw = {"repair": "--repair" in options, "keep_largest": "--keep-largest" in options}
            if "--object-size" in options:
                kw["size"] = float(options[options.index("--object-size") + 1])
            t0 = time.perf_counter()
            try:
                asset = load_asset(path, **kw)
                T, _ = asset.stable_poses
                g = sample_object_grasps(asset, num=200, rng=np.random.default_rng(0))
                outcome = f"ok: {len(asset.mesh.faces)} faces ({len(asset.work_mesh.faces)} worked on), {len(T)} poses, {len(g)} grasps"
            except MeshError as e:
                outcome = "refused: " + str(e).split(": ", 1)[1][:48]
            print(f"{name:<28} {' '.join(options) or '-':<22} {outcome:<58} {time.perf_counter() - t0:.2f}")
    print("\nstable poses, full convex hull (naive) vs decimated hull:")
    for sub in (3, 4, 5):
        sphere = trimesh.creation.icosphere(subdivisions=sub, radius=0.04)
        t0 = time.perf_counter()
        trimesh.poses.compute_stable_poses(sphere.convex_hull, center_mass=sphere.center_mass, sigma=0.0, n_samples=1)
        naive = time.perf_counter() - t0
        t0 = time.perf_counter()
        ObjectAsset(name="s", mesh=sphere, source="sphere").stable_poses
        ours = time.perf_counter() - t0
        print(f"  sphere of {len(sphere.faces):6d} faces (hull {len(stable_pose_hull(sphere).faces)} faces after decimation): "
              f"naive {naive:.2f} s, ours {ours:.2f} s, {naive / ours:.1f}x")


if __name__ == "__main__":
    main()
