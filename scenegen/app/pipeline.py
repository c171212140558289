"""The pipeline that the CLI drives: objects -> grasps -> scene -> scene grasps (-> views).

Functions here integrate the libraries (``labels``, ``sim``, ``render``) over scenegen's records.
"""

from __future__ import annotations

import logging
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from labels import GraspFile, GraspSamplingError, GraspSet, Gripper, HandModel, ObjectInfo, panda, sample_antipodal
from labels.cull_worker import CullWorker
from scenegen.assets import ObjectAsset, ObjectOptions
from scenegen.sources import load_asset
from scenegen.demo import DEMO_OBJECTS
from scenegen.errors import UsageError
from scenegen.app.seeds import scene_streams
from scenegen.placement import PlacementOptions
from scenegen.scene import Scene, add_scene_grasps, make_scene

__all__ = [
    "SceneRequest",
    "build_scene",
    "sample_object_grasps",
    "cached_object_grasps",
    "grasp_file_for",
    "grasp_cache_key",
    "DEMO_SOURCES",
]

log = logging.getLogger(__name__)

DEMO_SOURCES = tuple(f"demo:{n}" for n in DEMO_OBJECTS)


def grasp_cache_key(source: str, scale: float, num: int, seed: int, hand: str) -> tuple:
    """The key of an object's sampled grasps in a grasp cache: they depend on these alone."""
    return (str(source), round(float(scale), 12), int(num), int(seed), str(hand))


@dataclass(frozen=True)
class SceneRequest:
    """Everything that determines one scene.

    Attributes:
        support: support mesh path, ``demo:table`` by default.
        support_scale: scale factor for the support mesh.
        objects: object sources (mesh files, ACRONYM .h5 files, ``demo:<name>``).
        num_objects: how many to place, drawn from ``objects`` with replacement; None: each once.
        object_options: loading options of the objects.
        placement: placement options.
        min_free_height: None: surfaces open from above; else every surface with that free height (m).
        grasps_per_object: grasps sampled for objects that bring none.
        seed: the seed everything is drawn from.
        sample_grasps: sample grasps for objects without any (and cull all grasps in the scene).
        label: label sampled grasps with the Warp shake simulator (source ``warp``).
        hand: the Panda's collision model for sampling and culling, ``"mesh"`` (exact) or ``"boxes"``
            (conservative), see :data:`labels.HAND_MODELS`.
    """

    support: str = "demo:table"
    support_scale: float | None = None
    objects: tuple[str, ...] = DEMO_SOURCES
    num_objects: int | None = None
    object_options: ObjectOptions = ObjectOptions()
    placement: PlacementOptions = PlacementOptions()
    min_free_height: float | None = None
    grasps_per_object: int = 2000
    seed: int = 0
    sample_grasps: bool = True
    label: bool = False
    hand: HandModel = "mesh"


def sample_object_grasps(
    asset: ObjectAsset,
    *,
    num: int,
    rng: np.random.Generator,
    gripper: Gripper | None = None,
    progress=None,
    allow_fewer: bool = True,
) -> GraspSet:
    """Antipodal grasps for an asset (object frame), using the asset's friction.

    With ``allow_fewer`` (default) an object that yields some but fewer than ``num`` grasps keeps what was
    found (with a warning); none at all raises :class:`labels.GraspSamplingError`.
    """
    from labels import MeshCollider

    collider = MeshCollider([asset.work_mesh], [np.eye(4)])  # the collision stage shares the mesh's BVH
    try:
        result = sample_antipodal(
            asset.work_mesh,
            gripper or panda(),
            rng=rng,
            num=num,
            friction=asset.friction,
            collider=collider,
            progress=progress,
            allow_fewer=allow_fewer,
        )
    except GraspSamplingError as e:  # name the object: the sampler sees only a mesh
        raise GraspSamplingError(f"{asset.source}: {e}") from None
    log.info("%s: %d grasps, rejection ratio %.3f", asset.name, len(result.grasps), result.rejection_ratio)
    return result.grasps


def cached_object_grasps(asset: ObjectAsset, *, num: int, seed: np.random.SeedSequence, gripper: Gripper) -> GraspSet:
    """:func:`sample_object_grasps` from a fresh stream of ``seed``, through the disk cache
    (:func:`labels.diskcache.cached_arrays`): the same grasps, sampled once per machine.

    The key is everything the sampled grasps depend on: the object's mesh (vertices and faces), its friction,
    ``num``, the state ``seed`` generates, the gripper's geometry and collision model, and
    :data:`labels.antipodal.SAMPLER_VERSION`. An object with no grasps raises
    :class:`labels.GraspSamplingError` every time (nothing is cached); one with fewer than ``num`` warns again
    when read back."""
    from labels.antipodal import SAMPLER_VERSION
    from labels.diskcache import cached_arrays

    mesh = asset.work_mesh
    inputs = [mesh.vertices, mesh.faces, [asset.friction, num], seed.generate_state(8), *gripper.content()]
    built = []

    def build() -> dict[str, np.ndarray]:
        built.append(True)
        grasps = sample_object_grasps(asset, num=num, rng=np.random.default_rng(seed), gripper=gripper)
        return {"transforms": grasps.transforms}

    transforms = cached_arrays("object_grasps", SAMPLER_VERSION, inputs, build)["transforms"]
    if not built and len(transforms) < num:
        log.warning("%s: %d of %d grasps (as sampled before, read from the cache)", asset.source, len(transforms), num)
    return GraspSet(transforms)


