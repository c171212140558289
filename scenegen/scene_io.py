"""Scene files: the versioned scene ``.h5`` (read and write) and whole-scene mesh export (GLB, OBJ).

Scene ``.h5`` layout (see ``docs/formats.md``)::

    attrs: format = "scenegen-scene", format_version = 1, seed (int, -1 if unknown), support = name
    objects/<name>/                attrs: source (str), mesh_file (str), asset_name (str), scale, density,
                                          friction, is_support (bool), surface (int, -1 for none)
        T_world_object             (4, 4) float64
        vertices                   (V, 3) float64   scaled mesh, object frame (m)
        faces                      (F, 3) int64
        grasps/transforms          (N, 4, 4) float64  world frame
        grasps/collision_free      (N,) bool
        grasps/label               (N,) int8         1 success, 0 failure, -1 unknown; attr source
        grasps/success             (N,) bool         label == 1 and collision_free
    surfaces/<k>/polygon           (P, 2) float64   exterior ring, world x-y (m); attrs height, free_height
    failures/<k>                   attrs name, source, attempts, reasons (str)
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np
import trimesh
from shapely.geometry import Polygon

from labels import atomic_output, check_rigid
from labels.h5read import open_h5
from scenegen.assets import DEFAULT_DENSITY, DEFAULT_FRICTION, ObjectAsset
from scenegen.errors import SceneFileError, UsageError
from scenegen.placement import PlacementFailure
from scenegen.scene import Scene, SceneGrasps, SceneObject
from scenegen.support import SupportSurface

__all__ = ["save_scene", "load_scene", "export_scene_mesh", "FORMAT_VERSION"]

FORMAT = "scenegen-scene"
FORMAT_VERSION = 1
_STR = h5py.string_dtype()


def _ds(group: h5py.Group, name: str, data) -> None:
    group.create_dataset(name, data=data, track_times=False)


def save_scene(path: str | os.PathLike[str], scene: Scene) -> Path:
    """Write ``scene`` to a scene ``.h5``, atomically. The same scene gives the same bytes."""
    path = Path(path)
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["seed"] = -1 if scene.seed is None else int(scene.seed)
            f.attrs["support"] = scene.support.name
            if scene.hand_model is not None:
                f.attrs["hand_model"] = scene.hand_model
            objs = f.create_group("objects", track_order=True)
            for o in scene.objects:
                g = objs.create_group(o.name)
                a = o.asset
                g.attrs["source"] = a.source
                g.attrs["mesh_file"] = a.mesh_file or ""
                g.attrs["asset_name"] = a.name
                g.attrs["scale"] = float(a.scale)
                g.attrs["density"] = float(a.density)
                g.attrs["friction"] = float(a.friction)
                g.attrs["is_support"] = bool(o.is_support)
                g.attrs["surface"] = -1 if o.surface is None else int(o.surface)
                _ds(g, "T_world_object", np.asarray(o.T_world_object, dtype=np.float64))
                _ds(g, "vertices", np.asarray(a.mesh.vertices, dtype=np.float64))
                _ds(g, "faces", np.asarray(a.mesh.faces, dtype=np.int64))
                if o.grasps is not None:
                    gg = g.create_group("grasps")
                    gg.attrs["source"] = o.grasps.source or ""
                    _ds(gg, "transforms", o.grasps.transforms)
                    _ds(gg, "collision_free", o.grasps.collision_free.astype(bool))
                    _ds(gg, "label", o.grasps.label.astype(np.int8))
                    _ds(gg, "success", o.grasps.success)
            surf = f.create_group("surfaces", track_order=True)
            for k, s in enumerate(scene.surfaces):
                g = surf.create_group(str(k))
                _ds(g, "polygon", np.asarray(s.polygon.exterior.coords, dtype=np.float64))
                g.attrs["height"] = s.height
                g.attrs["facet_area"] = s.facet_area
                g.attrs["free_height"] = s.free_height
            fail = f.create_group("failures", track_order=True)
            for k, fl in enumerate(scene.failures):
                g = fail.create_group(str(k))
                g.attrs["name"] = fl.name
                g.attrs["source"] = fl.source
                g.attrs["attempts"] = fl.attempts
                g.attrs["reasons"] = json.dumps(fl.reasons, sort_keys=True)
    return path


def _read(group: h5py.Group, name: str, path: Path, shape: tuple | None = None) -> np.ndarray:
    full = f"{group.name}/{name}".lstrip("/")
    if name not in group:
        raise SceneFileError(f"{path}: missing dataset {full!r}")
    v = group[name][()]
    if shape is not None and (v.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, v.shape))):
        raise SceneFileError(f"{path}: dataset {full!r} has shape {v.shape}, expected {shape}")
    return v


def _attr(group: h5py.Group, name: str, path: Path):
    """An attribute of ``group``, or a SceneFileError naming the file, group and attribute."""
    if name not in group.attrs:
        raise SceneFileError(f"{path}: group {group.name!r} has no attribute {name!r}")
    return group.attrs[name]


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read a scene ``.h5`` written by :func:`save_scene`.

    Returns the scene: objects with their meshes (embedded in the file), poses, support flag, surfaces,
    failures and, where present, per-object world-frame grasps with ``collision_free``, label and success.

    Raises:
        SceneFileError: missing, not HDF5, not a scene file, a newer version, missing datasets, wrong
            shapes, non-rigid poses.
    """
    path = Path(path)
    with open_h5(path, SceneFileError) as f:
        if f.attrs.get("format") != FORMAT:
            raise SceneFileError(f"{path}: not a scenegen scene file (no format attribute {FORMAT!r})")
        version = int(f.attrs.get("format_version", 0))
        if version > FORMAT_VERSION:
            raise SceneFileError(f"{path}: scene format version {version} is newer than this reader ({FORMAT_VERSION})")
        if "objects" not in f:
            raise SceneFileError(f"{path}: missing group 'objects'")
        objects = []
        for name, g in f["objects"].items():
            T = _read(g, "T_world_object", path, (4, 4))
            try:
                check_rigid(T, what=f"{path}: objects/{name}/T_world_object")
            except ValueError as e:
                raise SceneFileError(str(e)) from None
            V = _read(g, "vertices", path, (None, 3))
            F = _read(g, "faces", path, (None, 3))
            if not np.isfinite(V).all():
                raise SceneFileError(f"{path}: dataset 'objects/{name}/vertices' holds NaN or inf")
            mesh = trimesh.Trimesh(V, F, process=False)
            a = g.attrs
            asset = ObjectAsset(
                name=str(a.get("asset_name", name)),
                mesh=mesh,
                source=str(a.get("source", "")),
                scale=float(a.get("scale", 1.0)),
                density=float(a.get("density", DEFAULT_DENSITY)),
                friction=float(a.get("friction", DEFAULT_FRICTION)),
                mesh_file=str(a.get("mesh_file", "")) or None,
            )
            grasps = None
            if "grasps" in g:
                gg = g["grasps"]
                Tg = _read(gg, "transforms", path, (None, 4, 4))
                n = len(Tg)
                grasps = SceneGrasps(
                    Tg,
                    _read(gg, "collision_free", path, (n,)).astype(bool),
                    _read(gg, "label", path, (n,)).astype(np.int8),
                    str(gg.attrs.get("source", "")) or None,
                )
            surface = int(a.get("surface", -1))
            objects.append(
                SceneObject(name, asset, T, bool(a.get("is_support", False)), None if surface < 0 else surface, grasps)
            )
        if sum(o.is_support for o in objects) != 1:
            raise SceneFileError(f"{path}: expected exactly one support object")
        surfaces = []
        for k in sorted(f.get("surfaces", {}), key=int):
            g = f["surfaces"][k]
            surfaces.append(
                SupportSurface(
                    Polygon(_read(g, "polygon", path, (None, 2))),
                    float(_attr(g, "height", path)),
                    float(_attr(g, "facet_area", path)),
                    float(_attr(g, "free_height", path)),
                )
            )
        failures = []
        for k in sorted(f.get("failures", {}), key=int):
            g = f["failures"][k]
            failures.append(
                PlacementFailure(
                    str(_attr(g, "name", path)),
                    str(_attr(g, "source", path)),
                    int(_attr(g, "attempts", path)),
                    json.loads(_attr(g, "reasons", path)),
                )
            )
        seed = int(f.attrs.get("seed", -1))
        hand_model = f.attrs.get("hand_model")
    return Scene(objects, surfaces, None if seed < 0 else seed, failures, None if hand_model is None else str(hand_model))


def export_scene_mesh(path: str | os.PathLike[str], scene: Scene) -> Path:
    """Export the whole scene as one GLB or OBJ file, one named node (object) per scene object, atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".glb", ".obj"):
        raise UsageError(f"{path}: export format must be .glb or .obj, got {suffix!r}")
    with atomic_output(path) as tmp:
        data = scene.to_trimesh().export(file_type=suffix[1:], **({"include_texture": False} if suffix == ".obj" else {}))
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))
    return path
