"""The viser web viewer of scenes, grasps (by label), point clouds and cameras.

Reads scenegen and labels records; computes no labels. viser loads only when a viewer starts.
"""

from viewer.content import LABEL_COLORS, LABELS, GraspGroup, MeshItem, ViewContent, ViewerError, ViewItem, content_from_path

__all__ = [
    "LABELS",
    "LABEL_COLORS",
    "MeshItem",
    "GraspGroup",
    "ViewItem",
    "ViewContent",
    "ViewerError",
    "content_from_path",
    "Viewer",
    "ViewerOptions",
    "export_html",
]


def __getattr__(name):
    if name in ("Viewer", "ViewerOptions", "export_html"):
        from viewer import app

        return getattr(app, name)
    raise AttributeError(name)
