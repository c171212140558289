"""Pinhole cameras and camera sampling.

Axis convention (OpenCV, used in every file): camera x right, y down, z forward (the viewing direction);
pixel (u, v) = (column, row) has its centre at integer coordinates, so ``u = fx * x / z + cx``.
OpenGL's camera looks along -z with y up; :meth:`Camera.T_world_camera_gl` gives that pose.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Camera", "realsense_d435", "look_at", "sample_cameras", "OPENCV_TO_OPENGL"]

#: Right-multiply an OpenCV camera pose by this to get the OpenGL camera pose (flip y and z).
OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


def _check_rigid(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{what}: expected a finite (4, 4) pose, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(R) - 1) > 1e-6 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError(f"{what}: the pose is not a rigid transform")
    return T


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes:
        fx, fy: focal lengths (pixels). cx, cy: principal point (pixels, OpenCV: centre of pixel 0 at 0).
        width, height: image size (pixels).
        z_near, z_far: clipping range (m).
        T_world_camera: ``(4, 4)`` camera pose, OpenCV axes (x right, y down, z forward).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    z_near: float = 0.05
    z_far: float = 10.0
    T_world_camera: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "z_near", "z_far"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"camera {name} must be a positive number, got {v}")
        if int(self.width) < 1 or int(self.height) < 1 or self.width != int(self.width) or self.height != int(self.height):
            raise ValueError(f"camera size must be positive whole pixels, got {self.width} x {self.height}")
        if self.z_far <= self.z_near:
            raise ValueError(f"camera z_far ({self.z_far}) must exceed z_near ({self.z_near})")
        object.__setattr__(self, "T_world_camera", _check_rigid(self.T_world_camera, "camera T_world_camera"))

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` OpenCV intrinsic matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def T_world_camera_gl(self) -> np.ndarray:
        """``(4, 4)`` the same pose with OpenGL camera axes (x right, y up, looking along -z)."""
        return self.T_world_camera @ OPENCV_TO_OPENGL

    def with_pose(self, T_world_camera: np.ndarray) -> Camera:
        """The same intrinsics at another pose."""
        return Camera(self.fx, self.fy, self.cx, self.cy, self.width, self.height, self.z_near, self.z_far, T_world_camera)

    def pixel_rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Rays through every pixel centre, world frame.

        Returns:
            origins ``(H*W, 3)`` and unit directions ``(H*W, 3)``, row-major (row v, column u).
        """
        u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        d = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        R, t = self.T_world_camera[:3, :3], self.T_world_camera[:3, 3]
        return np.tile(t, (len(d), 1)), d @ R.T


def realsense_d435(T_world_camera: np.ndarray | None = None, *, width: int = 640, height: int = 480) -> Camera:
    """A RealSense D435-like depth camera: 640 x 480, about 87 x 58 degrees field of view."""
    sx, sy = width / 640, height / 480
    return Camera(
        fx=385.0 * sx, fy=385.0 * sy, cx=(width - 1) / 2, cy=(height - 1) / 2, width=width, height=height,
        z_near=0.05, z_far=10.0, T_world_camera=np.eye(4) if T_world_camera is None else T_world_camera,
    )


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """``(4, 4)`` OpenCV camera pose at ``eye`` looking at ``target`` with image-up towards ``up``."""
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    f = target - eye
    n = np.linalg.norm(f)
    if n == 0:
        raise ValueError("look_at: eye and target coincide")
    f /= n
    r = np.cross(f, up)
    if np.linalg.norm(r) < 1e-9:
        r = np.cross(f, [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, d, f, eye
    return T


def sample_cameras(
    camera: Camera,
    target: np.ndarray,
    count: int,
    *,
    rng: np.random.Generator,
    distance: tuple[float, float] = (0.7, 1.3),
    elevation: tuple[float, float] = (np.deg2rad(30), np.deg2rad(75)),
    azimuth: tuple[float, float] = (0.0, 2 * np.pi),
    target_jitter: float = 0.0,
    is_free: Callable[[np.ndarray], np.ndarray] | None = None,
    max_tries: int = 100,
) -> list[Camera]:
    """Cameras on a spherical band around ``target``, looking at it.

    Args:
        camera: intrinsics to use (its pose is ignored).
        target: ``(3,)`` world point looked at (e.g. the support surface centre).
        count: how many cameras.
        rng: the only source of randomness.
        distance, elevation, azimuth: ranges (m, rad above the horizontal, rad), sampled uniformly.
        target_jitter: std (m) of a Gaussian offset of the look-at point.
        is_free: ``(P, 3) -> (P,) bool``, False where a camera centre would lie inside geometry.
        max_tries: candidates per camera before giving up.

    Raises:
        ValueError: bad ranges, or no free viewpoint found.
    """
    for name, (lo, hi) in (("distance", distance), ("elevation", elevation), ("azimuth", azimuth)):
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ValueError(f"camera {name} range must be finite with min <= max, got {(lo, hi)}")
    if distance[0] <= 0:
        raise ValueError(f"camera distance must be > 0, got {distance}")
    target = np.asarray(target, dtype=np.float64)
    cams = []
    for _ in range(count):
        for _ in range(max_tries):
            d = rng.uniform(*distance)
            el = rng.uniform(*elevation)
            az = rng.uniform(*azimuth)
            aim = target + (rng.normal(0, target_jitter, 3) if target_jitter > 0 else 0)
            eye = aim + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            if is_free is None or bool(is_free(eye[None])[0]):
                cams.append(camera.with_pose(look_at(eye, aim)))
                break
        else:
            raise ValueError(f"no free camera viewpoint found in {max_tries} tries")
    return cams
