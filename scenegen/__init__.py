"""scenegen: objects, support surfaces, placement, scenes and scene files.

The consumer API: :func:`load_scene` reads a scene ``.h5``; :func:`load_asset` loads an object;
:func:`make_scene` places objects. Heavy backends (rendering, simulation, the viewer) live in their
own packages and are not imported here.
"""

from scenegen.assets import ObjectAsset, load_asset, load_mesh
from scenegen.dataset import Dataset, DatasetScene
from scenegen.demo import DEMO_OBJECTS, demo_asset, demo_table
from scenegen.errors import MeshError, PlacementError, SceneFileError, ScenegenError, SupportError
from scenegen.placement import PlacementFailure, PlacementOptions
from scenegen.scene import Scene, SceneGrasps, SceneObject, add_scene_grasps, make_scene
from scenegen.scene_io import export_scene_mesh, load_scene, save_scene
from scenegen.support import SupportSurface, find_support_surfaces

__all__ = [
    "Dataset",
    "DatasetScene",
    "ObjectAsset",
    "load_asset",
    "load_mesh",
    "DEMO_OBJECTS",
    "demo_asset",
    "demo_table",
    "ScenegenError",
    "MeshError",
    "SupportError",
    "PlacementError",
    "SceneFileError",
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
