"""The ``scenegen`` command line.

Subcommands: ``make-scene``, ``render``, ``sample-grasps``, ``make-dataset``, ``export``, ``stats``, ``view``,
``label-grasps`` and ``calibrate``. This module only parses arguments, calls the application floor
(:mod:`scenegen.app.pipeline`, ``dataset``, ``labelling``, ``calibrate``, ``views``, ``cgn``, ``stats``) and
prints; each subcommand prints a short summary, and exits 2 with a one-line error (no traceback) on bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import logging
import os
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from scenegen.errors import UsageError

log = logging.getLogger("scenegen")


def _positive(kind: type = float):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (np.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
        return v

    return parse


#: The largest seed: scene and dataset files store it as a signed 64-bit integer.
MAX_SEED = 2**63 - 1
MAX_OBJECTS = 1000
MAX_VIEWS = 1000
MAX_GRASPS = 100_000
MAX_SCENES = 1_000_000


def _int_in(lo: int, hi: int):
    """An argparse type: a whole number in ``[lo, hi]``, else a clear error naming the range."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected a whole number from {lo} to {hi}, got {text}")
        return v

    return parse


def _add_object_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("object loading")
    s = g.add_mutually_exclusive_group()
    s.add_argument("--object-scale", type=_positive(), metavar="F", help="scale factor applied to object meshes")
    s.add_argument("--object-size", type=_positive(), metavar="METRES", help="longest bounding-box side of each object")
    s.add_argument("--random-size", action="store_true", help="longest side uniform in [0.06, 0.35] m (the paper's rule)")
    _add_mesh_checks(g)
    g.add_argument("--mesh-root", metavar="DIR", help="root that ACRONYM object/file paths are relative to")


def _add_mesh_checks(g) -> None:
    """The intake flags for meshes that fail the checks (``scenegen.assets.check_mesh``), for every command
    that loads meshes: the errors name them."""
    g.add_argument("--repair", action="store_true", help="make non-watertight meshes watertight: hole filling where the patch stays within 2%% of the input's "
                   "size, else voxel remeshing, which turns an open surface into a thin closed wall (an open-topped "
                   "cylinder becomes a cup, not a capped can; cap a container in the file to get a can)")
    g.add_argument("--keep-largest", action="store_true", help="keep the largest connected component instead of refusing")


def _object_options(args):
    from scenegen.assets import ObjectOptions

    return ObjectOptions(
        scale=args.object_scale,
        size=args.object_size,
        random_size=args.random_size,
        repair=args.repair,
        keep_largest=args.keep_largest,
        mesh_root=args.mesh_root,
    )


def _add_placement_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("placement")
    g.add_argument("--placement", choices=("gaussian", "uniform"), default="gaussian")
    g.add_argument("--gaussian-std", type=_positive(), default=0.1, metavar="METRES", help="std of the position Gaussian (default 0.1)")
    g.add_argument("--orientation", choices=("stable", "upright"), default="stable")
    g.add_argument("--max-attempts", type=_positive(int), default=100, help="candidate poses per object")


def _placement_options(args):
    from scenegen.placement import PlacementOptions

    return PlacementOptions(
        placement=args.placement, gaussian_std=args.gaussian_std, orientation=args.orientation, max_attempts=args.max_attempts
    )


def _add_hand_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--hand",
        choices=("mesh", "boxes"),
        default="mesh",
        help="the Panda's collision model for grasp sampling and scene culling: mesh (its convex collision "
        "pieces, exact; default) or boxes (enclosing boxes, conservative)",
    )