def grasp_file_for(asset: ObjectAsset, grasps: GraspSet, *, mesh_file: str, gripper: Gripper | None = None) -> GraspFile:
    """An ACRONYM grasp-file record for ``asset`` with ``grasps`` (mesh path relative to a mesh root)."""
    g = gripper or panda()
    info = ObjectInfo(
        file=mesh_file,
        scale=asset.scale,
        mass=asset.mass,
        density=asset.density,
        friction=asset.friction,
        volume=asset.volume,
        com=asset.com,
        inertia=asset.inertia,
        keep_largest=asset.keep_largest,
        repair=asset.repair,
    )
    return GraspFile(grasps, info, g.name, np.array([g.max_aperture / 2]))


def _load_objects(request: SceneRequest, rng: np.random.Generator, asset_cache: dict | None = None) -> list[ObjectAsset]:
    sources = list(request.objects)
    if not sources:
        raise UsageError("no objects given")
    if request.num_objects is None:
        picks = sources
    else:
        if request.num_objects < 0:
            raise UsageError(f"--num-objects must be >= 0, got {request.num_objects}")
        picks = [sources[i] for i in rng.integers(0, len(sources), size=request.num_objects)]
    o = request.object_options
    # assets (and what they cache: stable poses, BVH) are reused across scenes when sizes are not random
    cache: dict = {} if asset_cache is None or o.random_size else asset_cache
    assets = []
    for src in picks:
        key = (src, o)
        if o.random_size or key not in cache:
            asset = load_asset(src, o, rng=rng)
            if o.random_size:
                assets.append(asset)
                continue
            cache[key] = asset
        assets.append(cache[key])
    return assets


def object_grasp_seed(seed: int, asset: ObjectAsset) -> np.random.SeedSequence:
    """The seed of an object's sampled grasps: a function of the run seed, its source and its scale only,
    so the same object gets the same grasps in every scene and every worker (and they can be cached)."""
    key = zlib.crc32(f"{asset.source}|{asset.scale:.12g}".encode())
    return np.random.SeedSequence([int(seed) & 0xFFFFFFFF, key])


def build_scene(
    request: SceneRequest,
    *,
    progress: Callable[[str], None] | None = None,
    grasp_cache: dict | None = None,
    grasp_seed: int | None = None,
    asset_cache: dict | None = None,
    cull_worker: CullWorker | None = None,
) -> Scene:
    """Build one scene from a request: load, place, sample missing grasps, cull grasps in the scene.

    Random streams are spawned from ``request.seed`` for objects and placement; sampled grasps draw
    from :func:`object_grasp_seed` (``grasp_seed`` defaults to ``request.seed``), so the scene is a
    function of the request alone.

    Args:
        grasp_cache: optional dict (source, scale, ...) -> GraspSet reused across scenes of one process.
        asset_cache: optional dict of loaded assets, the support's included (with their cached stable poses
            and BVHs), reused across scenes of one process.
        cull_worker: a :class:`labels.cull_worker.CullWorker` started earlier, to cull the scene's grasps in.
    """
    streams = scene_streams(request.seed)
    rng_objects, rng_place = streams["objects"], streams["placement"]
    grasp_seed = request.seed if grasp_seed is None else grasp_seed
    cache = {} if grasp_cache is None else grasp_cache
    if request.sample_grasps and cull_worker is not None:
        cull_worker.offer_hand(panda(request.hand))  # read there while this process loads and places
    o = request.object_options  # its mesh checks' flags go for the support too (a table with separate legs)
    support_key = ("support", request.support, request.support_scale, o.repair, o.keep_largest)
    support = None if asset_cache is None else asset_cache.get(support_key)
    if support is None:  # loaded once per process where assets are cached: the same mesh object every scene
        support = load_asset(request.support, scale=request.support_scale, repair=o.repair, keep_largest=o.keep_largest)
        if asset_cache is not None:
            asset_cache[support_key] = support
    objects = _load_objects(request, rng_objects, asset_cache)
    if progress:
        progress(f"placing {len(objects)} objects")
    scene = make_scene(
        support, objects, rng=rng_place, options=request.placement, min_free_height=request.min_free_height, seed=request.seed
    )
    if request.sample_grasps:
        gripper = panda(request.hand)

        def key(a: ObjectAsset) -> tuple:
            return grasp_cache_key(a.source, a.scale, request.grasps_per_object, grasp_seed, request.hand)

        for o in scene.placed:
            a = o.asset
            if a.grasps is None and key(a) not in cache:
                if progress:
                    progress(f"sampling grasps for {o.name}")
                try:
                    grasps = cached_object_grasps(a, num=request.grasps_per_object, seed=object_grasp_seed(grasp_seed, a), gripper=gripper)
                    if request.label:
                        from sim import SOURCE, shake

                        grasps.qualities[SOURCE] = shake(a, grasps, workers=1)
                    cache[key(a)] = grasps
                except GraspSamplingError as e:  # reported; the scene goes on without this object's grasps
                    log.warning("%s: no grasps: %s", o.name, e)
                    cache[key(a)] = None
        add_scene_grasps(
            scene, gripper=gripper, grasps_for=lambda a: a.grasps if a.grasps is not None else cache.get(key(a)), worker=cull_worker
        )
    return scene
