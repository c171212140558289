"""Datasets of many scenes: generation (resumable, parallel).

The folder's format, the manifest and the consumer API (:class:`scenegen.Dataset`) are
:mod:`scenegen.dataset_files`.

Layout of a dataset folder ``DIR`` (see ``docs/formats.md``)::

    DIR/manifest.json             spec, objects, finished scenes (with their file checksums), failed scenes (error)
    DIR/journal.jsonl             scenes finished or failed since manifest.json was compacted (one line each)
    DIR/objects/<key>.h5          each object's sampled grasps (ACRONYM layout), made once before the scenes
    DIR/scenes/NNNNNN/scene.h5    the scene file (scenegen/scene_io.py)
    DIR/scenes/NNNNNN/view_MMM*   its rendered views (scenegen/app/views.py)
    DIR/.tmp/                     scenes being written; each is renamed into scenes/ when complete

Scene k is a function of (seed, k) and the spec only: whatever the worker count or backend.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import resource
import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labels import HAND_MODELS, HandModel, panda
from scenegen.dataset_files import FORMAT_VERSION, Manifest, ManifestJournal, file_sha256, scene_verified
from scenegen.errors import DatasetError, ScenegenError, UsageError
from scenegen.placement import PlacementOptions
from scenegen.assets import ObjectOptions
from scenegen.sources import load_asset
from scenegen.app.seeds import scene_streams

__all__ = ["DatasetSpec", "SceneJob", "generate_dataset", "scene_seed"]

log = logging.getLogger(__name__)

_worker_cache: dict = {}  # per process: sampled grasps by (source, scale, num, seed)
_asset_cache: dict = {}  # per process: loaded assets (stable poses and BVHs computed once)
_worker_renderer: list = []  # per process: the one render.Renderer of its scenes' views (its GL context and meshes kept)


@dataclass(frozen=True)
class DatasetSpec:
    """What a dataset is made of (stored in the manifest; a rerun must ask for the same).

    Attributes:
        objects: object sources (mesh files, ACRONYM .h5, ``demo:<name>``).
        supports: support sources (one is drawn per scene).
        support_scale: scale factor of the supports (None: their own units).
        objects_per_scene: ``(min, max)`` objects per scene, inclusive.
        views: rendered views per scene.
        grasps_per_object: sampled grasps for objects without grasps.
        label: label sampled grasps with the Warp shake simulator (objects from ACRONYM files keep theirs).
        calibration: absolute path of a calibration model (``scenegen calibrate``): sampled grasps also get
            calibrated labels (source ``calibrated``); None: none.
        seed: the run seed.
        placement: how objects are placed (:class:`scenegen.PlacementOptions`).
        object_options: how objects are loaded (:class:`scenegen.ObjectOptions`).
        hand: the Panda's collision model for sampling and culling (``"mesh"`` or ``"boxes"``).
    """

    objects: tuple[str, ...]
    supports: tuple[str, ...] = ("demo:table",)
    support_scale: float | None = None
    objects_per_scene: tuple[int, int] = (3, 6)
    views: int = 2
    grasps_per_object: int = 2000
    label: bool = False
    calibration: str | None = None
    seed: int = 0
    placement: PlacementOptions = field(default_factory=PlacementOptions)
    hand: HandModel = "mesh"
    object_options: ObjectOptions = field(default_factory=ObjectOptions)

    def __post_init__(self) -> None:
        for name, record in (("placement", PlacementOptions), ("object_options", ObjectOptions)):
            value = getattr(self, name)
            if isinstance(value, dict):  # the dicts of earlier releases, for one release
                warnings.warn(f"DatasetSpec.{name} takes a {record.__name__} now, not a dict", DeprecationWarning, stacklevel=3)
                object.__setattr__(self, name, record(**value))
            elif not isinstance(value, record):
                raise UsageError(f"DatasetSpec.{name} must be a {record.__name__}, got {type(value).__name__}")
        lo, hi = self.objects_per_scene
        if not (0 <= lo <= hi):
            raise UsageError(f"objects per scene must be a range min <= max with min >= 0, got {self.objects_per_scene}")
        if not self.objects or not self.supports:
            raise UsageError("a dataset needs at least one object source and one support")
        if self.hand not in HAND_MODELS:
            raise UsageError(f"hand model {self.hand!r} is not one of {HAND_MODELS}")
        if self.views < 0:
            raise UsageError(f"views must be >= 0, got {self.views}")

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)  # the option records become dicts of all their fields
        return json.loads(json.dumps(d))  # as it reads back from the manifest (tuples become lists)

    @staticmethod
    def from_json(d: dict) -> DatasetSpec:
        d = dict(d)
        d["objects"], d["supports"], d["objects_per_scene"] = tuple(d["objects"]), tuple(d["supports"]), tuple(d["objects_per_scene"])
        placement = dict(d.get("placement") or {})  # older manifests hold only the fields that were set
        if "gaussian_offset" in placement:
            placement["gaussian_offset"] = tuple(placement["gaussian_offset"])
        d["placement"] = PlacementOptions(**placement)
        d["object_options"] = ObjectOptions(**(d.get("object_options") or {}))
        d.setdefault("hand", "boxes")  # manifests from before the mesh hand model were culled with boxes
        return DatasetSpec(**d)


def scene_seed(seed: int, k: int) -> int:
    """The integer seed of scene ``k`` of a run with ``seed`` (independent of workers and order)."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(k)]).generate_state(1, dtype=np.uint32)[0])


