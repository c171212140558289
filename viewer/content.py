"""What the viewer shows, as plain records built from scenegen and labels records (no labels computed)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

__all__ = [
    "LABELS", "LABEL_COLORS", "OBJECT_COLORS", "SUPPORT_COLOR", "MeshItem", "GraspGroup", "ViewItem", "ViewContent",
    "SceneEntry", "ViewCatalog", "content_from_path", "catalog_from_path",
]

#: Grasp label groups and their marker colours (RGB).
LABELS = ("success", "failure", "collided", "unknown")
LABEL_COLORS = {"success": (30, 200, 40), "failure": (230, 30, 30), "collided": (250, 160, 0), "unknown": (90, 90, 220)}
#: Placed objects' colours, in turn: saturated hues far from every label's (yellow, cyan, purple, magenta, teal,
#: brown), so that an object and the grasp markers on it stand apart, and each object can be told by its hue.
OBJECT_COLORS = [(230, 200, 40), (40, 190, 230), (150, 90, 220), (220, 60, 190), (30, 150, 130), (150, 100, 50)]
#: The support's colour: a light neutral, dimmer than the objects on it.
SUPPORT_COLOR = (200, 196, 188)


@dataclass
class MeshItem:
    """A mesh to draw: name, mesh (own frame), pose ``T_world_object (4, 4)``, colour (RGB), and whether it is the
    support (the camera frames the objects on it, not the support)."""

    name: str
    mesh: trimesh.Trimesh
    T_world_object: np.ndarray
    color: tuple[int, int, int]
    is_support: bool = False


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
    meshes, k = [], 0
    for o in scene.objects:
        if o.is_support:
            meshes.append(MeshItem(o.name, o.asset.mesh, o.T_world_object, SUPPORT_COLOR, is_support=True))
        else:
            meshes.append(MeshItem(o.name, o.asset.mesh, o.T_world_object, OBJECT_COLORS[k % len(OBJECT_COLORS)]))
            k += 1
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

    # shown as far as it can be: a mesh that fails the checks is repaired or its largest body kept, with a warning
    asset = load_asset(path, mesh_root=mesh_root, keep_largest=True, repair=True)
    g = asset.grasps
    source = g.label_source()
    success = g.success_of(source)
    if success is None:
        labels = np.full(len(g), "unknown", dtype=object)
    else:
        labels = np.where(success, "success", "failure").astype(object)
    metrics = dict(g.qualities.get(source, {})) if source else {}
    return ViewContent(
        f"grasps {path.name}", [MeshItem(asset.name, asset.mesh, np.eye(4), OBJECT_COLORS[0])], [GraspGroup(asset.name, g.transforms, labels, metrics)]
    )


class ViewerError(ValueError):
    """A file the viewer cannot show, or a viewer that cannot start (the port is taken)."""


def content_from_path(path: str | os.PathLike[str], *, mesh_root: str | None = None) -> ViewContent:
    """Read a scene ``.h5``, an ACRONYM grasp ``.h5`` or a bare mesh into :class:`ViewContent`.

    Raises:
        ViewerError: the file is missing or not HDF5 (scene and grasp files raise their own readers' errors).
    """
    from labels.h5read import open_h5

    path = Path(path)
    _check_file(path)
    if path.suffix.lower() == ".h5":
        with open_h5(path, ViewerError) as f:
            is_scene = f.attrs.get("format") == "scenegen-scene"
        return _from_scene(path) if is_scene else _from_grasp_file(path, mesh_root)
    from scenegen.assets import load_mesh

    mesh = load_mesh(path, repair=True, keep_largest=True)
    return ViewContent(f"mesh {path.name}", [MeshItem(path.stem, mesh, np.eye(4), OBJECT_COLORS[0])])


#: A dataset's first this many scenes get their seed and labelled share read for the picker (one file each).
DETAILED_SCENES = 2000


@dataclass(frozen=True)
class SceneEntry:
    """One scene a viewer can show, with what its picker says about it.

    Attributes:
        name: the scene's name (a dataset's ``NNNNNN``, else the file's name).
        path: the file shown (a scene ``.h5``, a grasp ``.h5`` or a mesh).
        seed: the scene's seed, if it has one.
        objects: objects placed, if known.
        labelled: fraction of its grasps that carry a label (success or failure), if known.
    """

    name: str
    path: Path
    seed: int | None = None
    objects: int | None = None
    labelled: float | None = None

    @property
    def caption(self) -> str:
        """The picker's line: ``"000003 · seed 123 · 7 objects · 100% labelled"``."""
        parts = [self.name]
        if self.seed is not None:
            parts.append(f"seed {self.seed}")
        if self.objects is not None:
            parts.append(f"{self.objects} objects")
        if self.labelled is not None:
            parts.append(f"{100 * self.labelled:.0f}% labelled")
        return " · ".join(parts)


@dataclass(frozen=True)
class ViewCatalog:
    """What a viewer can show: one entry, or a dataset's scenes (a scene picker).

    Attributes:
        title: the dataset's folder or the file.
        entries: the scenes, in order.
        mesh_root: root that ACRONYM ``object/file`` paths are relative to (grasp files).
        dataset: the entries are a dataset's scenes (their titles name the dataset and the scene).
    """

    title: str
    entries: tuple[SceneEntry, ...]
    mesh_root: str | None = None
    dataset: bool = False

    def load(self, k: int) -> ViewContent:
        """Entry ``k`` read into :class:`ViewContent`."""
        content = content_from_path(self.entries[k].path, mesh_root=self.mesh_root)
        if self.dataset:
            content.title = f"{self.title}, scene {self.entries[k].caption}"
        return content

    def index(self, name: str) -> int:
        """The position of the entry called ``name`` (a dataset scene's ``NNNNNN``; its number also does).

        Raises:
            ViewerError: no such scene.
        """
        for k, e in enumerate(self.entries):
            if e.name == name or (name.isdigit() and e.name.isdigit() and int(e.name) == int(name)):
                return k
        some = ", ".join(e.name for e in self.entries[:5])
        raise ViewerError(f"{self.title}: no scene {name!r} (it has {len(self.entries)}: {some}{', ...' if len(self.entries) > 5 else ''})")


def _labelled_fraction(path: Path) -> float | None:
    """Fraction of a scene file's placed-object grasps that have a label, read from its label arrays only."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            n = labelled = 0
            for g in f["objects"].values():
                if "grasps" in g:
                    label = g["grasps"]["label"][()]
                    n += len(label)
                    labelled += int((label >= 0).sum())
    except (OSError, KeyError):
        return None
    return labelled / n if n else None


def catalog_from_path(path: str | os.PathLike[str], *, mesh_root: str | None = None) -> ViewCatalog:
    """What ``scenegen view PATH`` shows: a dataset folder (its finished scenes, in order), a dataset's scene
    folder (``scenes/NNNNNN``), or one file (see :func:`content_from_path`).

    Raises:
        ViewerError: nothing viewable there (a dataset's own errors, such as a damaged manifest, are raised as
            they are).
    """
    path = Path(path)
    if path.is_dir():
        from scenegen.dataset_files import MANIFEST, Dataset

        if (path / MANIFEST).is_file():
            ds = Dataset(path)
            if not len(ds):
                raise ViewerError(f"{path}: a dataset with no finished scene yet")
            done = ds.manifest.done
            entries = []
            for k, name in enumerate(ds.names):
                f = path / "scenes" / name / "scene.h5"
                if k < DETAILED_SCENES:  # each reads its file: a large dataset's later scenes are listed by name only
                    entries.append(SceneEntry(name, f, _scene_seed(f), done[name].get("objects"), _labelled_fraction(f)))
                else:
                    entries.append(SceneEntry(name, f, None, done[name].get("objects")))
            return ViewCatalog(f"dataset {path.name}", tuple(entries), mesh_root, dataset=True)
        if (path / "scene.h5").is_file():
            f = path / "scene.h5"
            return ViewCatalog(f"dataset {path.parent.parent.name}", (SceneEntry(path.name, f, _scene_seed(f), None, _labelled_fraction(f)),), mesh_root, dataset=True)
        raise ViewerError(f"{path}: a folder that is neither a dataset (no {MANIFEST}) nor a dataset's scene folder (no scene.h5)")
    _check_file(path)
    return ViewCatalog(path.name, (SceneEntry(path.name, path),), mesh_root)


def _check_file(path: Path) -> None:
    from labels.pathcheck import not_a_file

    problem = not_a_file(path, folder_hint="give a dataset folder, a scene .h5, a grasp .h5 or a mesh")
    if problem:
        raise ViewerError(problem)


def _scene_seed(path: Path) -> int | None:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            seed = int(f.attrs.get("seed", -1))
    except OSError:
        return None
    return None if seed < 0 else seed
