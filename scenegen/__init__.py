"""scenegen: objects, support surfaces, placement, scenes and scene files.

What ``import scenegen`` gives is the records and files: :func:`load_scene` reads a scene ``.h5``;
:func:`load_asset` loads an object from any source; :func:`make_scene` places objects; :class:`Dataset` reads
a dataset. The application (:mod:`scenegen.app`: the pipeline, dataset generation, views, the Contact-GraspNet
export, statistics, executors and the ``scenegen`` command) is a package of its own above them; see
``docs/layout.md``. Names load on first use.
"""

import lazy_loader

#: Where each public name lives (loaded on first use, so that ``scenegen --help`` and the light commands do not
#: pay for trimesh, scipy and the rest).
_HOMES = {
    "assets": ("ObjectAsset", "ObjectOptions", "load_mesh"),
    "dataset_files": ("Dataset", "DatasetScene"),
    "demo": ("DEMO_OBJECTS", "demo_asset", "demo_table"),
    "errors": ("DatasetError", "MeshError", "PlacementError", "SceneFileError", "ScenegenError", "SupportError", "UsageError", "ViewFileError"),
    "placement": ("PlacementFailure", "PlacementOptions"),
    "scene": ("Scene", "SceneGrasps", "SceneObject", "add_scene_grasps", "make_scene"),
    "scene_io": ("export_scene_mesh", "load_scene", "save_scene"),
    "sources": ("expand_sources", "load_asset"),
    "support": ("SupportSurface", "find_support_surfaces"),
}
__getattr__, __dir__, __all__ = lazy_loader.attach(__name__, submod_attrs=_HOMES)
