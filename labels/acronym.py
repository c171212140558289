"""ACRONYM grasp files (.h5): the one module that reads and writes them.

Layout (as in the public ACRONYM dataset; see ``docs/formats.md``)::

    grasps/transforms                      (N, 4, 4) float64   T_object_gripper
    grasps/qualities/<source>/<metric>     (N,)                 e.g. flex/object_in_gripper (int64)
    gripper/type                           str                  "panda"
    gripper/configuration                  (1,) float64         finger opening per finger (m)
    object/file                            str                  mesh path, relative to a mesh root
    object/scale                           float64              factor applied to the mesh file
    object/mass, density, friction, volume float64
    object/com                             (3,) float64         in the scaled mesh frame
    object/inertia                         (3, 3) float64       about the COM

Files written here carry a root attribute ``scenegen_format_version``; files without it are read as the
original ACRONYM layout.
"""

from __future__ import annotations

import logging
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from labels.atomic import atomic_output
from labels.grasps import GraspSet, check_rigid
from labels.h5read import open_h5

__all__ = ["GraspFileError", "ObjectInfo", "GraspFile", "read_grasp_file", "write_grasp_file", "update_qualities", "load_grasps"]

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
_STR = h5py.string_dtype()


class GraspFileError(ValueError):
    """A grasp file that cannot be read or is not of the ACRONYM layout."""


@dataclass
class ObjectInfo:
    """The ``object/`` group: what the grasps refer to.

    Attributes:
        file: mesh path relative to a mesh root (ACRONYM: ``meshes/<Category>/<id>.obj``).
        scale: uniform scale applied to the mesh file (file units -> m).
        mass: kg. density: kg/m^3. friction: Coulomb coefficient. volume: m^3.
        com: ``(3,)`` centre of mass in the scaled mesh frame (m).
        inertia: ``(3, 3)`` inertia tensor about the COM (kg m^2).
        keep_largest, repair: how the mesh file was turned into the object (its largest body kept; made
            watertight), so that every later reader rebuilds the same object. Stored as attributes
            ``scenegen_keep_largest`` and ``scenegen_repair`` of the ``object`` group (absent: False).
    """

    file: str
    scale: float
    mass: float
    density: float
    friction: float
    volume: float
    com: np.ndarray
    inertia: np.ndarray
    keep_largest: bool = False
    repair: bool = False

    def mesh_path(self, mesh_root: str | os.PathLike[str]) -> Path:
        """Resolve ``file`` under ``mesh_root``; refuse a path that escapes it.

        Raises:
            GraspFileError: the resolved path is outside ``mesh_root``.
        """
        root = Path(mesh_root).resolve()
        p = (root / self.file).resolve()
        if not p.is_relative_to(root):
            raise GraspFileError(f"object/file {self.file!r} points outside the mesh root {root}")
        return p


@dataclass
class GraspFile:
    """Everything in one ACRONYM grasp file.

    Attributes:
        grasps: the grasps in the object frame with their qualities.
        object: the object metadata.
        gripper_type: e.g. ``"panda"``.
        gripper_configuration: ``(K,)`` float64 gripper configuration (Panda: finger opening, m).
        path: the file read, if any.
    """

    grasps: GraspSet
    object: ObjectInfo
    gripper_type: str = "panda"
    gripper_configuration: np.ndarray = field(default_factory=lambda: np.array([0.04]))
    path: Path | None = None


def _dataset(f: h5py.File, name: str, path: Path, *, shape: tuple | None = None) -> np.ndarray:
    if name not in f:
        raise GraspFileError(f"{path}: missing dataset {name!r}")
    d = f[name]
    if not isinstance(d, h5py.Dataset):
        raise GraspFileError(f"{path}: {name!r} is a group, expected a dataset")
    value = d[()]
    if shape is not None and np.shape(value) != shape:
        raise GraspFileError(f"{path}: dataset {name!r} has shape {np.shape(value)}, expected {shape}")
    return value


def _text(value) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return _text(value.reshape(-1)[0])
    return str(value)


