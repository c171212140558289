"""Every stage's speed in one run: each benchmark script in turn, its figures beside its own in-run reference.

Runs, as separate processes so that each starts cold the way a user's command does: command latency
(``bench_cli.py``), scene building (``bench_scene.py``), grasp sampling (``bench_sampling.py``), culling
(``bench_cull.py``), rendering (``bench_render.py``), the shake simulator (``bench_shake.py``), dataset
scenes/min (``bench_dataset.py``), the manifest journal (``bench_manifest.py``), the viewer
(``bench_viewer.py``) and the labels against FleX (``bench_calibrate.py``). Each script prints its
figure and its reference (a naive implementation or another tool, measured in the same run). ``--quick`` runs
the smaller workloads (fewer grasps and scenes). Ends with each script's wall time.

    python benchmarks/bench_all.py [--quick]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def plan(quick: bool) -> list[tuple[str, list[str]]]:
    return [
        ("command latency", ["bench_cli.py", "--repeats", "1" if quick else "3"]),
        ("scene building", ["bench_scene.py"]),
        ("grasp sampling", ["bench_sampling.py"]),
        ("culling", ["bench_cull.py"]),
        ("rendering", ["bench_render.py"]),
        ("shake simulator", ["bench_shake.py"] + (["--num", "200"] if quick else [])),
        ("dataset", ["bench_dataset.py", "--scenes", "20" if quick else "200"]),
        ("dataset manifest", ["bench_manifest.py", "--max", "100000" if quick else "1000000"]),
        ("viewer", ["bench_viewer.py"]),
        ("labels against FleX", ["bench_calibrate.py", "--half", "check", "--quiet", "--num", "100" if quick else "300"]
         + (["--fit-num", "300"] if quick else [])),
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="smaller workloads")
    args = p.parse_args()
    times = []
    for stage, cmd in plan(args.quick):
        print(f"\n===== {stage}: {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, str(HERE / cmd[0]), *cmd[1:]], cwd=HERE)
        times.append((stage, time.perf_counter() - t0, r.returncode))
    print("\n===== wall time per stage")
    for stage, dt, rc in times:
        print(f"{stage:<22} {dt:7.1f} s" + ("" if rc == 0 else f"  (exit {rc}: see its output above)"))


if __name__ == "__main__":
    main()