def _add_server_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="viewer address to bind (default 127.0.0.1; 0.0.0.0 exposes it to the network)")
    p.add_argument("--port", type=_int_in(1, 65535), default=8080, help="viewer port (default 8080); a taken port is an error")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scenegen", description="Physically labelled grasp datasets: objects, grasps, scenes.")
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages; on an error, print its traceback")
    # -v also after the subcommand: the subcommand's copy leaves the value alone unless given
    verbose = argparse.ArgumentParser(add_help=False)
    verbose.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help="log debug messages; on an error, print its traceback")
    sub = p.add_subparsers(dest="command", required=True)

    m = sub.add_parser("make-scene", parents=[verbose], help="place objects on a support and write the scene with its grasps")
    m.add_argument("--support", default="demo:table", help="support mesh (default: the demo table)")
    m.add_argument("--support-scale", type=_positive(), metavar="F", help="scale factor of the support mesh")
    m.add_argument("--objects", nargs="+", metavar="PATH", help="mesh files, ACRONYM .h5 grasp files or demo:NAME (default: the demo objects)")
    m.add_argument("--num-objects", type=_int_in(0, MAX_OBJECTS), metavar="N", help=f"objects to place, drawn from --objects (default: each once; at most {MAX_OBJECTS})")
    _add_object_options(m)
    _add_placement_options(m)
    m.add_argument("--free-height", type=_positive(), metavar="METRES", help="use every surface with this much free height above (shelves)")
    m.add_argument("--grasps", type=_int_in(1, MAX_GRASPS), default=2000, metavar="N", help=f"grasps sampled per object without grasps (1 to {MAX_GRASPS})")
    m.add_argument("--no-grasps", action="store_true", help="do not sample or cull grasps")
    m.add_argument("--label", action="store_true", help="label sampled grasps with the Warp shake simulator (objects from ACRONYM files keep theirs)")
    _add_hand_option(m)
    m.add_argument("--seed", type=_int_in(0, MAX_SEED), default=0, help="random seed, 0 to 2^63-1 (files store it as int64)")
    m.add_argument("--out", default="scene.h5", metavar="PATH.h5", help="the scene file (default scene.h5)")
    m.add_argument("--export", metavar="PATH.glb|PATH.obj", help="also write the whole scene as one mesh file")
    m.add_argument("--views", type=_int_in(0, MAX_VIEWS), default=0, metavar="N", help=f"render N views of the new scene (at most {MAX_VIEWS})")
    m.add_argument("--views-out", metavar="DIR", help="folder for the views (default: <out>_views)")
    m.add_argument("--rgb", action="store_true", help="also render colour images")
    m.add_argument("--ply", action="store_true", help="also write each view's point cloud as .ply")
    m.add_argument("--view", action="store_true", help="open the new scene in the web viewer (Ctrl-C stops it)")
    _add_server_options(m)

    r = sub.add_parser("render", parents=[verbose], help="render views of an existing scene file")
    r.add_argument("scene", metavar="SCENE.h5")
    r.add_argument("--views", type=_int_in(1, MAX_VIEWS), default=4, metavar="N", help=f"views to render (1 to {MAX_VIEWS})")
    r.add_argument("--out", required=True, metavar="DIR")
    r.add_argument("--seed", type=_int_in(0, MAX_SEED), default=0, help="random seed, 0 to 2^63-1")
    r.add_argument("--rgb", action="store_true", help="also render colour images")
    r.add_argument("--ply", action="store_true", help="also write each view's point cloud as .ply")

    s = sub.add_parser("sample-grasps", parents=[verbose], help="sample antipodal grasps of a mesh into an ACRONYM .h5 file")
    s.add_argument("mesh", help="mesh file or demo:NAME")
    s.add_argument("--grasps", type=_int_in(1, MAX_GRASPS), default=2000, metavar="N", help=f"grasps to sample (1 to {MAX_GRASPS})")
    s.add_argument("--num", dest="grasps", type=_int_in(1, MAX_GRASPS), default=argparse.SUPPRESS, help=argparse.SUPPRESS)  # old name
    s.add_argument("--out", required=True, metavar="OBJECT.h5")
    s.add_argument("--seed", type=_int_in(0, MAX_SEED), default=0, help="random seed, 0 to 2^63-1")
    s.add_argument("--label", action="store_true", help="also label the grasps with the Warp shake simulator")
    s.add_argument("--device", default="cpu", help="simulator device: cpu or cuda[:N]")
    _add_hand_option(s)
    _add_object_options(s)

    d = sub.add_parser("make-dataset", parents=[verbose], help="generate many scenes with grasps and views (resumable, parallel)")
    d.add_argument("--out", required=True, metavar="DIR")
    d.add_argument("--scenes", type=_int_in(1, MAX_SCENES), required=True, metavar="N", help=f"scenes to make (1 to {MAX_SCENES})")
    d.add_argument("--views", type=_int_in(0, MAX_VIEWS), default=2, metavar="V", help=f"views per scene (at most {MAX_VIEWS})")
    d.add_argument("--objects", nargs="+", metavar="PATH", help="mesh/.h5 files or folders of them, or demo:NAME (default: the demo objects)")
    d.add_argument("--support", nargs="+", metavar="PATH", help="support meshes or folders, one drawn per scene (default: demo:table; demo:cgn_table for Contact-GraspNet)")
    d.add_argument("--supports", dest="support", nargs="+", default=argparse.SUPPRESS, help=argparse.SUPPRESS)  # old name
    d.add_argument("--support-scale", type=_positive(), metavar="F", help="scale factor of the support meshes")
    d.add_argument("--num-objects", type=_int_in(0, MAX_OBJECTS), nargs="+", default=(3, 6), metavar="N",
                   help=f"objects per scene: N, or MIN MAX for a count drawn per scene (default 3 6; at most {MAX_OBJECTS})")
    d.add_argument("--objects-per-scene", dest="num_objects", type=_int_in(0, MAX_OBJECTS), nargs=2, default=argparse.SUPPRESS, help=argparse.SUPPRESS)  # old name
    d.add_argument("--grasps", type=_int_in(1, MAX_GRASPS), default=2000, metavar="N", help=f"grasps sampled per object without grasps (1 to {MAX_GRASPS})")
    d.add_argument("--label", action="store_true", help="label sampled grasps with the Warp shake simulator")
    d.add_argument("--calibration", metavar="MODEL.json", help="also write calibrated labels of sampled grasps with this model from `scenegen calibrate`")
    _add_hand_option(d)
    _add_object_options(d)
    _add_placement_options(d)
    d.add_argument("--seed", type=_int_in(0, MAX_SEED), default=0, help="random seed, 0 to 2^63-1 (stored as int64)")
    d.add_argument("--workers", type=_positive(int), default=os.cpu_count() or 1)
    d.add_argument("--backend", choices=("local", "dask"), default="local")
    d.add_argument("--scheduler", metavar="ADDRESS", help="join this Dask scheduler (default: a local cluster on 127.0.0.1)")

    ex = sub.add_parser("export", parents=[verbose], help="export a dataset for a grasp network's training loader")
    ex.add_argument("dataset", metavar="DIR")
    ex.add_argument("--format", choices=("contact-graspnet",), required=True)
    ex.add_argument("--out", required=True, metavar="CGN_ROOT")

    st = sub.add_parser("stats", parents=[verbose], help="dataset statistics as JSON and a figure")
    st.add_argument("dataset", metavar="DIR")
    st.add_argument("--plot", metavar="stats.png")
    st.add_argument("--json", metavar="stats.json", help="default: <DIR>/stats.json")

    vw = sub.add_parser("view", parents=[verbose], help="open a dataset, a scene .h5, a grasp .h5 or a mesh in the web viewer")
    vw.add_argument("path", help="a dataset folder (a scene picker), a dataset's scene folder, a scene .h5, a grasp .h5 or a mesh")
    _add_server_options(vw)
    vw.add_argument("--export", metavar="PAGE.html|DIR",
                    help="write self-contained HTML instead of serving: one page, or for a dataset one page per scene "
                    "into DIR (with --scene, that scene's page)")
    vw.add_argument("--scene", metavar="NAME", help="a dataset's scene to open first (its NNNNNN name or number)")
    vw.add_argument("--max-grasps", type=_positive(int), default=12, help="grasps drawn per object at first, spread over it (default 12)")
    vw.add_argument("--collided", action="store_true", help="also draw the grasps that collide with the scene at first")
    vw.add_argument("--mesh-root", metavar="DIR", help="root that ACRONYM object/file paths are relative to")

    lg = sub.add_parser("label-grasps", parents=[verbose], help="label grasps of ACRONYM .h5 files with the Warp shake simulator")
    lg.add_argument("grasp_files", nargs="+", metavar="OBJECT.h5|DIR",
                    help="grasp files, or folders of them; each file's other datasets are kept as they are")
    lg.add_argument("--relabel", action="store_true", help="label every grasp, not only those without a label")
    lg.add_argument("--device", default="cpu", help="cpu or cuda[:N]")
    lg.add_argument("--workers", type=_positive(int), help="CPU processes (default: one per core)")
    lg.add_argument("--chunk", type=_positive(int),
                    help="grasps labelled between two saves (default 512 on CPU, 4096 on CUDA: one GPU batch fills more of the device)")
    lg.add_argument("--trials", type=_positive(int),
                    help="runs per grasp, each on its own sampling of the object's surface (default 3; 1: a single run, 1.3-2x "
                    "faster); object_in_gripper = held in at least 66%% of them (2 of 3; the third run only where the first "
                    "two disagree; a first run that held firmly decides alone), success_fraction = the fraction of its runs held")
    lg.add_argument("--mesh-root", metavar="DIR", help="root that object/file is relative to")
    _add_mesh_checks(lg)
    lg.add_argument("--calibration", metavar="MODEL.json", help="also write calibrated labels (source 'calibrated') with this model from `scenegen calibrate`")

    ca = sub.add_parser("calibrate", parents=[verbose], help="fit a model from grasp geometry (and simulation) to reference labels such as FleX's")
    ca.add_argument("references", nargs="+", metavar="OBJECT.h5|DIR", help="ACRONYM grasp files with reference labels, or folders of them")
    ca.add_argument("--mesh-root", metavar="DIR", help="root that their object/file is relative to (default: the folder above each file's folder)")
    _add_mesh_checks(ca)
    ca.add_argument("--out", required=True, metavar="MODEL.json", help="the model file (JSON; loading it runs no code)")
    ca.add_argument("--source", default="flex", help="the reference labels' source under grasps/qualities/ (default flex)")
    ca.add_argument("--num", type=_int_in(1, MAX_GRASPS), metavar="N", help="grasps per file (a fixed subsample; default all)")
    ca.add_argument("--sim", action="store_true", help="also take the shake simulator's outcomes as inputs (slower to fit and to apply)")
    ca.add_argument("--trials", type=_positive(int), help="simulator runs per grasp with --sim (default 3; label-grasps --calibration then needs the same --trials)")
    ca.add_argument("--device", default="cpu", help="simulator device with --sim: cpu or cuda[:N]")
    ca.add_argument("--seed", type=_int_in(0, MAX_SEED), default=0, help="random seed of the subsample and the fit")
    return p


