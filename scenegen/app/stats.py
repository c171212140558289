"""Dataset statistics: the distributions the ACRONYM paper shows, as JSON numbers and a figure."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from labels import atomic_output

__all__ = ["dataset_stats", "plot_stats"]


def dataset_stats(dataset_dir: str | os.PathLike[str]) -> dict:
    """Object masses (kg) and longest sides (m), per-object success rates, objects per scene, grasps kept
    after culling (collision-free fraction per object), over the finished scenes of a dataset.

    Also the dataset's collision-free fraction (free grasps / all scene grasps, pooled) and how many scenes
    each hand collision model culled (``hand_models``, e.g. ``{"panda/mesh": 10}``; ``"unknown"`` for scene
    files from before the attribute)."""
    from scenegen.dataset_files import Dataset

    ds = Dataset(dataset_dir)
    masses, sizes, success, per_scene, kept = [], [], [], [], []
    n_free = n_grasps = 0
    hands: dict[str, int] = {}
    for item in ds:
        scene = item.scene
        per_scene.append(len(scene.placed))
        if any(o.grasps is not None for o in scene.placed):
            hand = scene.hand_model or "unknown"
            hands[hand] = hands.get(hand, 0) + 1
        for o in scene.placed:
            masses.append(o.asset.mass)
            sizes.append(float(np.max(o.asset.mesh.extents)))
            if o.grasps is not None and len(o.grasps):
                labelled = o.grasps.label >= 0
                if labelled.any():
                    success.append(float((o.grasps.label[labelled] == 1).mean()))
                kept.append(float(o.grasps.collision_free.mean()))
                n_free += int(o.grasps.collision_free.sum())
                n_grasps += len(o.grasps)

    def summary(v):
        v = np.asarray(v, dtype=np.float64)
        if len(v) == 0:
            return {"count": 0}
        return {"count": int(len(v)), "mean": float(v.mean()), "min": float(v.min()), "median": float(np.median(v)), "max": float(v.max()), "values": [float(x) for x in v]}

    return {
        "scenes": len(ds),
        "failed_scenes": len(ds.manifest.failed),
        "object_mass_kg": summary(masses),
        "object_size_m": summary(sizes),
        "object_success_rate": summary(success),
        "objects_per_scene": summary(per_scene),
        "grasps_kept_after_culling": summary(kept),
        "scene_grasps": n_grasps,
        "collision_free_fraction": float(n_free / n_grasps) if n_grasps else None,
        "hand_models": hands,
    }


def plot_stats(stats: dict, path: str | os.PathLike[str]) -> Path:
    """A 2 x 3 figure of the distributions (matplotlib, Agg), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [
        ("object_mass_kg", "object mass (kg)"),
        ("object_size_m", "longest side (m)"),
        ("object_success_rate", "grasp success rate per object"),
        ("objects_per_scene", "objects per scene"),
        ("grasps_kept_after_culling", "grasps kept after culling"),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(12, 7))
    for ax, (k, title) in zip(axes.flat, keys):
        ax.hist(stats[k].get("values", []), bins=20, color="#4477aa")
        ax.set_title(title)
    axes.flat[-1].axis("off")
    axes.flat[-1].text(0, 0.5, f"{stats['scenes']} scenes\n{stats['failed_scenes']} failed", fontsize=14)
    fig.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path


def write_stats_json(stats: dict, path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(stats, indent=1))
    return path
