"""The error types raised at scenegen's public boundaries."""

from __future__ import annotations

__all__ = [
    "ScenegenError",
    "UsageError",
    "MeshError",
    "SupportError",
    "PlacementError",
    "SceneFileError",
    "ViewFileError",
    "DatasetError",
]


class ScenegenError(ValueError):
    """Base class: bad input or a request that cannot be met. The message names the file and problem."""


class UsageError(ScenegenError):
    """Options or arguments that cannot work together or are out of range."""


class MeshError(ScenegenError):
    """A mesh file that is missing, unreadable, empty, non-finite, not one body or not watertight."""


class SupportError(ScenegenError):
    """A support mesh without a usable horizontal surface."""


class PlacementError(ScenegenError):
    """No object could be placed."""


class SceneFileError(ScenegenError):
    """A scene file that cannot be read."""


class ViewFileError(ScenegenError):
    """A view file (depth, mask, camera, points) that cannot be read."""


class DatasetError(ScenegenError):
    """A dataset folder or manifest that cannot be read, or a run that cannot go on in it."""
