"""The viser web viewer of scenes, grasps (by label), point clouds and cameras; datasets with a scene picker.

Reads scenegen and labels records; computes no labels. viser loads only when a viewer starts.
"""

from viewer.content import (
    LABEL_COLORS,
    LABELS,
    OBJECT_COLORS,
    GraspGroup,
    MeshItem,
    SceneEntry,
    ViewCatalog,
    ViewContent,
    ViewerError,
    ViewItem,
    catalog_from_path,
    content_from_path,
)

__all__ = [
    "LABELS",
    "LABEL_COLORS",
    "OBJECT_COLORS",
    "MeshItem",
    "GraspGroup",
    "ViewItem",
    "ViewContent",
    "SceneEntry",
    "ViewCatalog",
    "ViewerError",
    "content_from_path",
    "catalog_from_path",
    "Viewer",
    "ViewerOptions",
    "export_html",
    "export_pages",
]


def __getattr__(name):
    if name in ("Viewer", "ViewerOptions", "export_html", "export_pages"):
        from viewer import app

        return getattr(app, name)
    raise AttributeError(name)