def _object_key(source: str) -> str:
    import zlib

    stem = Path(source.split(":")[-1]).stem if not source.startswith("demo:") else source[5:]
    return f"{zlib.crc32(source.encode()):08x}_{stem}"


def _object_task(job: tuple[str, dict, str]) -> dict:
    """Sample (and optionally label) one object's grasps and write them to ``DIR/objects/`` (a worker)."""
    from labels import write_grasp_file
    from scenegen.app.pipeline import cached_object_grasps, grasp_file_for, object_grasp_seed

    out, spec_json, source = job
    spec = DatasetSpec.from_json(spec_json)
    asset = load_asset(source, spec.object_options)  # not random_size: that has no objects phase
    path = Path(out) / "objects" / f"{_object_key(source)}.h5"
    _prepare_placement(asset, spec)
    if asset.grasps is not None:  # an ACRONYM file brings its own
        return {"source": source, "file": None, "scale": asset.scale}
    grasps = cached_object_grasps(asset, num=spec.grasps_per_object, seed=object_grasp_seed(spec.seed, asset), gripper=panda(spec.hand))
    if spec.label:
        from sim import SOURCE, shake

        grasps.qualities[SOURCE] = shake(asset, grasps, workers=1)
    if spec.calibration:
        from scenegen.app.calibrate import apply_calibration
        from sim.calibration import SOURCE as CALIBRATED, CalibrationModel

        model = _worker_cache.get(("calibration", spec.calibration)) or CalibrationModel.load(spec.calibration)
        _worker_cache[("calibration", spec.calibration)] = model
        grasps.qualities[CALIBRATED] = apply_calibration(model, asset, grasps.transforms, sim_qualities=grasps.qualities.get("warp"))
    write_grasp_file(path, grasp_file_for(asset, grasps, mesh_file=source))
    return {"source": source, "file": path.relative_to(out).as_posix(), "scale": asset.scale, "sha256": file_sha256(path)}


def _prepare_placement(asset, spec: DatasetSpec) -> None:
    """Build, once, what every scene worker reads of the object to place it (into the disk cache). A mesh it
    fails on is logged; the scenes that draw that object fail with the same error and are recorded."""
    from scenegen.app.executors import data_errors
    from scenegen.placement import prepare_asset

    try:
        prepare_asset(asset, spec.placement)
    except data_errors() as e:
        log.warning("object %s: %s", asset.source, e)


def _load_object_grasps(out: Path, spec: DatasetSpec, objects: dict) -> None:
    """Fill this worker's grasp cache from the object files (keys as :func:`scenegen.app.pipeline.build_scene` uses)."""
    from labels import read_grasp_file
    from scenegen.app.pipeline import grasp_cache_key

    for source, entry in objects.items():
        if not entry.get("file"):
            continue
        key = grasp_cache_key(source, entry["scale"], spec.grasps_per_object, spec.seed, spec.hand)
        if key not in _worker_cache:
            _worker_cache[key] = read_grasp_file(out / entry["file"]).grasps


@dataclass(frozen=True)
class SceneJob:
    """One scene for a worker to make.

    Attributes:
        out: the dataset folder.
        spec: the run's :class:`DatasetSpec` as JSON (what crosses to a worker process).
        index: the scene's number ``k`` (its seed is ``scene_seed(spec seed, k)``).
        objects: the manifest's object entries (each object's grasp file).
    """

    out: str
    spec: dict
    index: int
    objects: dict

    @property
    def name(self) -> str:
        """The scene's folder name, ``NNNNNN``."""
        return f"{self.index:06d}"


