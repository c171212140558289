"""Depth images to point clouds, and open3d conversions."""

from __future__ import annotations

import numpy as np

from render.camera import Camera

__all__ = ["backproject", "backproject_pixels", "to_open3d", "segment_points", "write_point_cloud"]


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _pixel_grid(w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """``(H*W,)`` float64 column and row of each pixel, row-major (built once per image size)."""
    grid = _GRIDS.get((w, h))
    if grid is None:
        v, u = np.divmod(np.arange(w * h, dtype=np.int64), w)
        grid = _GRIDS[(w, h)] = (u.astype(np.float64), v.astype(np.float64))
    return grid


#: Rows per matrix product in :func:`_rigid_transform`: small enough that OpenBLAS runs each product on one
#: thread (a large one is split over threads, which on a busy 2-core machine took 35 ms instead of 2 ms for
#: 80,000 points); each element's arithmetic is the same, so the results are bit-identical.
_ROWS = 4096


def _rigid_transform(pts: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``pts (N, 3) @ T[:3, :3].T + T[:3, 3]`` (float64), in blocks of :data:`_ROWS` rows."""
    out = np.empty_like(pts)
    rt = T[:3, :3].T
    for s in range(0, len(pts), _ROWS):
        np.matmul(pts[s : s + _ROWS], rt, out=out[s : s + _ROWS])
    out += T[:3, 3]
    return out


def backproject(depth: np.ndarray, camera: Camera, *, world: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a metric depth image.

    Args:
        depth: ``(H, W)`` float32 depth along the camera z axis (m), 0 = no hit.
        camera: the camera that took it (OpenCV convention).
        world: return world-frame points (else camera frame).

    Returns:
        points ``(N, 3)`` float32 and the flat pixel indices ``(N,)`` int64 (row-major) of the valid pixels.
    """
    h, w = depth.shape
    if (w, h) != (camera.width, camera.height):
        raise ValueError(f"depth image is {w} x {h}, camera is {camera.width} x {camera.height}")
    idx = np.flatnonzero(depth.reshape(-1) > 0)
    return backproject_pixels(idx, depth.reshape(-1)[idx], camera, world=world), idx


def backproject_pixels(idx: np.ndarray, z: np.ndarray, camera: Camera, *, world: bool = True) -> np.ndarray:
    """Back-project chosen pixels of a depth image (what :func:`backproject` does after finding the valid ones).

    Args:
        idx: ``(N,)`` int64 row-major pixel indices.
        z: ``(N,)`` their depths along the camera z axis (m).
        camera, world: as :func:`backproject`.

    Returns:
        ``(N, 3)`` float32 points.
    """
    z = np.asarray(z).astype(np.float64)
    u, v = _pixel_grid(camera.width, camera.height)
    pts = np.empty((len(idx), 3), dtype=np.float64)
    np.multiply(u[idx] - camera.cx, z, out=pts[:, 0])
    pts[:, 0] /= camera.fx
    np.multiply(v[idx] - camera.cy, z, out=pts[:, 1])
    pts[:, 1] /= camera.fy
    pts[:, 2] = z
    if world:
        pts = _rigid_transform(pts, camera.T_world_camera)
    return pts.astype(np.float32)


def segment_points(points: np.ndarray, ids: np.ndarray) -> dict[int, np.ndarray]:
    """Split a cloud by instance id: id -> ``(N_id, 3)`` points (background id 0 left out)."""
    order = np.argsort(ids, kind="stable")
    ids_sorted = ids[order]
    uniq, start = np.unique(ids_sorted, return_index=True)
    parts = np.split(points[order], start[1:])
    return {int(i): p for i, p in zip(uniq, parts) if i != 0}


def to_open3d(points: np.ndarray, *, voxel_size: float | None = None, normals: bool = False, radius: float = 0.01):
    """An open3d PointCloud of ``points (N, 3)``, optionally voxel-downsampled and with estimated normals."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if voxel_size:
        pc = pc.voxel_down_sample(voxel_size)
    if normals:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    return pc


def write_point_cloud(
    path, points: np.ndarray, *, voxel_size: float | None = None, normals: bool = False, radius: float = 0.01
):
    """Write ``points (N, 3)`` as ``.ply`` or ``.pcd`` with open3d (optionally downsampled, with normals),
    atomically: a temporary file beside it, then a rename. Returns the path."""
    import contextlib
    import os
    import tempfile
    from pathlib import Path

    import open3d as o3d

    path = Path(path)
    if path.suffix.lower() not in (".ply", ".pcd"):
        raise ValueError(f"{path}: point cloud files must end in .ply or .pcd")
    pc = to_open3d(points, voxel_size=voxel_size, normals=normals, radius=radius)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        if not o3d.io.write_point_cloud(tmp, pc, write_ascii=False):
            raise OSError(f"{path}: open3d could not write the point cloud")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, path.stat().st_mode & 0o7777 if path.exists() else 0o666 & ~umask)  # not mkstemp's 0600
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return path
