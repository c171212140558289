"""Shared set-up of the benchmarks: the ACRONYM sample's location and a median timer."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ACRONYM = ROOT.parent / "shared" / "acronym"
MUG_H5 = ACRONYM / "grasps" / "Mug_10f6e09036350e92b3f21f1137c3c347_0.0002682457830986903.h5"
TABLE_OBJ = ACRONYM / "meshes" / "Table" / "99cf659ae2fe4b87b72437fd995483b.obj"


def need_acronym() -> None:
    if not MUG_H5.exists():
        sys.exit(f"the ACRONYM sample is not at {ACRONYM}; this benchmark needs it")


def median_time(fn, repeats: int) -> tuple[float, object]:
    """Median wall time of ``fn()`` over ``repeats`` runs (s) and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out
