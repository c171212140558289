"""A dataset folder's format: its manifest, and the consumer API that reads its finished scenes.

Layout of a dataset folder ``DIR`` (see ``docs/formats.md``)::

    DIR/manifest.json             format version, spec, objects, finished scenes (with their file checksums), failed scenes
    DIR/objects/<key>.h5          each object's sampled grasps (ACRONYM layout), made once before the scenes
    DIR/scenes/NNNNNN/scene.h5    the scene file (scenegen/scene_io.py)
    DIR/scenes/NNNNNN/view_MMM*   its rendered views (scenegen/view_files.py)
    DIR/.tmp/                     scenes being written; each is renamed into scenes/ when complete

Generation is :mod:`scenegen.dataset`.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from labels import atomic_output
from scenegen.errors import DatasetError
from scenegen.scene_io import load_scene
from scenegen.view_files import read_view

__all__ = ["Dataset", "DatasetScene", "MANIFEST", "FORMAT_VERSION"]

MANIFEST = "manifest.json"
#: 2: the support and the object count of a scene draw from streams of their own (``scenegen.seeds``);
#: version 1 drew them from the placement stream, so its datasets differ from version 2's for one seed.
FORMAT_VERSION = 2


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read_manifest(out: Path) -> dict | None:
    path = out / MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: unreadable manifest (not UTF-8 text: a damaged or foreign file)") from None
    except (OSError, json.JSONDecodeError) as e:
        raise DatasetError(f"{path}: unreadable manifest ({e})") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("done"), dict):
        raise DatasetError(f"{path}: not a scenegen dataset manifest (no 'done' table)")
    version = manifest.get("format_version", 0)
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise DatasetError(f"{path}: dataset format version {version} is newer than this reader ({FORMAT_VERSION})")
    return manifest


def _write_manifest(out: Path, manifest: dict) -> None:
    with atomic_output(out / MANIFEST) as tmp:
        tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True))


def _verified(out: Path, name: str, entry: dict) -> bool:
    f = out / "scenes" / name / "scene.h5"
    return f.is_file() and _sha256(f) == entry.get("sha256")


class DatasetScene:
    """One scene of a dataset, loaded lazily.

    Attributes:
        path: its folder.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._scene = None

    @property
    def scene(self):
        """The :class:`scenegen.Scene` (objects, poses, meshes, per-object world-frame grasps with labels)."""
        if self._scene is None:
            self._scene = load_scene(self.path / "scene.h5")
        return self._scene

    @property
    def view_paths(self) -> list[Path]:
        return sorted(self.path.glob("view_*.npz"))

    def __len__(self) -> int:
        """Number of views."""
        return len(self.view_paths)

    def view(self, i: int) -> dict[str, np.ndarray]:
        """View i: ``depth (H,W)``, ``mask (H,W)``, ``K (3,3)``, ``T_world_camera (4,4)``,
        ``points_world (N,3)``, ``point_ids (N,)`` (see docs/formats.md)."""
        return read_view(self.view_paths[i])

    def grasps(self) -> dict[str, dict[str, np.ndarray]]:
        """Per placed object: ``transforms (N,4,4)`` world frame, ``success (N,)``, ``collision_free (N,)``."""
        out = {}
        for o in self.scene.placed:
            if o.grasps is not None:
                out[o.name] = {"transforms": o.grasps.transforms, "success": o.grasps.success, "collision_free": o.grasps.collision_free}
        return out


class Dataset:
    """A generated dataset: ``len``, indexing and iteration over its finished scenes (lazy).

    Example::

        ds = scenegen.Dataset("out/dataset")
        s = ds[0]
        view = s.view(0)
        cloud = view["points_world"]                      # (N, 3) float32, world frame
        ids = scenegen.views.instance_ids(s.scene)
        for name, g in s.grasps().items():
            visible = ids[name] in set(view["point_ids"])  # the object is seen in this view
            good = g["transforms"][g["success"]]           # (K, 4, 4) grasps that hold and are free
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        manifest = _read_manifest(self.path)
        if manifest is None:
            raise DatasetError(f"{self.path}: not a dataset (no {MANIFEST})")
        self.manifest = manifest
        self.names = sorted(manifest["done"])

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, i: int) -> DatasetScene:
        return DatasetScene(self.path / "scenes" / self.names[i])

    def __iter__(self) -> Iterator[DatasetScene]:
        for i in range(len(self)):
            yield self[i]
