"""Label calibration, the workflow: fit a model on reference-labelled ACRONYM files, and apply one.

``scenegen calibrate REFERENCE_FILES_OR_DIRS --mesh-root ROOT --out MODEL`` runs :func:`calibrate`; label-grasps
and make-dataset apply a model with :func:`apply_calibration`. The model itself (features, file format,
fitting) is :mod:`sim.calibration`.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from labels import GraspFileError, HandModel, panda
from labels.features import grasp_features
from scenegen.errors import MeshError, UsageError

__all__ = ["ReferenceSet", "reference_set", "calibrate", "apply_calibration", "split_half", "category_of"]

log = logging.getLogger(__name__)


@dataclass
class ReferenceSet:
    """Calibration inputs gathered from reference files.

    Attributes:
        inputs: ``(N, F + S)`` model inputs (:func:`sim.calibration.model_inputs`).
        labels: ``(N,)`` bool reference outcomes.
        files: the files used, in order; ``groups`` ``(N,)`` indexes them.
        skipped: ``(file, reason)`` of files left out.
        feature_seconds, sim_seconds: time spent on features and on simulation.
    """

    inputs: np.ndarray
    labels: np.ndarray
    groups: np.ndarray
    files: list[Path]
    skipped: list[tuple[Path, str]]
    feature_seconds: float
    sim_seconds: float


def _name_parts(path: Path) -> tuple[str, str]:
    parts = Path(path).stem.split("_")
    if len(parts) < 3:
        raise GraspFileError(f"{path}: not named <Category>_<id>_<scale>.h5, so it has no object id")
    return parts[0], parts[1]


def category_of(path: str | os.PathLike[str]) -> str:
    """The category of an ACRONYM grasp file from its name ``<Category>_<id>_<scale>.h5``."""
    return _name_parts(Path(path))[0]


def split_half(path: str | os.PathLike[str]) -> str:
    """``"fit"`` or ``"check"``: the fixed split of reference files by object id (ACRONYM's naming), so that
    what is fitted is not what is judged: ``fit`` when the first byte of MD5(object id) is even. One object
    at two scales stays in one half."""
    import hashlib

    return "fit" if hashlib.md5(_name_parts(Path(path))[1].encode()).digest()[0] % 2 == 0 else "check"


def _subsample(n: int, num: int | None, seed: int) -> np.ndarray:
    """Sorted indices of ``min(num, n)`` grasps: a fixed permutation of ``n`` by ``seed``."""
    if num is None or num >= n:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).permutation(n)[:num])


def reference_set(
    files: list[Path],
    *,
    mesh_root: str | None,
    source: str = "flex",
    metric: str = "object_in_gripper",
    num: int | None = None,
    seed: int = 0,
    sim_inputs: tuple[str, ...] = (),
    sim_config=None,
    device: str = "cpu",
    workers: int | None = None,
    hand: HandModel = "mesh",
    keep_largest: bool = False,
    repair: bool = False,
) -> ReferenceSet:
    """Features (and simulator outcomes) with the reference labels of every file; a bad file is reported
    (``skipped``) and the rest go on. ``keep_largest``, ``repair``: how a mesh that fails the checks is
    taken (:func:`scenegen.assets.check_mesh`), besides what each file records."""
    from tqdm import tqdm

    from scenegen.sources import load_asset
    from labels import read_grasp_file
    from sim.calibration import model_inputs

    gripper = panda(hand)
    xs, ys, gs, used, skipped = [], [], [], [], []
    t_feat = t_sim = 0.0
    for path in tqdm(files, desc="reference files", unit="file", disable=None):
        try:
            gf = read_grasp_file(path)
            ref = gf.grasps.qualities.get(source, {})
            if metric not in ref:
                raise GraspFileError(f"{path}: no reference labels grasps/qualities/{source}/{metric}")
            asset = load_asset(path, mesh_root=mesh_root, keep_largest=keep_largest, repair=repair)
            idx = _subsample(len(gf.grasps), num, seed)
            T = gf.grasps.transforms[idx]
            t0 = time.perf_counter()
            feats = grasp_features(asset.work_mesh, T, gripper, mass=asset.mass, com=asset.com, inertia=asset.inertia)
            t_feat += time.perf_counter() - t0
            sim_q = None
            if sim_inputs:
                from sim import shake

                t0 = time.perf_counter()
                sim_q = shake(asset, T, config=sim_config, device=device, workers=workers)
                t_sim += time.perf_counter() - t0
            xs.append(model_inputs(feats, sim_q, sim_inputs))
        except (GraspFileError, MeshError, OSError, ValueError) as e:
            msg = str(e) if str(path) in str(e) else f"{path}: {e}"
            log.warning("reference file skipped: %s", msg)
            skipped.append((path, msg))
            continue
        ys.append(np.asarray(ref[metric])[idx] > 0)
        gs.append(np.full(len(idx), len(used)))
        used.append(path)
    if not used:
        raise UsageError("no reference file could be used" + (f" (first: {skipped[0][1]})" if skipped else ""))
    return ReferenceSet(np.concatenate(xs), np.concatenate(ys), np.concatenate(gs), used, skipped, t_feat, t_sim)


def calibrate(
    sources: list[str],
    *,
    out: str | os.PathLike[str],
    mesh_root: str | None = None,
    source: str = "flex",
    num: int | None = None,
    seed: int = 0,
    with_sim: bool = False,
    trials: int | None = None,
    device: str = "cpu",
    workers: int | None = None,
    hand: HandModel = "mesh",
    keep_largest: bool = False,
    repair: bool = False,
):
    """Fit a calibration model on reference-labelled ACRONYM files and write it to ``out`` (``keep_largest``,
    ``repair``: as :func:`reference_set`).

    Returns:
        ``(model, reference_set)``.
    """
    from scenegen.sources import expand_sources
    from sim.calibration import SIM_INPUTS, fit_calibration

    files = [Path(p) for p in expand_sources(sources, (), (".h5",))]
    if not files:
        raise UsageError(f"no .h5 reference files in {' '.join(sources)}")
    sim_inputs: tuple[str, ...] = ()
    sim_config = None
    if with_sim:
        from sim import ShakeConfig

        sim_inputs = SIM_INPUTS
        sim_config = ShakeConfig() if trials is None else ShakeConfig(trials=trials)
    ref = reference_set(files, mesh_root=mesh_root, source=source, num=num, seed=seed, sim_inputs=sim_inputs,
                        sim_config=sim_config, device=device, workers=workers, hand=hand, keep_largest=keep_largest,
                        repair=repair)
    model = fit_calibration(
        ref.inputs, ref.labels, sim_inputs=sim_inputs, sim_config=asdict(sim_config) if sim_config else None,
        hand=panda(hand).hand_model, seed=seed,
        reference={"source": source, "metric": "object_in_gripper", "files": [p.name for p in ref.files], "grasps_per_file": num},
    )
    model.save(out)
    return model, ref


def apply_calibration(model, asset, transforms: np.ndarray, *, sim_qualities: dict | None = None, hand: str | None = None) -> dict:
    """The calibrated qualities (source ``calibrated``) of ``(N, 4, 4)`` grasps on ``asset``."""
    from sim.calibration import calibrated_qualities

    gripper = panda(hand or model.hand.split("/")[-1])
    return calibrated_qualities(model, asset.work_mesh, transforms, gripper, mass=asset.mass, com=asset.com,
                                inertia=asset.inertia, sim_qualities=sim_qualities)
