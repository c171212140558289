"""scenegen: objects, support surfaces, placement, scenes and scene files.

What ``import scenegen`` gives is the records and files: :func:`load_scene` reads a scene ``.h5``;
:func:`load_asset` loads an object from any source; :func:`make_scene` places objects; :class:`Dataset` reads
a dataset. The application (:mod:`scenegen.app`: the pipeline, dataset generation, views, the Contact-GraspNet
export, statistics, executors and the ``scenegen`` command) is a package of its own above them; see
``docs/layout.md``. Names load on first use.
"""

from labels.lazy import lazy_names

#: Where each public name lives (loaded on first use, so that ``scenegen --help`` and the light commands do not
#: pay for trimesh, scipy and the rest).
_HOMES = {
    "scenegen.assets": ("ObjectAsset", "ObjectOptions", "load_mesh"),
    "scenegen.dataset_files": ("Dataset", "DatasetScene"),
    "scenegen.demo": ("DEMO_OBJECTS", "demo_asset", "demo_table"),
    "scenegen.errors": ("DatasetError", "MeshError", "PlacementError", "SceneFileError", "ScenegenError", "SupportError", "UsageError", "ViewFileError"),
    "scenegen.placement": ("PlacementFailure", "PlacementOptions"),
    "scenegen.scene": ("Scene", "SceneGrasps", "SceneObject", "add_scene_grasps", "make_scene"),
    "scenegen.scene_io": ("export_scene_mesh", "load_scene", "save_scene"),
    "scenegen.sources": ("expand_sources", "load_asset"),
    "scenegen.support": ("SupportSurface", "find_support_surfaces"),
}
__getattr__, __dir__ = lazy_names(__name__, _HOMES)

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