def _scene_task(job: SceneJob) -> dict:
    """Build, render and write scene ``job.index`` into the dataset folder (runs in a worker)."""
    from scenegen.app.pipeline import SceneRequest, build_scene
    from scenegen.scene_io import save_scene

    spec = DatasetSpec.from_json(job.spec)
    out, k, objects = Path(job.out), job.index, job.objects
    _load_object_grasps(out, spec, objects)
    s = scene_seed(spec.seed, k)
    streams = scene_streams(s)
    support = spec.supports[int(streams["support"].integers(len(spec.supports)))]
    lo, hi = spec.objects_per_scene
    n = int(streams["object_count"].integers(lo, hi + 1))
    request = SceneRequest(
        support=support,
        support_scale=spec.support_scale,
        objects=spec.objects,
        num_objects=n,
        object_options=spec.object_options,
        placement=spec.placement,
        grasps_per_object=spec.grasps_per_object,
        seed=s,
        label=spec.label,
        hand=spec.hand,
    )
    t0 = time.perf_counter()
    scene = build_scene(request, grasp_cache=_worker_cache, grasp_seed=spec.seed, asset_cache=_asset_cache)
    name = job.name
    tmp = out / ".tmp" / f"{name}.{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    save_scene(tmp / "scene.h5", scene)
    if spec.views:
        from scenegen.app.views import render_views

        if not _worker_renderer:
            import atexit

            from render import Renderer
            from scenegen.app.views import render_items

            _worker_renderer.append(Renderer(render_items(scene)))
            atexit.register(_worker_renderer[0].close)  # its GL context released before the interpreter's teardown
        render_views(scene, tmp, spec.views, rng=streams["cameras"], renderer=_worker_renderer[0])
    final = out / "scenes" / name
    if final.exists():
        shutil.rmtree(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, final)  # the scene appears complete or not at all
    return {
        "scene": name,
        "sha256": file_sha256(final / "scene.h5"),
        "objects": len(scene.placed),
        "not_placed": len(scene.failures),
        "seconds": round(time.perf_counter() - t0, 3),
        "max_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }


def generate_dataset(
    out: str | os.PathLike[str],
    spec: DatasetSpec,
    scenes: int,
    *,
    executor,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Generate scenes ``0 .. scenes-1`` into ``out``, resuming what a previous run finished.

    Finished scenes whose files match the manifest checksum are skipped; a missing or corrupt one is
    made again; a failing scene is recorded with its error and the run goes on. Each scene's outcome is
    one line appended to the dataset's journal (O(1) per scene), folded into ``manifest.json`` when the run
    ends, so an interrupted run leaves a valid dataset.

    Returns:
        The :class:`Manifest` (``done``: name -> entry, ``failed``: name -> error, ...).

    Raises:
        ValueError: ``out`` holds a dataset made with a different spec.
        ScenegenError: another run is writing into ``out`` (the folder is locked for the run).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        return _generate(out, spec, scenes, executor=executor, progress=progress)


#: The lock file a run holds in its dataset folder.
LOCK = ".scenegen.lock"


@contextlib.contextmanager
def folder_lock(out: Path):
    """Hold an exclusive lock on the dataset folder ``out`` for a run (``fcntl.flock`` on ``out/.scenegen.lock``;
    released when the run ends or its process dies).

    Raises:
        ScenegenError: another run holds it.
    """
    import fcntl

    with open(out / LOCK, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ScenegenError(
                f"{out}: another make-dataset run is writing into this folder (it holds {out / LOCK}); "
                "wait for it to finish, or use another --out"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _generate(out: Path, spec: DatasetSpec, scenes: int, *, executor, progress) -> Manifest:
    """:func:`generate_dataset`'s work, under the folder lock."""
    manifest = Manifest.load(out) or Manifest(FORMAT_VERSION, spec.to_json())
    if manifest.format_version != FORMAT_VERSION:
        raise DatasetError(
            f"{out}: holds a dataset of format version {manifest.format_version} (this scenegen writes "
            f"{FORMAT_VERSION}, whose scenes differ for the same seed); use another --out to make a new one"
        )
    if DatasetSpec.from_json(manifest.spec).to_json() != spec.to_json():  # older manifests: fields left out
        raise DatasetError(f"{out}: holds a dataset made with other options; use another --out or the same options")
    todo = []
    for k in range(scenes):
        name = f"{k:06d}"
        entry = manifest.done.get(name)
        if entry is not None and scene_verified(out, name, entry):
            continue
        if entry is not None:
            log.warning("%s: scene %s is missing or corrupt; making it again", out, name)
            manifest.done.pop(name)
        todo.append(k)
    pending = {f"{k:06d}" for k in todo}
    manifest.failed = {k: v for k, v in manifest.failed.items() if k not in pending}
    shutil.rmtree(out / ".tmp", ignore_errors=True)
    if not spec.object_options.random_size and todo:
        # objects first: each object's grasps are sampled once, in parallel, not once per worker
        objects = manifest.objects
        need = [
            src for src in dict.fromkeys(spec.objects)
            if src not in objects
            or (objects[src].get("file") and not (
                (out / objects[src]["file"]).is_file() and file_sha256(out / objects[src]["file"]) == objects[src]["sha256"]))
        ]
        for job, result, error in executor.map_unordered(_object_task, [(str(out), spec.to_json(), src) for src in need]):
            if error is None:
                objects[job[2]] = result
            else:  # scenes that draw it will fail with the same error and be recorded
                log.warning("object %s: %s", job[2], error)
    manifest.compact(out)  # the snapshot the journal of this run appends to
    done_before = scenes - len(todo)
    if progress:
        progress(done_before, scenes)
    spec_json = spec.to_json()
    count = done_before
    jobs = [SceneJob(str(out), spec_json, k, manifest.objects) for k in todo]
    with ManifestJournal(out, manifest) as journal:
        for job, result, error in executor.map_unordered(_scene_task, jobs):
            if error is None:
                journal.done(job.name, result)
            else:
                log.warning("scene %s failed: %s", job.name, error)
                journal.failed(job.name, error)
            count += 1
            if progress:
                progress(count, scenes)
    manifest.compact(out)
    shutil.rmtree(out / ".tmp", ignore_errors=True)
    return manifest
