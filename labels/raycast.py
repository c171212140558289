"""Ray casting and inside tests over triangle meshes (open3d's Embree scene), loaded lazily.

The one wrapper of ``open3d.t.geometry.RaycastingScene`` in the project: results are copied out of
open3d's tensors while they are alive.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

__all__ = ["RayCaster"]


class RayCaster:
    """Ray queries against one or more meshes (all in the same frame).

    Args:
        meshes: the meshes; geometry id k is ``meshes[k]``.
    """

    def __init__(self, meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh]) -> None:
        try:
            import open3d as o3d
        except ImportError as e:  # pragma: no cover - a declared dependency
            raise ImportError("ray casting needs open3d: pip install open3d") from e
        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        for m in [meshes] if isinstance(meshes, trimesh.Trimesh) else meshes:
            self.scene.add_triangles(
                o3d.core.Tensor(np.asarray(m.vertices, dtype=np.float32)),
                o3d.core.Tensor(np.asarray(m.faces, dtype=np.uint32)),
            )

    def _points(self, points: np.ndarray):
        return self._o3d.core.Tensor(np.asarray(points, dtype=np.float32).reshape(-1, 3))

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits of rays ``(N, 3)`` origins and directions: ``(N,)`` distance along the (unit)
        direction, inf for none, and ``(N,)`` geometry id (undefined where there is no hit)."""
        rays = np.concatenate([np.asarray(origins).reshape(-1, 3), np.asarray(directions).reshape(-1, 3)], axis=1)
        out = self.scene.cast_rays(self._o3d.core.Tensor(rays.astype(np.float32)))
        t_hit, ids = out["t_hit"], out["geometry_ids"]
        return t_hit.numpy().astype(np.float64), ids.numpy().astype(np.int64)

    def cast_normals(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits of rays ``(N, 3)``: ``(N,)`` distance (inf for none) and ``(N, 3)`` unit normal of the
        triangle hit (its winding's outward side; zeros where there is no hit)."""
        rays = np.concatenate([np.asarray(origins).reshape(-1, 3), np.asarray(directions).reshape(-1, 3)], axis=1)
        out = self.scene.cast_rays(self._o3d.core.Tensor(rays.astype(np.float32)))
        t = out["t_hit"].numpy().astype(np.float64)
        normals = out["primitive_normals"].numpy().astype(np.float64)
        normals[~np.isfinite(t)] = 0.0
        return t, normals

    def inside(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: the points lie inside the (watertight) meshes."""
        occupancy = self.scene.compute_occupancy(self._points(points))
        return occupancy.numpy().copy() > 0.5

    def distance(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` unsigned distance (m) from each point to the nearest surface."""
        d = self.scene.compute_distance(self._points(points))
        return d.numpy().astype(np.float64)
