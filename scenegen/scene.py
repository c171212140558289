"""The scene record and scene construction: a support, objects placed on it, their grasps in the scene."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from labels import GraspSet, Gripper, MeshCollider, collision_free_grasps, panda
from labels.cull_worker import CullWorker
from scenegen.assets import ObjectAsset
from scenegen.errors import PlacementError
from scenegen.placement import PlacementFailure, PlacementOptions, Placer
from scenegen.support import SupportSurface, find_support_surfaces, select_surfaces

__all__ = ["SceneGrasps", "SceneObject", "Scene", "make_scene", "add_scene_grasps"]

log = logging.getLogger(__name__)


@dataclass
class SceneGrasps:
    """One object's grasps in a scene.

    Attributes:
        transforms: ``(N, 4, 4)`` world-frame gripper poses (``T_world_gripper``).
        collision_free: ``(N,)`` bool, the open gripper touches no other scene geometry.
        label: ``(N,)`` int8 label from ``source``: 1 success, 0 failure, -1 unknown.
        source: the label source (``"flex"``, ``"warp"``) or None when unlabelled.
    """

    transforms: np.ndarray
    collision_free: np.ndarray
    label: np.ndarray
    source: str | None

    @property
    def success(self) -> np.ndarray:
        """``(N,)`` bool: labelled a success and collision-free in the scene."""
        return (self.label == 1) & self.collision_free

    def __len__(self) -> int:
        return len(self.transforms)


@dataclass(eq=False)
class SceneObject:
    """An object in a scene.

    Attributes:
        name: unique within the scene.
        asset: the object asset (mesh in its own frame).
        T_world_object: ``(4, 4)`` pose.
        is_support: True for the support (the table).
        surface: index into ``Scene.surfaces`` of the surface it rests on (None for the support).
        grasps: its grasps in the scene, once computed.
    """

    name: str
    asset: ObjectAsset
    T_world_object: np.ndarray
    is_support: bool = False
    surface: int | None = None
    grasps: SceneGrasps | None = None

    @property
    def mesh_world(self) -> trimesh.Trimesh:
        """A copy of the mesh in the world frame."""
        return self.asset.mesh.copy().apply_transform(self.T_world_object)


@dataclass(eq=False)
class Scene:
    """A support with objects on it.

    Attributes:
        objects: the support first, then the placed objects.
        surfaces: the support surfaces objects were placed on (world frame).
        seed: the seed that made the scene, if known.
        failures: objects that could not be placed, with the reasons.
        hand_model: the gripper collision model that culled the grasps (``Gripper.hand_model``, e.g.
            ``"panda/mesh"``); None before grasps are added.
    """

    objects: list[SceneObject]
    surfaces: list[SupportSurface] = field(default_factory=list)
    seed: int | None = None
    failures: list[PlacementFailure] = field(default_factory=list)
    hand_model: str | None = None

    @property
    def support(self) -> SceneObject:
        """The support object."""
        return next(o for o in self.objects if o.is_support)

    @property
    def placed(self) -> list[SceneObject]:
        """The objects other than the support."""
        return [o for o in self.objects if not o.is_support]

    def __getitem__(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)


    def to_trimesh(self) -> trimesh.Scene:
        """The scene as a trimesh Scene with one named node per object."""
        s = trimesh.Scene()
        for o in self.objects:
            s.add_geometry(o.asset.mesh, node_name=o.name, geom_name=o.name, transform=o.T_world_object)
        return s


def make_scene(
    support: ObjectAsset,
    objects: Sequence[ObjectAsset],
    *,
    rng: np.random.Generator,
    options: PlacementOptions = PlacementOptions(),
    T_world_support: np.ndarray | None = None,
    min_free_height: float | None = None,
    support_kwargs: dict | None = None,
    seed: int | None = None,
) -> Scene:
    """Place ``objects`` on ``support``.

    Args:
        support: the support asset (e.g. a table).
        objects: the assets to place, in order; an asset may appear several times.
        rng: the only source of randomness.
        options: how poses are sampled.
        T_world_support: ``(4, 4)`` pose of the support (identity by default).
        min_free_height: None: surfaces open from above; a length: every surface with that free height.
        support_kwargs: passed to :func:`find_support_surfaces` (``normal_tolerance``, ``min_area``, ``clearance``).
        seed: recorded in the scene.

    Returns:
        The scene; objects that could not be placed are listed in ``scene.failures`` (and logged).

    Raises:
        SupportError: the support has no usable surface.
        PlacementError: objects were asked for and none could be placed.
    """
    T_ws = np.eye(4) if T_world_support is None else np.asarray(T_world_support, dtype=np.float64)
    found = _support_surfaces(support, T_ws, support_kwargs or {})
    surfaces = select_surfaces(found, min_free_height=min_free_height, where=support.source)
    placer = Placer(support, T_ws, surfaces, options)
    scene = Scene([SceneObject(support.name, support, T_ws, is_support=True)], surfaces, seed)
    counts: dict[str, int] = {}
    for asset in objects:
        counts[asset.name] = counts.get(asset.name, 0) + 1
        name = f"{asset.name}_{counts[asset.name] - 1}"
        placed = placer.place(asset, rng, name=name)
        if isinstance(placed, PlacementFailure):
            log.warning("%s", placed)
            scene.failures.append(placed)
            continue
        T, k = placed
        scene.objects.append(SceneObject(name, asset, T, surface=k))
    if objects and not scene.placed:
        reasons = "; ".join(str(f) for f in scene.failures[:3])
        raise PlacementError(f"{support.source}: none of {len(objects)} objects could be placed ({reasons})")
    return scene


#: Support surfaces found, by (the support mesh's content hash, its pose, the options): a few supports' worth.
_SURFACES: dict = {}
_SURFACES_KEPT = 16


def _support_surfaces(support: ObjectAsset, T_ws: np.ndarray, kwargs: dict) -> list[SupportSurface]:
    """:func:`find_support_surfaces` of the support mesh posed by ``T_ws``, kept by the mesh's content hash
    (trimesh's ``hash(mesh)``, which changes with its data), the pose and the options: scenes on one support
    find its surfaces once. The surfaces are read-only records, shared by those scenes."""
    key = (hash(support.mesh), np.asarray(T_ws, dtype=np.float64).tobytes(), tuple(sorted(kwargs.items())))
    found = _SURFACES.get(key)
    if found is None:
        found = tuple(find_support_surfaces(support.mesh.copy().apply_transform(T_ws), **kwargs))
        if len(_SURFACES) >= _SURFACES_KEPT:
            _SURFACES.pop(next(iter(_SURFACES)))
        _SURFACES[key] = found
    return list(found)


def add_scene_grasps(
    scene: Scene,
    *,
    gripper: Gripper | None = None,
    grasps_for: Callable[[ObjectAsset], GraspSet | None] | None = None,
    worker: CullWorker | None = None,
) -> None:
    """Compute every placed object's grasps in the scene (world frame, culled against the scene).

    Args:
        scene: filled in place (``SceneObject.grasps``).
        gripper: defaults to the Panda with its exact (mesh) collision model; recorded in
            ``scene.hand_model``.
        grasps_for: returns an asset's object-frame grasps (default: ``asset.grasps``); None skips it.
        worker: a :class:`labels.cull_worker.CullWorker` started earlier, to cull there (the same answers;
            culled here where it cannot).
    """
    gripper = gripper or panda()
    scene.hand_model = gripper.hand_model
    grasps_for = grasps_for or (lambda a: a.grasps)
    index = {id(o): i for i, o in enumerate(scene.objects)}
    todo = []
    for o in scene.placed:
        g = grasps_for(o.asset)
        if g is not None:
            todo.append((o, g.transformed(o.T_world_object)))
    meshes = [o.asset.work_mesh for o in scene.objects]
    poses = [o.T_world_object for o in scene.objects]
    collider = MeshCollider(meshes, poses) if worker is None else worker.collider(meshes, poses)
    free = collision_free_grasps(gripper, collider, [g.transforms for _, g in todo], [index[id(o)] for o, _ in todo])
    for (o, g), ok in zip(todo, free):
        source = g.label_source()
        success = g.success_of(source)
        label = np.full(len(g), -1, dtype=np.int8) if success is None else success.astype(np.int8)
        o.grasps = SceneGrasps(g.transforms, ok, label, source)
