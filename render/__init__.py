"""Rendered observations: cameras, offscreen EGL depth and instance masks, point clouds.

Importing this package sets ``PYOPENGL_PLATFORM=egl`` (unless already set) before OpenGL loads; pyrender
and open3d load only when a renderer or a cloud conversion is used. Never imports ``scenegen``.
"""

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from render.camera import OPENCV_TO_OPENGL, Camera, look_at, realsense_d435, sample_cameras  # noqa: E402
from render.pointcloud import backproject, backproject_pixels, segment_points, to_open3d, write_point_cloud  # noqa: E402
from render.renderer import Observation, Renderer, RenderError, RenderItem, decode_ids, encode_ids  # noqa: E402

__all__ = [
    "Camera",
    "realsense_d435",
    "look_at",
    "sample_cameras",
    "OPENCV_TO_OPENGL",
    "backproject",
    "backproject_pixels",
    "segment_points",
    "to_open3d",
    "write_point_cloud",
    "Renderer",
    "RenderItem",
    "Observation",
    "RenderError",
    "encode_ids",
    "decode_ids",
]
