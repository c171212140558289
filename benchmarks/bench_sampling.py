"""Antipodal sampling: 2000 valid grasps of the ACRONYM Mug; prints time and rejection ratio.

    python benchmarks/bench_sampling.py
"""

from __future__ import annotations

import time

import numpy as np

from _common import MUG_H5, need_acronym
from labels import panda, sample_antipodal
from scenegen import load_asset


def main() -> None:
    need_acronym()
    mug = load_asset(MUG_H5)
    sample_antipodal(mug.mesh, panda(), rng=np.random.default_rng(0), num=10)  # warm-up: imports, BVH
    times = []
    for seed in range(3):
        t0 = time.perf_counter()
        res = sample_antipodal(mug.mesh, panda(), rng=np.random.default_rng(seed), num=2000)
        times.append(time.perf_counter() - t0)
    print("antipodal sampling, ACRONYM Mug, 2000 valid grasps (median of 3 seeds)")
    print(f"time: {np.median(times):.3f} s  ({2000 / np.median(times):.0f} valid grasps/s)")
    print(f"candidates: {res.candidates}, rejection ratio: {res.rejection_ratio:.3f}")
    print("rejected by reason: " + ", ".join(f"{k} {v}" for k, v in res.rejected.items()))


if __name__ == "__main__":
    main()
