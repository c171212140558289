"""Dataset manifest: cost of recording a scene's outcome, and of resuming, from 1,000 to 1,000,000 scenes.

Each finished scene is one line appended to the dataset's journal (``scenegen.dataset_files.Manifest``); the naive
reference is what the manifest did before: rewrite the whole ``manifest.json`` (sorted) after every scene, whose
cost per scene grows with the scene count. Entries are simulated (no scene files are made or hashed).

    python benchmarks/bench_manifest.py [--max 1000000]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from scenegen.dataset_files import FORMAT_VERSION, Manifest, ManifestJournal


def entry(k: int) -> dict:
    """A finished scene's entry, as a worker reports it."""
    return {"scene": f"{k:06d}", "sha256": f"{k:064x}", "objects": 3 + k % 4, "not_placed": k % 2, "seconds": 1.234, "max_rss_mb": 512.5}


def journal_run(out: Path, n: int) -> tuple[float, float, float]:
    """Record ``n`` scenes; seconds per scene for the first 1,000 and the last 1,000, and the resume time."""
    m = Manifest(FORMAT_VERSION, {"seed": 0})
    m.compact(out)
    first = last = 0.0
    with ManifestJournal(out, m) as j:
        t0 = time.perf_counter()
        for k in range(n):
            if k == 1000:
                first = (time.perf_counter() - t0) / 1000
            if k == n - 1000:
                t_last = time.perf_counter()
            j.done(f"{k:06d}", entry(k))
        last = (time.perf_counter() - t_last) / 1000
    t0 = time.perf_counter()
    resumed = Manifest.load(out)
    t_resume = time.perf_counter() - t0
    assert len(resumed.done) == n
    t0 = time.perf_counter()
    resumed.compact(out)
    t_compact = time.perf_counter() - t0
    return first, last, t_resume, t_compact


def naive_run(out: Path, n: int) -> float:
    """The reference: the whole manifest rewritten (sorted, atomically) after each of ``n`` scenes; seconds per
    scene over the last 100."""
    m = Manifest(FORMAT_VERSION, {"seed": 0})
    for k in range(n - 100):
        m.done[f"{k:06d}"] = entry(k)
    t0 = time.perf_counter()
    for k in range(n - 100, n):
        m.done[f"{k:06d}"] = entry(k)
        m.compact(out)
    return (time.perf_counter() - t0) / 100


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--max", type=int, default=1_000_000)
    args = p.parse_args()
    sizes = [n for n in (1_000, 10_000, 100_000, 1_000_000) if n <= args.max] or [args.max]
    print(f"{'scenes':>9} | journal: s/scene first 1k, last 1k | resume | compact | naive rewrite: s/scene at the end | ratio")
    for n in sizes:
        with tempfile.TemporaryDirectory() as d:
            first, last, t_resume, t_compact = journal_run(Path(d), max(n, 2000))
        with tempfile.TemporaryDirectory() as d:
            naive = naive_run(Path(d), n) if n <= 100_000 else float("nan")
        ratio = f"{naive / last:,.0f}x" if naive == naive else "(not run: hours)"
        print(f"{n:>9,} | {first * 1e6:8.1f} us {last * 1e6:8.1f} us | {t_resume:6.2f} s | {t_compact:6.2f} s | "
              f"{naive * 1e3:10.2f} ms | {ratio}")


if __name__ == "__main__":
    main()