def _refuse_overwriting_inputs(outputs: dict[str, str | None], inputs: list[str]) -> None:
    """A one-line error when an output path (flag -> path) is one of the input files: writing it would
    destroy the input."""
    ins = {}
    for p in inputs:
        if p and not str(p).startswith("demo:") and Path(p).exists():
            ins[Path(p).resolve()] = p
    for flag, out in outputs.items():
        if out and Path(out).resolve() in ins:
            raise UsageError(f"{flag} {out}: is one of the inputs ({ins[Path(out).resolve()]}); writing it would destroy it")


def _check_output(flag: str, path: str | None, *, folder: bool = False) -> None:
    """Refuse, before any work, an output that cannot be written: its nearest existing folder is not
    writable, or a folder output is an existing file (or a file output an existing folder)."""
    if not path:
        return
    p = Path(path)
    if folder and p.exists() and not p.is_dir():
        raise UsageError(f"{flag} {path}: is a file, not a folder")
    if not folder and p.is_dir():
        raise UsageError(f"{flag} {path}: is a folder, not a file")
    parent = p if folder else p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{flag} {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {path}: the folder {parent} is not writable")


def _make_scene(args) -> int:
    if args.no_grasps:
        return _make_scene_with(args, None)
    from labels.cull_worker import CullWorker

    # forked first, before this process imports trimesh and the rest: the worker imports Warp and loads the
    # culling kernel (it needs neither trimesh nor FCL) while this process imports, loads and places the objects
    with CullWorker() as worker:
        return _make_scene_with(args, worker)


def _make_scene_with(args, worker) -> int:
    from scenegen.app.pipeline import DEMO_SOURCES, SceneRequest, build_scene
    from scenegen.scene_io import export_scene_mesh, save_scene

    _refuse_overwriting_inputs({"--out": args.out, "--export": args.export}, [args.support, *(args.objects or [])])
    _check_output("--out", args.out)
    _check_output("--export", args.export)
    if args.views:
        _check_output("--views-out", args.views_out or str(Path(args.out).with_suffix("")) + "_views", folder=True)
    if args.out and not args.out.endswith(".h5"):
        raise UsageError(f"--out {args.out}: the scene file must end in .h5")
    if args.export and Path(args.export).suffix.lower() not in (".glb", ".obj"):
        raise UsageError(f"--export {args.export}: must end in .glb or .obj")
    t0 = time.perf_counter()
    request = SceneRequest(
        support=args.support,
        support_scale=args.support_scale,
        objects=tuple(args.objects) if args.objects else DEMO_SOURCES,
        num_objects=args.num_objects,
        object_options=_object_options(args),
        placement=_placement_options(args),
        min_free_height=args.free_height,
        grasps_per_object=args.grasps,
        seed=args.seed,
        sample_grasps=not args.no_grasps,
        label=args.label,
        hand=args.hand,
    )
    scene = build_scene(request, progress=lambda msg: log.info("%s", msg), cull_worker=worker)
    if worker is not None:
        worker.release()  # it exits while this process writes (its core is free again); closed on leaving
    save_scene(args.out, scene)
    if args.export:
        export_scene_mesh(args.export, scene)
    if args.views:
        views_out = args.views_out or str(Path(args.out).with_suffix("")) + "_views"
        _render(scene, views_out, args.views, seed=args.seed, rgb=args.rgb, ply=args.ply)
    dt = time.perf_counter() - t0
    n_grasps = sum(len(o.grasps) for o in scene.placed if o.grasps is not None)
    n_free = sum(int(o.grasps.collision_free.sum()) for o in scene.placed if o.grasps is not None)
    print(f"scene: {len(scene.placed)} objects placed, {len(scene.failures)} not placed, on {scene.support.name}")
    for f in scene.failures:
        print(f"  warning: {f}")
    if n_grasps:
        print(f"grasps: {n_grasps} in the scene, {n_free} collision-free")
    print(f"wrote {args.out}" + (f" and {args.export}" if args.export else "") + f" in {dt:.2f} s")
    if args.view:
        _view(argparse.Namespace(path=args.out, mesh_root=None, scene=None, collided=False, export=None,
                                 max_grasps=12, host=args.host, port=args.port))
    return 0


def _count_range(values) -> tuple[int, int]:
    """``--num-objects N`` or ``--num-objects MIN MAX`` as a (MIN, MAX) range."""
    values = list(values)
    if len(values) == 1:
        return values[0], values[0]
    if len(values) != 2 or values[0] > values[1]:
        raise UsageError(f"--num-objects takes N or MIN MAX with MIN <= MAX, got {' '.join(map(str, values))}")
    return values[0], values[1]


def _make_dataset(args) -> int:
    from tqdm import tqdm

    from scenegen.assets import MESH_SUFFIXES
    from scenegen.app.dataset import DatasetSpec, generate_dataset
    from scenegen.sources import expand_sources
    from scenegen.app.executors import make_executor
    from scenegen.app.pipeline import DEMO_SOURCES

    spec = DatasetSpec(
        objects=expand_sources(args.objects, DEMO_SOURCES, MESH_SUFFIXES + (".h5",)),
        supports=expand_sources(args.support, ("demo:table",), MESH_SUFFIXES),
        support_scale=args.support_scale,
        objects_per_scene=_count_range(args.num_objects),
        views=args.views,
        grasps_per_object=args.grasps,
        label=args.label,
        calibration=_calibration_path(args.calibration, label=args.label),
        seed=args.seed,
        hand=args.hand,
        placement=_placement_options(args),
        object_options=_object_options(args),
    )
    t0 = time.perf_counter()
    created = not Path(args.out).exists()
    executor = make_executor(args.backend, workers=args.workers, scheduler=args.scheduler)
    try:
        with tqdm(total=args.scenes, desc="scenes", unit="scene", disable=None) as bar:
            def progress(done: int, total: int) -> None:
                bar.n = done
                bar.refresh()

            manifest = generate_dataset(args.out, spec, args.scenes, executor=executor, progress=progress)
    finally:
        executor.close()
    dt = time.perf_counter() - t0
    if not manifest.done and manifest.failed:
        # every scene failed: bad input (a garbage support or object), not a dataset; a folder this run made
        # is removed, so nothing is left behind
        first = sorted(manifest.failed.items())[0]
        if created:
            import shutil

            shutil.rmtree(args.out, ignore_errors=True)
        raise UsageError(f"every one of the {len(manifest.failed)} scenes failed; the first, {first[0]}: {first[1]}")
    print(f"dataset {args.out}: {len(manifest.done)} scenes done, {len(manifest.failed)} failed, in {dt:.1f} s ({args.backend}, {args.workers} workers)")
    if manifest.failed:
        for name, err in sorted(manifest.failed.items())[:5]:
            print(f"  failed scene {name}: {err}", file=sys.stderr)
        listed = Path(args.out) / "manifest.json"
        print(f"scenegen: error: {len(manifest.failed)} of {args.scenes} scenes failed (each with its reason under "
              f"'failed' in {listed}); rerun the same command to retry them", file=sys.stderr)
        return 1
    return 0


def _export(args) -> int:
    from scenegen.app.cgn import export_contact_graspnet

    files = export_contact_graspnet(args.dataset, args.out)
    grasps = 0
    for f in files:
        with np.load(f) as z:
            grasps += len(z["grasp_transforms"])
    print(f"wrote {len(files)} scenes with {grasps} successful collision-free grasps for Contact-GraspNet to {args.out}")
    if files and grasps == 0:
        print(f"scenegen: warning: no grasp of {args.dataset} is a labelled success, so the exported scenes hold no grasps "
              "(make the dataset with --label, or from ACRONYM files with FleX labels)", file=sys.stderr)
    return 0


def _stats(args) -> int:
    from scenegen.app.stats import dataset_stats, plot_stats, write_stats_json

    stats = dataset_stats(args.dataset)
    json_path = write_stats_json(stats, args.json or Path(args.dataset) / "stats.json")
    if args.plot:
        plot_stats(stats, args.plot)
    m = stats["object_success_rate"]
    free = stats["collision_free_fraction"]
    hands = ", ".join(f"{k} {v}" for k, v in sorted(stats["hand_models"].items())) or "none"
    success = f"mean success rate {m['mean']:.3f}" if m["count"] else "no labelled grasps (make the dataset with --label)"
    print(f"{stats['scenes']} scenes, {stats['objects_per_scene'].get('mean', 0):.1f} objects per scene, "
          f"{success}, "
          f"collision-free {'n/a' if free is None else f'{free:.3f}'} of {stats['scene_grasps']} scene grasps "
          f"(hand models: {hands}); wrote {json_path}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _view(args) -> int:
    from viewer import ViewerOptions, catalog_from_path
    from viewer.app import DEFAULT_LABELS

    catalog = catalog_from_path(args.path, mesh_root=args.mesh_root)
    start = catalog.index(args.scene) if args.scene is not None else 0
    labels = DEFAULT_LABELS + (("collided",) if args.collided else ())
    if args.export:
        from viewer import export_html, export_pages

        options = ViewerOptions(max_grasps=args.max_grasps, labels=labels)
        if len(catalog.entries) > 1 and args.scene is None:
            _check_output("--export", args.export, folder=True)
            pages = export_pages(catalog, args.export, options=options)
            print(f"wrote {len(pages)} pages to {args.export}")
        else:
            _check_output("--export", args.export)
            export_html(catalog.load(start), args.export, options=options)
            print(f"wrote {args.export}")
        return 0
    from viewer import Viewer

    v = Viewer(catalog, ViewerOptions(host=args.host, port=args.port, max_grasps=args.max_grasps, labels=labels), start=start)
    v.serve_forever(on_ready=lambda: print(f"viewer of {args.path} at {v.url} (Ctrl-C stops it)", flush=True))
    return 0


def _render(scene, out_dir: str, views: int, *, seed: int, rgb: bool, ply: bool = False) -> None:
    from tqdm import tqdm

    from scenegen.app.views import render_views

    from scenegen.app.seeds import scene_stream

    # the camera stream is its own child of the seed, so views do not change the scene's draws
    rng = scene_stream(seed, "cameras")
    t0 = time.perf_counter()
    with tqdm(total=views, desc="render", unit="view", disable=None) as bar:
        paths = render_views(scene, out_dir, views, rng=rng, rgb=rgb, clouds=ply, progress=lambda k: bar.update(1))
    print(f"rendered {len(paths)} views to {out_dir} in {time.perf_counter() - t0:.2f} s")


def _render_scene(args) -> int:
    from scenegen.scene_io import load_scene

    _check_output("--out", args.out, folder=True)
    scene = load_scene(args.scene)
    _render(scene, args.out, args.views, seed=args.seed, rgb=args.rgb, ply=args.ply)
    return 0


def _check_device_flag(device: str) -> None:
    """The simulator's device, checked once before any work: a one-line error naming the flag."""
    from sim.host import check_device

    try:
        check_device(device)
    except ValueError as e:
        raise UsageError(f"--device {device}: {e}") from None


def _calibration_path(path: str | None, *, label: bool) -> str | None:
    """The absolute path of a calibration model, checked up front (format, and that its simulator inputs
    will be there)."""
    if path is None:
        return None
    from sim.calibration import CalibrationModel

    model = CalibrationModel.load(path)
    if model.sim_inputs and not label:
        raise UsageError(f"--calibration {path}: the model takes the simulator's outcomes; add --label")
    return str(Path(path).resolve())


def _calibrate(args) -> int:
    from scenegen.app.calibrate import calibrate

    if args.sim:
        _check_device_flag(args.device)
    _check_output("--out", args.out)
    t0 = time.perf_counter()
    model, ref = calibrate(args.references, out=args.out, mesh_root=args.mesh_root, source=args.source, num=args.num,
                           seed=args.seed, with_sim=args.sim, trials=args.trials, device=args.device,
                           keep_largest=args.keep_largest, repair=args.repair)
    for path, reason in ref.skipped:
        print(f"scenegen: skipped {reason}", file=sys.stderr)
    n = len(ref.labels)
    print(f"fitted {args.out} on {n} grasps of {len(ref.files)} files (reference {args.source!r}, {ref.labels.mean():.3f} succeed; "
          f"inputs: {len(model.features)} geometric features" + (f" + {len(model.sim_inputs)} simulator outcomes" if model.sim_inputs else "")
          + f") in {time.perf_counter() - t0:.1f} s; features {n / max(ref.feature_seconds, 1e-9):.0f} grasps/s")
    return 2 if ref.skipped else 0


def _label(jobs, **kwargs) -> int:
    """Run :func:`scenegen.app.labelling.label_files` under one progress bar, printing its lines; the exit code."""
    from tqdm import tqdm

    from scenegen.app.labelling import label_files

    with tqdm(total=sum(len(j.todo) for j in jobs), desc="shake", unit="grasp", disable=None) as bar:
        report = label_files(jobs, progress=bar.update, line=bar.write, **kwargs)
    for msg in report.errors:
        print(f"scenegen: error: {msg}", file=sys.stderr)
    if report.errors:
        print(f"scenegen: {len(report.errors)} of {len(jobs)} grasp files failed (reported above); the others are labelled", file=sys.stderr)
        return 2
    return 0


def _label_grasps(args) -> int:
    from labels import read_grasp_file
    from scenegen.app.labelling import label_job
    from scenegen.sources import expand_sources, load_asset

    _check_device_flag(args.device)
    calibration = None
    if args.calibration:
        from sim.calibration import CalibrationModel

        calibration = CalibrationModel.load(args.calibration)
    jobs, failed = [], 0
    paths = [Path(p) for p in expand_sources(args.grasp_files, (), (".h5",))]
    for path in paths:
        try:
            gf = read_grasp_file(path)
            # plus the options the file records
            asset = load_asset(path, mesh_root=args.mesh_root, keep_largest=args.keep_largest, repair=args.repair)
        except (ValueError, OSError) as e:  # one bad file is reported; the others are labelled
            if len(paths) == 1:
                raise
            print(f"scenegen: error: {e}", file=sys.stderr)
            failed += 1
            continue
        jobs.append(label_job(asset, gf, path, relabel=args.relabel))
    code = _label(jobs, device=args.device, workers=args.workers, chunk=args.chunk, trials=args.trials, calibration=calibration)
    if failed:
        print(f"scenegen: {failed} of {len(paths)} grasp files could not be read (reported above)", file=sys.stderr)
        return 2
    return code


def _sample_grasps(args) -> int:
    from scenegen.app.pipeline import grasp_file_for, sample_object_grasps
    from scenegen.sources import load_asset, relative_mesh_file
    from labels import panda, write_grasp_file

    _refuse_overwriting_inputs({"--out": args.out}, [args.mesh])
    _check_output("--out", args.out)
    if args.label:
        _check_device_flag(args.device)
    t0 = time.perf_counter()
    out = Path(args.out)
    rng = np.random.default_rng(args.seed)
    o = _object_options(args)
    asset = load_asset(args.mesh, o, rng=rng)
    root = Path(o.mesh_root) if o.mesh_root else out.resolve().parent.parent
    mesh_file = relative_mesh_file(args.mesh, root)
    gripper = panda(args.hand)
    grasps = sample_object_grasps(asset, num=args.grasps, rng=rng, gripper=gripper)
    gf = grasp_file_for(asset, grasps, mesh_file=mesh_file, gripper=gripper)
    write_grasp_file(out, gf)
    print(f"wrote {len(grasps)} grasps of {args.mesh} (scale {asset.scale:.6g}) to {out} in {time.perf_counter() - t0:.2f} s")
    if args.label:
        from scenegen.app.labelling import label_job

        return _label([label_job(asset, gf, out, relabel=True)], device=args.device)
    return 0


def _expected_errors() -> tuple[type[BaseException], ...]:
    """The errors that report bad input (one line, exit 2): the packages' own, and the file system's.
    Anything else is a bug and ends in a traceback."""
    from labels import GraspFileError, GraspSamplingError
    from scenegen.errors import ScenegenError
    from viewer.content import ViewerError

    from sim.calibration import CalibrationError

    errors: list[type[BaseException]] = [ScenegenError, GraspFileError, GraspSamplingError, ViewerError, CalibrationError, OSError]
    try:
        from render.renderer import RenderError
    except ImportError:  # pragma: no cover - render's own imports are light
        pass
    else:
        errors.append(RenderError)
    return tuple(errors)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``scenegen`` command."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    # numpy's and the libraries' RuntimeWarnings (overflow, invalid casts on degenerate input) go to the log, shown
    # with -v only: what a user reads is the one-line error or the result, never a warning line before it
    logging.captureWarnings(True)
    logging.getLogger("py.warnings").setLevel(logging.DEBUG if args.verbose else logging.ERROR)
    handlers = {
        "make-scene": _make_scene,
        "sample-grasps": _sample_grasps,
        "label-grasps": _label_grasps,
        "render": _render_scene,
        "view": _view,
        "make-dataset": _make_dataset,
        "export": _export,
        "stats": _stats,
        "calibrate": _calibrate,
    }
    try:
        return handlers[args.command](args)
    except KeyboardInterrupt:
        print("scenegen: interrupted", file=sys.stderr)
        return 130
    except _expected_errors() as e:  # evaluated only when something was raised
        if args.verbose:
            traceback.print_exc()
        print(f"scenegen: error: {str(e) or e.__class__.__name__}", file=sys.stderr)
        return 2


def run() -> None:
    """The console script: :func:`main`, then an exit that leaves the garbage collector's work undone.

    Python's exit with trimesh, scipy and warp imported (module teardown and its cycle collections) took about
    0.5 s on 2 cores, after every file was written and closed: ``import trimesh, warp`` alone ran 1.93 s of wall
    time against 1.37 s with ``gc.freeze()`` before the exit, which moves every live object to the permanent
    generation that those collections skip. atexit handlers and flushes still run. Only here, never in
    :func:`main`, which tests and other code call in a process that goes on."""
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    run()