def _number(f: h5py.File, name: str, path: Path) -> float:
    v = np.asarray(_dataset(f, name, path), dtype=np.float64)
    if v.size != 1 or not np.isfinite(v).all():
        raise GraspFileError(f"{path}: dataset {name!r} must be one finite number, got {v!r}")
    return float(v.reshape(-1)[0])


def _read_qualities(f: h5py.File, n: int, path: Path) -> dict[str, dict[str, np.ndarray]]:
    """``grasps/qualities/<source>/<metric>``: every ``(N,)`` numeric array, by source and metric.

    Copies of ACRONYM in the wild add their own datasets; whatever is not an ``(N,)`` numeric array (another
    shape, a nested group, strings) is left out here, logged, and kept untouched in the file by
    :func:`update_qualities`. Only a label of the wrong shape is an error: ``object_in_gripper`` must be ``(N,)``.
    NaN (a grasp not yet labelled) and inf (a run that went non-finite) are allowed in quality arrays.
    """
    qualities: dict[str, dict[str, np.ndarray]] = {}
    group = f.get("grasps/qualities")
    if not isinstance(group, h5py.Group):
        return qualities
    for source, sub in group.items():
        if not isinstance(sub, h5py.Group):
            log.debug("%s: grasps/qualities/%s is not a group of metrics; left as it is", path, source)
            continue
        for metric, d in sub.items():
            name = f"grasps/qualities/{source}/{metric}"
            usable = isinstance(d, h5py.Dataset) and d.shape == (n,) and d.dtype.kind in "biuf"
            if metric == "object_in_gripper" and not usable:
                shape = d.shape if isinstance(d, h5py.Dataset) else "a group"
                raise GraspFileError(f"{path}: dataset {name!r} has shape {shape}, expected ({n},) numbers (one label per grasp)")
            if not usable:
                log.debug("%s: %s is not one number per grasp; kept in the file, not read", path, name)
                continue
            qualities.setdefault(source, {})[metric] = d[()]
    return qualities


def read_grasp_file(path: str | os.PathLike[str]) -> GraspFile:
    """Read an ACRONYM grasp file.

    Args:
        path: the ``.h5`` file.

    Raises:
        GraspFileError: missing file, not HDF5 (corrupt or truncated), missing datasets, wrong shapes,
            NaN, non-rigid transforms, or a newer format version. The message names file and dataset.
    """
    path = Path(path)
    with open_h5(path, GraspFileError) as f:
        version = int(f.attrs.get("scenegen_format_version", 0))
        if version > FORMAT_VERSION:
            raise GraspFileError(f"{path}: format version {version} is newer than this reader ({FORMAT_VERSION})")
        T = _dataset(f, "grasps/transforms", path)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise GraspFileError(f"{path}: dataset 'grasps/transforms' has shape {T.shape}, expected (N, 4, 4)")
        try:
            check_rigid(T, what=f"{path}: grasps/transforms")
        except ValueError as e:
            raise GraspFileError(str(e)) from None
        n = len(T)
        qualities = _read_qualities(f, n, path)
        obj = ObjectInfo(
            file=_text(_dataset(f, "object/file", path)),
            scale=_number(f, "object/scale", path),
            mass=_number(f, "object/mass", path),
            density=_number(f, "object/density", path),
            friction=_number(f, "object/friction", path),
            volume=_number(f, "object/volume", path),
            com=np.asarray(_dataset(f, "object/com", path, shape=(3,)), dtype=np.float64),
            inertia=np.asarray(_dataset(f, "object/inertia", path, shape=(3, 3)), dtype=np.float64),
            keep_largest=bool(f["object"].attrs.get("scenegen_keep_largest", False)),
            repair=bool(f["object"].attrs.get("scenegen_repair", False)),
        )
        for name, v in (("object/com", obj.com), ("object/inertia", obj.inertia)):
            if not np.isfinite(v).all():
                raise GraspFileError(f"{path}: dataset {name!r} holds NaN or inf")
        gtype = _text(_dataset(f, "gripper/type", path)) if "gripper/type" in f else "panda"
        gconf = np.asarray(f["gripper/configuration"][()], dtype=np.float64).reshape(-1) if "gripper/configuration" in f else np.array([0.04])
    return GraspFile(GraspSet(T, qualities), obj, gtype, gconf, path)


