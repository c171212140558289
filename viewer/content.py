"""What the viewer shows, as plain records built from scenegen and labels records (no labels computed)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

__all__ = ["LABELS", "LABEL_COLORS", "MeshItem", "GraspGroup", "ViewItem", "ViewContent", "content_from_path"]

#: Grasp label groups and their marker colours (RGB).
LABELS = ("success", "failure", "collided", "unknown")
LABEL_COLORS = {"success": (30, 200, 40), "failure": (230, 30, 30), "collided": (250, 160, 0), "unknown": (90, 90, 220)}
_OBJECT_COLORS = [(150, 150, 160), (120, 150, 190), (180, 140, 110), (150, 120, 170), (110, 170, 170), (190, 170, 120)]


@dataclass
class MeshItem:
    """A mesh to draw: name, mesh (own frame), pose ``T_world_object (4, 4)``, colour (RGB)."""

    name: str
    mesh: trimesh.Trimesh
    T_world_object: np.ndarray
    color: tuple[int, int, int]


@dataclass
class GraspGroup:
    """One object's grasps.

    Attributes:
        object_name: the object they belong to.
        transforms: ``(N, 4, 4)`` world-frame gripper poses.
        labels: ``(N,)`` str, one of :data:`LABELS`.
        metrics: name -> ``(N,)`` values shown when a grasp is clicked.
    """

    object_name: str
    transforms: np.ndarray
    labels: np.ndarray
    metrics: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class ViewItem:
    """A rendered view: camera pose ``(4, 4)`` (OpenCV), intrinsics ``K (3, 3)``, size, depth image, cloud."""

    name: str
    T_world_camera: np.ndarray
    K: np.ndarray
    width: int
    height: int
    depth: np.ndarray
    points_world: np.ndarray


@dataclass
class ViewContent:
    """Everything one viewer session shows."""

    title: str
    meshes: list[MeshItem]
    grasps: list[GraspGroup] = field(default_factory=list)
    views: list[ViewItem] = field(default_factory=list)


def _from_scene(path: Path) -> ViewContent:
    from scenegen.scene_io import load_scene

    scene = load_scene(path)
    meshes = [
        MeshItem(o.name, o.asset.mesh, o.T_world_object, _OBJECT_COLORS[k % len(_OBJECT_COLORS)])
        for k, o in enumerate(scene.objects)
    ]
    groups = []
    for o in scene.placed:
        g = o.grasps
        if g is None:
            continue
        labels = np.where(g.label == 1, "success", np.where(g.label == 0, "failure", "unknown")).astype(object)
        labels[~g.collision_free] = "collided"
        groups.append(GraspGroup(o.name, g.transforms, labels, {"label": g.label, "collision_free": g.collision_free}))
    views = []
    beside = path.with_suffix("")
    beside = beside.parent / (beside.name + "_views")  # scenegen make-scene --views
    files = sorted(beside.glob("view_*.npz")) if beside.is_dir() else sorted(path.parent.glob("view_*.npz"))  # datasets
    if files:
        from scenegen.view_files import read_view

        for f in files:
            v = read_view(f)
            h, w = v["depth"].shape
            views.append(ViewItem(f.stem, v["T_world_camera"], v["K"], w, h, v["depth"], v["points_world"]))
    return ViewContent(f"scene {path.name}", meshes, groups, views)


def _from_grasp_file(path: Path, mesh_root: str | os.PathLike[str] | None) -> ViewContent:
    from scenegen.sources import load_asset

    asset = load_asset(path, mesh_root=mesh_root)
    g = asset.grasps
    source = g.label_source()
    success = g.success(source)
    if success is None:
        labels = np.full(len(g), "unknown", dtype=object)
    else:
        labels = np.where(success, "success", "failure").astype(object)
    metrics = dict(g.qualities.get(source, {})) if source else {}
    return ViewContent(
        f"grasps {path.name}", [MeshItem(asset.name, asset.mesh, np.eye(4), _OBJECT_COLORS[1])], [GraspGroup(asset.name, g.transforms, labels, metrics)]
    )


class ViewerError(ValueError):
    """A file the viewer cannot show, or a viewer that cannot start (the port is taken)."""


def content_from_path(path: str | os.PathLike[str], *, mesh_root: str | None = None) -> ViewContent:
    """Read a scene ``.h5``, an ACRONYM grasp ``.h5`` or a bare mesh into :class:`ViewContent`.

    Raises:
        ViewerError: the file is missing or not HDF5 (scene and grasp files raise their own readers' errors).
    """
    from labels.h5read import open_h5

    from labels.pathcheck import not_a_file

    path = Path(path)
    problem = not_a_file(path, folder_hint="give a scene .h5 (a dataset's scenes are scenes/*.h5), a grasp .h5 or a mesh")
    if problem:
        raise ViewerError(problem)
    if path.suffix.lower() == ".h5":
        with open_h5(path, ViewerError) as f:
            is_scene = f.attrs.get("format") == "scenegen-scene"
        return _from_scene(path) if is_scene else _from_grasp_file(path, mesh_root)
    from scenegen.assets import load_mesh

    mesh = load_mesh(path, repair=True)
    return ViewContent(f"mesh {path.name}", [MeshItem(path.stem, mesh, np.eye(4), _OBJECT_COLORS[1])])
