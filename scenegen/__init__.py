"""scenegen: objects, support surfaces, placement, scenes and scene files.

The package's lower floor, its records and files, is what ``import scenegen`` gives: :func:`load_scene`
reads a scene ``.h5``; :func:`load_asset` loads an object from any source; :func:`make_scene` places
objects; :class:`Dataset` reads a dataset. The upper floor, the application (``scenegen.pipeline``,
``scenegen.dataset``, ``scenegen.views``, ``scenegen.cgn``, ``scenegen.stats``, ``scenegen.executors``,
``scenegen.cli``), is imported on its own; see ``docs/layout.md``.
"""

from scenegen.assets import ObjectAsset, load_mesh
from scenegen.dataset_files import Dataset, DatasetScene
from scenegen.demo import DEMO_OBJECTS, demo_asset, demo_table
from scenegen.errors import (
    DatasetError,
    MeshError,
    PlacementError,
    SceneFileError,
    ScenegenError,
    SupportError,
    UsageError,
    ViewFileError,
)
from scenegen.placement import PlacementFailure, PlacementOptions
from scenegen.scene import Scene, SceneGrasps, SceneObject, add_scene_grasps, make_scene
from scenegen.scene_io import export_scene_mesh, load_scene, save_scene
from scenegen.sources import ObjectOptions, expand_sources, load_asset
from scenegen.support import SupportSurface, find_support_surfaces

__all__ = [
    "Dataset",
    "DatasetScene",
    "ObjectAsset",
    "ObjectOptions",
    "load_asset",
    "expand_sources",
    "load_mesh",
    "DEMO_OBJECTS",
    "demo_asset",
    "demo_table",
    "ScenegenError",
    "MeshError",
    "SupportError",
    "PlacementError",
    "SceneFileError",
    "ViewFileError",
    "DatasetError",
    "UsageError",
    "PlacementOptions",
    "PlacementFailure",
    "Scene",
    "SceneObject",
    "SceneGrasps",
    "make_scene",
    "add_scene_grasps",
    "load_scene",
    "save_scene",
    "export_scene_mesh",
    "SupportSurface",
    "find_support_surfaces",
]
