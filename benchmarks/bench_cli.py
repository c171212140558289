"""Command latency as a user sees it: the wall time of each subcommand's typical call, from a cold and from a
warm cache, and the part of it spent importing.

Each call runs as its own process (``python -m scenegen.app.cli ...``). "cold" runs with an empty cache folder
(``SCENEGEN_CACHE_DIR`` set to a new temporary folder: the hand pieces' tables and the stable poses are
computed, as on the first call after install), "warm" with the cache the cold run filled; each is the median of
``--repeats`` runs. Import time is what ``python -X importtime`` reports for the top-level imports of a warm
run. The cold run is the reference: the ratio cold / warm is what the cache saves. make-scene of Table + 10
Mugs also runs with ``SCENEGEN_CULL_WORKER=0``, culling in its own process instead of in the worker it starts
ahead (``labels/cull_worker.py``): the reference for the worker. The culling's share (with grasps minus
without) comes from rounds of the three calls in turn, the median of each round's difference.

    python benchmarks/bench_cli.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import MUG_H5, TABLE_OBJ


def calls(work: Path) -> list[tuple[str, list[str]]]:
    out = [
        ("--help", ["--help"]),
        ("make-scene (demo)", ["make-scene", "--out", str(work / "demo.h5")]),
        ("sample-grasps demo:box", ["sample-grasps", "demo:box", "--out", str(work / "g" / "box.h5")]),
        ("render 4 views", ["render", str(work / "demo.h5"), "--views", "4", "--out", str(work / "views")]),
        ("view --export", ["view", str(work / "demo.h5"), "--export", str(work / "demo.html")]),
    ]
    if MUG_H5.exists():
        out.insert(2, ("make-scene Table + 10 Mugs", ["make-scene", "--support", str(TABLE_OBJ), "--support-scale", "0.025",
                                                      "--objects", str(MUG_H5), "--num-objects", "10", "--seed", "3",
                                                      "--out", str(work / "mugs.h5")]))
        out.insert(3, ("  the same, --no-grasps", ["make-scene", "--support", str(TABLE_OBJ), "--support-scale", "0.025",
                                                   "--objects", str(MUG_H5), "--num-objects", "10", "--seed", "3",
                                                   "--no-grasps", "--out", str(work / "mugs_nograsps.h5")]))
        # the reference for the culling worker: the same call culling in its own process
        out.insert(4, ("  the same, culled in-process", ["make-scene", "--support", str(TABLE_OBJ), "--support-scale", "0.025",
                                                        "--objects", str(MUG_H5), "--num-objects", "10", "--seed", "3",
                                                        "--out", str(work / "mugs_here.h5")]))
    return out


#: environment of a call beyond the cache folder
EXTRA_ENV = {"  the same, culled in-process": {"SCENEGEN_CULL_WORKER": "0"}}


def wall(args: list[str], env: dict, extra: list[str] = ()) -> tuple[float, str, str]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, *extra, "-m", "scenegen.app.cli", *args], env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"bench_cli: scenegen {' '.join(args)} failed:\n{r.stderr}")
    return dt, r.stderr, r.stdout


def import_seconds(stderr: str) -> float:
    """The sum of the top-level imports' cumulative times in ``-X importtime`` output (s)."""
    total = 0
    for line in stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            _, cum, name = line[len("import time:"):].split("|")
            if not name.startswith("  ") and cum.strip().isdigit():  # top level: one space after the bar
                total += int(cum)
    return total / 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        rows = []
        stdout: dict[str, str] = {}
        for name, cmd in calls(work):
            cold_times = []
            for _ in range(args.repeats):
                env = dict(os.environ, SCENEGEN_CACHE_DIR=tempfile.mkdtemp(dir=tmp), **EXTRA_ENV.get(name, {}))
                cold_times.append(wall(cmd, env)[0])
            warm_env = dict(os.environ, SCENEGEN_CACHE_DIR=str(work / "cache"), **EXTRA_ENV.get(name, {}))
            wall(cmd, warm_env)  # fills the cache
            warm = [wall(cmd, warm_env) for _ in range(args.repeats)]
            warm_times = [w[0] for w in warm]
            stdout[name] = warm[-1][2]
            imp = import_seconds(wall(cmd, warm_env, ["-X", "importtime"])[1])
            rows.append((name, float(np.median(cold_times)), float(np.median(warm_times)), imp))
            print(f"{name:<30} cold {rows[-1][1]:6.2f} s   warm {rows[-1][2]:6.2f} s   imports {imp:5.2f} s   "
                  f"cold/warm {rows[-1][1] / rows[-1][2]:4.1f}x", flush=True)
        if "make-scene Table + 10 Mugs" in stdout:
            culling(work, calls(work), stdout["make-scene Table + 10 Mugs"], max(args.repeats, 5))


def culling(work: Path, cmds: list[tuple[str, list[str]]], out: str, rounds: int) -> None:
    """The culling's share of make-scene: the three Table + 10 Mugs calls run in turn, ``rounds`` times, from
    the warm cache, and each round's "with grasps minus without", so that a drift of the machine's speed
    between the calls does not enter the difference; the median over the rounds."""
    import re

    by = dict(cmds)
    names = ("make-scene Table + 10 Mugs", "  the same, --no-grasps", "  the same, culled in-process")
    times: dict[str, list[float]] = {k: [] for k in names}
    for _ in range(rounds):
        for k in names:
            env = dict(os.environ, SCENEGEN_CACHE_DIR=str(work / "cache"), **EXTRA_ENV.get(k, {}))
            times[k].append(wall(by[k], env)[0])
    n = int(re.search(r"grasps: (\d+) in the scene", out).group(1))
    without = np.array(times[names[1]])
    for k, how in ((names[0], "culling worker"), (names[2], "in-process")):
        d = float(np.median(np.array(times[k]) - without))
        rate = f"{n / d:,.0f} grasps/s" if d > 0 else "within the noise"
        print(f"culling inside make-scene ({how}; warm, with grasps minus without, median of {rounds} rounds): "
              f"{n:,} grasps in {d:.3f} s = {rate}  (with {np.median(times[k]):.2f} s, without {np.median(without):.2f} s)")

if __name__ == "__main__":
    main()