def write_grasp_file(path: str | os.PathLike[str], data: GraspFile) -> Path:
    """Write ``data`` in the ACRONYM layout, atomically (temporary file, then rename).

    Quality arrays keep their dtype (ACRONYM's ``object_in_gripper`` is int64, motions float64).
    Returns the path written.
    """
    path = Path(path)
    check_rigid(data.grasps.transforms, what=f"{path}: grasps/transforms")
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w", track_order=False) as f:
            f.attrs["scenegen_format_version"] = FORMAT_VERSION
            f.create_dataset("grasps/transforms", data=np.asarray(data.grasps.transforms, dtype=np.float64))
            for source in sorted(data.grasps.qualities):
                for metric in sorted(data.grasps.qualities[source]):
                    f.create_dataset(f"grasps/qualities/{source}/{metric}", data=np.asarray(data.grasps.qualities[source][metric]))
            f.create_dataset("gripper/type", data=data.gripper_type, dtype=_STR)
            f.create_dataset("gripper/configuration", data=np.asarray(data.gripper_configuration, dtype=np.float64))
            o = data.object
            f.create_dataset("object/file", data=o.file, dtype=_STR)
            for name in ("scale", "mass", "density", "friction", "volume"):
                f.create_dataset(f"object/{name}", data=np.float64(getattr(o, name)))
            f.create_dataset("object/com", data=np.asarray(o.com, dtype=np.float64))
            f.create_dataset("object/inertia", data=np.asarray(o.inertia, dtype=np.float64))
            if o.keep_largest or o.repair:  # how the object was made from its mesh file
                f["object"].attrs["scenegen_keep_largest"] = bool(o.keep_largest)
                f["object"].attrs["scenegen_repair"] = bool(o.repair)
    return path


def update_qualities(path: str | os.PathLike[str], source: str, metrics: dict[str, np.ndarray]) -> Path:
    """Replace the quality arrays of one ``source`` in an existing grasp file, atomically, keeping every other
    dataset and attribute of the file as it is (a third-party file's own datasets included).

    The file is copied to a temporary file beside it, the group ``grasps/qualities/<source>`` is rewritten
    there, and the copy is renamed over the original.

    Args:
        path: an ACRONYM grasp file.
        source: the label source to replace, e.g. ``"warp"``; other sources (``"flex"``) stay as they are.
        metrics: ``(N,)`` arrays by metric name, ``N`` the file's grasp count.

    Raises:
        GraspFileError: unreadable file, or arrays whose length is not the file's grasp count.
    """
    path = Path(path)
    with open_h5(path, GraspFileError) as f:
        if "grasps/transforms" not in f:
            raise GraspFileError(f"{path}: missing dataset 'grasps/transforms'")
        n = len(f["grasps/transforms"])
    for metric, v in metrics.items():
        if np.shape(v) != (n,):
            raise GraspFileError(f"{path}: quality {source}/{metric} has shape {np.shape(v)}, expected ({n},)")
    with atomic_output(path) as tmp:
        shutil.copyfile(path, tmp)  # atomic_output gives the copy the original's permissions
        with h5py.File(tmp, "r+") as f:
            name = f"grasps/qualities/{source}"
            if name in f:
                del f[name]
            for metric in sorted(metrics):
                f.create_dataset(f"{name}/{metric}", data=np.asarray(metrics[metric]))
    return path


def load_grasps(path: str | os.PathLike[str]) -> GraspFile:
    """Load a grasp file for use: ``labels.load_grasps("Mug_....h5").grasps.success_of()``.

    Same as :func:`read_grasp_file`; the short name is the consumer API.
    """
    return read_grasp_file(path)
