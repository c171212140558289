"""Labels against FleX on objects never fitted on: the shake simulator alone, a geometry-only model and the
calibrated labels (geometry + simulator), beside the majority baseline, with grasps/s of each.

Every grasp file given (files or folders; default: the FleX calibration set in ../shared/flex and the ACRONYM
sample's Mug in ../shared/acronym) gets a fixed subsample of grasps labelled by our Warp simulator, and their
geometric features computed (:mod:`labels.features`): ``--num`` per file on the judged half, ``--fit-num`` (default
all, what ``scenegen calibrate`` fits on) on the half the models are fitted on. The files are split in two halves by a fixed
rule on the object id (:func:`scenegen.app.calibrate.split_half`). Printed, per category and pooled, for the judged
half (``--half``, default ``check``): precision, recall, accuracy against FleX's ``object_in_gripper`` and the
majority-label baseline, for
- ``sim``: the simulator's own label (``--trials`` runs, the vote);
- ``geometry``: a calibration model on the geometric features alone, fitted on the other half;
- ``calibrated``: a calibration model on the features and the simulator's outcomes, fitted on the other half
  (what ``scenegen calibrate --sim`` makes);
- ``FleX's neighbours (oracle)``: not a labeller but the ceiling of one: the vote of FleX's own labels on the 5
  nearest other grasps of the same object (:func:`neighbour_vote`); it reads the judged object's labels.
Speeds: the simulator's grasps/s (2 processes), and the calibration's (features + model) grasps/s.

    python benchmarks/bench_calibrate.py [FILES or FOLDERS ...] [--num 200] [--fit-num N] [--half check|fit|all|categories]
        [--trials K] [--set FIELD=VALUE ...] [--jobs 2] [--json OUT.json] [--cache DIR]

``--half categories`` judges each category by models fitted on the other categories' files (both halves, ``--num``
grasps per file for both): labels for a kind of object the models never saw, as a user's new category gets them.

``--set`` overrides ``ShakeConfig`` fields (e.g. ``--set grip_force=5``), so a search can drive it
(``calibrate_search.py``). ``--half all`` prints the simulator alone on both halves (no models). ``--cache``
keeps each file's simulator outcomes per configuration, so a rerun with other model settings is quick.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from _common import ROOT
from labels import GraspFileError, load_grasps, panda
from labels.features import grasp_features
from scenegen import load_asset
from scenegen.app.calibrate import category_of, split_half
from scenegen.errors import MeshError
from sim import ShakeConfig, agreement, shake
from sim.calibration import SIM_INPUTS, fit_calibration, model_inputs
from sim.config import ADDED_FIELDS

DEFAULT_SOURCES = [ROOT.parent / "shared" / "flex" / "grasps", ROOT.parent / "shared" / "acronym" / "grasps"]


def grasp_files(sources: list[str | Path]) -> list[Path]:
    """The ``.h5`` files named or inside the folders named, sorted within each folder."""
    out: list[Path] = []
    for s in map(Path, sources):
        if s.is_dir():
            out.extend(sorted(s.glob("*.h5")))
        elif s.is_file():
            out.append(s)
        else:
            raise GraspFileError(f"{s}: no such file or folder")
    return out


#: fields that have no effect while another is at its value before it existed (``sim.config.ADDED_FIELDS``): left out
#: of the cache's key then (the tilt keyed as before it existed)
_DEPENDENT_FIELDS = {"object_normal_max_tilt": "contact_normal", "hand_inertia": "hand_mass", "hand_drive_frequency": "hand_mass",
                     "hand_drive_damping": "hand_mass", "firm_hold_translation": "firm_hold_rotation"}


def _cache_fields(config: ShakeConfig) -> dict:
    fields = dataclasses.asdict(config)
    for k, on in _DEPENDENT_FIELDS.items():
        if fields[on] == ADDED_FIELDS[on]:
            del fields[k]
    if fields["trials"] == 1 or fields["trial_variation"] == "pose":  # one run, or the pose vote: no firm holds
        fields.pop("firm_hold_rotation")
        fields.pop("firm_hold_translation", None)
        if fields["trials"] == 1:  # one run is the same run whatever the vote would vary
            fields["trial_variation"] = ADDED_FIELDS["trial_variation"]
    # a field added after the key was defined is left out while at the value that stood for it, so outcomes cached
    # before it existed stay valid
    return {k: v for k, v in fields.items() if not (k in ADDED_FIELDS and v == ADDED_FIELDS[k])}


def label_file(path: Path, mesh_root: str | None, num: int, config: ShakeConfig, device: str = "cpu", cache: str | None = None) -> dict:
    """``num`` grasps of one file (a fixed permutation of its grasps): FleX's labels, the simulator's qualities
    and the geometric features, with the time each took."""
    gf = load_grasps(path)
    flex = gf.grasps.qualities.get("flex", {})
    if "object_in_gripper" not in flex:
        raise GraspFileError(f"{path}: no FleX labels (grasps/qualities/flex/object_in_gripper)")
    asset = load_asset(path, mesh_root=mesh_root)
    n = len(gf.grasps)
    num = min(num, n)  # the cache's key counts the grasps taken, so "all" and 2000 of 2000 are one entry
    idx = np.sort(np.random.default_rng(0).permutation(n)[:num])
    T = gf.grasps.transforms[idx]
    t0 = time.perf_counter()
    feats = grasp_features(asset.work_mesh, T, panda(), mass=asset.mass, com=asset.com, inertia=asset.inertia)
    t_feat = time.perf_counter() - t0
    key = hashlib.sha256(json.dumps([path.name, num, device, _cache_fields(config)], sort_keys=True).encode()).hexdigest()[:16]
    cached = Path(cache) / f"{path.stem}_{key}.npz" if cache else None
    if cached is not None and cached.exists():
        z = np.load(cached)
        q, t_sim = {k: z[k] for k in z.files if k != "seconds"}, float(z["seconds"])
        was_cached = True
    else:
        was_cached = False
        t0 = time.perf_counter()
        q = shake(asset, T, config=config, device=device, workers=1)
        t_sim = time.perf_counter() - t0
        if cached is not None:
            cached.parent.mkdir(parents=True, exist_ok=True)
            np.savez(cached, seconds=t_sim, **q)
    return {
        "neighbours": neighbour_vote(gf.grasps.transforms, np.asarray(flex["object_in_gripper"]) > 0, idx).tolist(),
        "ours": (q["object_in_gripper"] > 0).tolist(),
        "flex": (np.asarray(flex["object_in_gripper"])[idx] > 0).tolist(),
        "fraction": q["success_fraction"].tolist(),
        "sim": {k: np.asarray(q[k], dtype=float).tolist() for k in SIM_INPUTS + ("non_finite",)},
        "features": feats.tolist(),
        "index": idx.tolist(),
        "seconds": t_sim,
        "cached": was_cached,
        "feature_seconds": t_feat,
    }


def neighbour_vote(transforms: np.ndarray, labels: np.ndarray, idx: np.ndarray, k: int = 5) -> np.ndarray:
    """An oracle, the ceiling of what a smooth function of the grasp can reach: for each grasp ``idx``, the
    majority of FleX's labels on the ``k`` nearest *other* grasps of the same object, in a pose distance (the
    grasp centre in metres, plus the approach and closing axes weighted by 2 cm; the closing axis's sign
    folded). It reads the reference labels of the very object it is judged on, so no labeller can use it."""
    from scipy.spatial import cKDTree

    T = np.asarray(transforms, dtype=np.float64)
    centre = T[:, :3, 3] + 0.1034 * T[:, :3, 2]  # the Panda's grasp centre, 10.34 cm along the approach
    x = T[:, :3, 0]
    x = x * np.sign(x[np.arange(len(x)), np.abs(x).argmax(axis=1)])[:, None]
    d = np.hstack([centre, 0.02 * T[:, :3, 2], 0.02 * x])
    _, nn = cKDTree(d).query(d[idx], k=k + 1)
    return labels[nn[:, 1:]].mean(axis=1) > 0.5


def figures(ours: np.ndarray, ref: np.ndarray) -> dict:
    """Agreement figures of ``(N,)`` bool labels against ``(N,)`` bool reference labels."""
    a = agreement(ours.astype(int), ref.astype(int))
    return {
        "n": a.n, "precision": a.precision, "recall": a.recall, "f1": a.f1, "accuracy": a.accuracy,
        "majority": max(ref.mean(), 1 - ref.mean()) if len(ref) else 1.0,
        "flex_success": float(ref.mean()) if len(ref) else 0.0, "our_success": float(ours.mean()) if len(ours) else 0.0,
    }


def line(name: str, f: dict, extra: str = "") -> str:
    return (f"{name:<46} n {f['n']:5d}  P {f['precision']:.3f}  R {f['recall']:.3f}  F1 {f['f1']:.3f}  "
            f"acc {f['accuracy']:.3f} (majority {f['majority']:.3f})  success FleX {f['flex_success']:.3f} "
            f"ours {f['our_success']:.3f}{extra}")


def parse_sets(items: list[str]) -> dict:
    fields = {f.name: str(f.type) for f in dataclasses.fields(ShakeConfig)}
    out = {}
    for it in items:
        k, _, v = it.partition("=")
        if k not in fields:
            sys.exit(f"bench_calibrate: --set {it}: ShakeConfig has no field {k!r}")
        t = fields[k]
        if v == "None" and "None" in t:  # an optional field switched off (grip_force=None: the grip per kilogram)
            out[k] = None
            continue
        out[k] = int(v) if t in ("int", "<class 'int'>") else v if "Literal" in t else float(v)
    return out


def _stack(results: dict, files: list[Path], key: str) -> np.ndarray:
    return np.concatenate([np.asarray(results[f][key]) for f in files])


def _sim_columns(results: dict, files: list[Path]) -> dict:
    return {k: np.concatenate([np.asarray(results[f]["sim"][k]) for f in files]) for k in SIM_INPUTS + ("non_finite",)}


def model_figures(results: dict, train: list[Path], judged: list[Path]) -> dict:
    """Fit the geometry-only and the calibrated model on ``train``; their labels on ``judged``. Nothing (an
    empty dict, the reason printed) where no model can be fitted: every reference label in ``train`` the same."""
    y_train = _stack(results, train, "flex")
    if len(y_train) == 0 or y_train.min() == y_train.max():
        kind = "none" if len(y_train) == 0 else "only successes" if y_train[0] else "only failures"
        print(f"no models: the {len(train)} files to fit them on hold {len(y_train)} grasps, {kind} by the reference")
        return {}
    f_train, f_judged = _stack(results, train, "features"), _stack(results, judged, "features")
    s_train, s_judged = _sim_columns(results, train), _sim_columns(results, judged)
    out = {}
    for name, sim_inputs in (("geometry", ()), ("calibrated", SIM_INPUTS)):
        t0 = time.perf_counter()
        m = fit_calibration(model_inputs(f_train, s_train, sim_inputs), y_train, sim_inputs=sim_inputs, hand="panda/mesh", reference={})
        fit_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        p = m.predict(model_inputs(f_judged, s_judged, sim_inputs))
        p = np.where(s_judged["non_finite"] > 0, 0.0, p) if sim_inputs else p
        out[name] = {"labels": p >= m.threshold, "fit_seconds": fit_s, "predict_seconds": time.perf_counter() - t0, "model": m}
    return out


def held_out_categories(results: dict, cat_of: dict) -> dict:
    """Each category judged by models fitted on the other categories' files; printed and returned by category
    and pooled (every category's labels together)."""
    cats = sorted(set(cat_of[f] for f in results))
    print(f"== each of {len(cats)} categories judged by models fitted on the others")
    pooled: dict[str, list] = {}  # labeller -> [(its labels, the reference), ...] over the categories it labelled
    out = {}
    for c in cats:
        mine = [f for f in results if cat_of[f] == c]
        other = [f for f in results if cat_of[f] != c]
        ref = _stack(results, mine, "flex")
        labellers = {"sim": _stack(results, mine, "ours")}
        labellers.update({k: v["labels"] for k, v in model_figures(results, other, mine).items()})
        out[c] = {name: figures(lab, ref) for name, lab in labellers.items()}
        for name, fig in out[c].items():
            print(line(f"held-out {c} ({len(mine)}) {name}", fig))
            pooled.setdefault(name, []).append((labellers[name], ref))
    out["pooled"] = {name: figures(np.concatenate([a for a, _ in p]), np.concatenate([r for _, r in p])) for name, p in pooled.items()}
    for name, fig in out["pooled"].items():
        print(line(f"held-out pooled ({len(results)}) {name}", fig))
    return out


def apply_speed(model, path: Path, mesh_root: str | None, repeats: int = 3) -> tuple[int, float]:
    """Grasps/s of a geometry-only model applied to every grasp of one file in this process (ray caster,
    features, model; the median of ``repeats``), the way label-grasps applies it."""
    from scenegen.app.calibrate import apply_calibration

    gf = load_grasps(path)
    asset = load_asset(path, mesh_root=mesh_root)
    _ = asset.work_mesh, asset.mass  # loading, not calibration
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        apply_calibration(model, asset, gf.grasps.transforms)
        times.append(time.perf_counter() - t0)
    return len(gf.grasps), float(np.median(times))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sources", nargs="*", help="ACRONYM grasp files or folders of them (default: ../shared/flex and ../shared/acronym)")
    p.add_argument("--mesh-root", default=None, help="root their object/file is relative to (default: the folder above each file's folder)")
    p.add_argument("--num", type=int, default=200, help="grasps per file judged (a fixed subsample; 2000: all)")
    p.add_argument("--fit-num", type=int, default=None, help="grasps per file the models are fitted on (default all, as "
                   "`scenegen calibrate` fits)")
    p.add_argument("--half", choices=["fit", "check", "all", "categories"], default="check",
                   help="the half judged (models fit on the other); categories: each category judged by models fitted on the others")
    p.add_argument("--trials", type=int, default=None, help="runs per grasp (default ShakeConfig.trials)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a ShakeConfig field")
    p.add_argument("--jobs", type=int, default=2, help="files labelled at once (one process each; 1 on CUDA)")
    p.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    p.add_argument("--quiet", action="store_true", help="no per-file lines")
    p.add_argument("--json", default=None, help="also write the figures to this file")
    p.add_argument("--sim-only", action="store_true", help="the simulator alone on the judged half (no models; what a search of its constants needs)")
    p.add_argument("--cache", default=None, metavar="DIR", help="keep the simulator's outcomes per file and configuration here")
    args = p.parse_args()
    sources = args.sources or [s for s in DEFAULT_SOURCES if s.exists()]
    if not sources:
        sys.exit(f"bench_calibrate: no grasp files given and none at {', '.join(map(str, DEFAULT_SOURCES))}")
    overrides = parse_sets(args.set)
    if args.trials is not None:
        overrides["trials"] = args.trials
    config = ShakeConfig(**overrides)
    try:
        files = [(f, category_of(f), split_half(f)) for f in grasp_files(sources)]
    except GraspFileError as e:
        sys.exit(f"bench_calibrate: {e}")
    if args.half == "categories":
        if args.sim_only:
            p.error("--half categories judges the models; --sim-only has none (use --half all for the simulator alone)")
        files = [(f, c, "categories") for f, c, _ in files]
        args.fit_num = args.num
    judged_halves = ("fit", "check") if args.half == "all" else (args.half,)
    models = args.half != "all" and not args.sim_only
    # the judged half, and the other one too where the models are fitted on it
    wanted = [(f, c, h) for f, c, h in files if models or h in judged_halves]
    fit_num = args.fit_num or 10**9
    print(f"{len(wanted)} files, {args.num} grasps each judged" + (f", models fitted on {args.fit_num or 'all'} per file" if models else "")
          + f", config overrides {overrides or 'none'}")
    jobs = args.jobs if args.device == "cpu" else 1
    t0 = time.perf_counter()
    results: dict[Path, dict] = {}
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        futures = {f: pool.submit(label_file, f, args.mesh_root, args.num if h in judged_halves else fit_num, config, args.device, args.cache)
                   for f, _, h in wanted}
        for f, fut in futures.items():
            try:
                results[f] = fut.result()
            except (GraspFileError, MeshError, ValueError) as e:  # a bad file is reported, the rest go on
                print(f"skipped {f.name}: {e}")
    wall = time.perf_counter() - t0
    report = {"overrides": overrides, "num": args.num, "fit_num": args.fit_num, "halves": {}, "models": {},
              "files": {f.name: {k: v for k, v in r.items() if k not in ("features", "sim")} for f, r in results.items()}}
    cat_of = {f: c for f, c, _ in files}
    if args.half == "categories":
        report["categories"] = held_out_categories(results, cat_of)
        judged_halves = ()
    for half in judged_halves:
        mine = [f for f, _, h in files if h == half and f in results]
        other = [f for f, _, h in files if h != half and f in results]
        if not mine:
            continue
        print(f"== {half} half: {len(mine)} objects" + (f" (models fitted on the other half's {len(other)})" if models else ""))
        if not args.quiet:
            for f in mine:
                r = results[f]
                print(line(f"  {f.stem[:32]}", figures(np.array(r["ours"]), np.array(r["flex"])), f"  {len(r['ours']) / r['seconds']:.1f} grasps/s"))
        ref = _stack(results, mine, "flex")
        cats = np.concatenate([[cat_of[f]] * len(results[f]["flex"]) for f in mine])
        labellers = {"sim": _stack(results, mine, "ours"), "FleX's neighbours (oracle)": _stack(results, mine, "neighbours")}
        fitted = model_figures(results, other, mine) if models and other else {}
        labellers.update({k: v["labels"] for k, v in fitted.items()})
        rep: dict = {}
        for c in sorted(set(cats)) + ["pooled"]:
            m = np.ones(len(cats), bool) if c == "pooled" else cats == c
            rep[c] = {name: figures(lab[m], ref[m]) for name, lab in labellers.items()}
            n_obj = len({f for f in mine if c == "pooled" or cat_of[f] == c})
            for name, fig in rep[c].items():
                print(line(f"{half} {c} ({n_obj}) {name}", fig))
        report["halves"][half] = {c: v["sim"] for c, v in rep.items()}
        report["models"][half] = {c: {k: v for k, v in d.items() if k != "sim"} for c, d in rep.items()}
        if fitted:
            n = len(ref)
            feat_s = sum(results[f]["feature_seconds"] for f in mine)
            for name, v in fitted.items():
                print(f"{name}: fitted on {len(_stack(results, other, 'flex'))} grasps in {v['fit_seconds']:.1f} s")
            n_all, sec = apply_speed(fitted["geometry"]["model"], mine[0], args.mesh_root)
            print(f"calibration speed (geometry-only model, ray casting + features + model, one process): {n_all} grasps of "
                  f"{mine[0].name} in {sec:.2f} s = {n_all / sec:,.0f} grasps/s; the calibrated labels also need the "
                  f"simulator's outcomes, so they run at the simulator's speed below")
            report["calibration_grasps_per_second"] = n_all / sec
    n = sum(len(r["ours"]) for r in results.values())
    cpu = sum(r["seconds"] for r in results.values())
    if any(r["cached"] for r in results.values()):  # the cache's runs: their own time, spread over the processes
        wall = cpu / jobs
        note = ", the simulator's outcomes from the cache: their first run's time"
    else:
        note = ""
    print(f"sim speed: {n} grasps x {config.trials} runs in {wall:.1f} s wall on {jobs} process(es), {args.device}: "
          f"{n / wall:.1f} grasps/s ({n / cpu:.1f} per process{note})")
    report["grasps_per_second"] = n / wall
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
