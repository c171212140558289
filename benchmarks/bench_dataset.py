"""Dataset generation: scenes per minute with 1 and 2 local workers (same scenes), and peak memory per
worker, on the demo assets (3-6 objects, 2000 grasps per object, 2 views per scene). Each run starts from an
empty disk cache (``SCENEGEN_CACHE_DIR``), so both sample the objects' grasps.

    python benchmarks/bench_dataset.py [--scenes N]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from scenegen.app.dataset import DatasetSpec, generate_dataset
from scenegen.app.executors import LocalExecutor
from scenegen.app.pipeline import DEMO_SOURCES


def run(workers: int, scenes: int, spec: DatasetSpec) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as d, tempfile.TemporaryDirectory() as cache:
        # an empty disk cache for each run (workers inherit it), so neither reads the grasps the other sampled
        os.environ["SCENEGEN_CACHE_DIR"] = cache
        ex = LocalExecutor(workers)
        try:
            t0 = time.perf_counter()
            manifest = generate_dataset(d, spec, scenes, executor=ex)
            return time.perf_counter() - t0, manifest
        finally:
            ex.close()


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--scenes", type=int, default=200)
    args = p.parse_args()
    spec = DatasetSpec(objects=DEMO_SOURCES, objects_per_scene=(3, 6), views=2, grasps_per_object=2000, seed=0)
    print(f"dataset generation: {args.scenes} scenes, demo assets, 2000 grasps per object, 2 views per scene")
    base = base_steady = None
    for w in (1, 2):
        dt, manifest = run(w, args.scenes, spec)
        rate = args.scenes / dt * 60
        base = base or rate
        per_scene = sum(e["seconds"] for e in manifest.done.values()) / len(manifest.done)
        steady = w / per_scene * 60  # scenes/min once objects are sampled and workers are up
        base_steady = base_steady or steady
        rss = max(e["max_rss_mb"] for e in manifest.done.values())
        print(
            f"{w} worker(s): {dt:6.1f} s, {rate:5.1f} scenes/min (speed-up {rate / base:.2f}x); "
            f"{per_scene:.3f} s per scene in a worker, steady state {steady:5.1f} scenes/min (speed-up {steady / base_steady:.2f}x); "
            f"peak memory per worker {rss:.0f} MB"
        )
    print("(objects are sampled once, in parallel, before the scenes; worker start-up and that phase are in the totals)")


if __name__ == "__main__":
    main()
