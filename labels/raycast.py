"""Ray casting, inside tests and surface distances over triangle meshes.

The one ray-query wrapper of the project. Rays go to Embree through ``embreex`` (the bindings trimesh itself
uses), which loads in milliseconds; open3d's Embree scene, used before, cost 0.6-0.9 s of import in every
command that sampled grasps, computed features or placed cameras. Distances to the surface come from trimesh's
exact mesh-to-point distance (python-fcl, on the BVHs that :mod:`labels.collide` shares).

Embree works in float32: hit distances are exact to float32 rounding (about 1e-7 relative).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

__all__ = ["RayCaster"]

#: A fixed direction for the inside test's parity count, away from the axes and their diagonals so that rays
#: from grid-aligned points rarely graze an edge of an axis-aligned mesh.
_PARITY_DIRECTION = np.array([0.5773502691896258, 0.5773502691896258, 0.5773502691896258]) + np.array([0.0131, -0.0217, 0.0071])
_PARITY_DIRECTION /= np.linalg.norm(_PARITY_DIRECTION)
#: Most surface crossings counted along one inside-test ray.
_MAX_CROSSINGS = 64
#: The radius (m) of the sphere that stands for a point in FCL's distance query (added back).
_POINT_RADIUS = 1e-9


class RayCaster:
    """Ray queries against one or more meshes (all in the same frame).

    Args:
        meshes: the meshes; geometry id k is ``meshes[k]``.
    """

    def __init__(self, meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh]) -> None:
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError as e:  # pragma: no cover - a declared dependency
            raise ImportError("ray casting needs embreex: pip install embreex") from e
        self.meshes = [meshes] if isinstance(meshes, trimesh.Trimesh) else list(meshes)
        self.scene = rtcore_scene.EmbreeScene()
        self._normals = []
        for m in self.meshes:  # Embree numbers the geometries in the order they are added
            v = np.ascontiguousarray(m.vertices, dtype=np.float32)
            f = np.ascontiguousarray(m.faces, dtype=np.int32)
            TriangleMesh(self.scene, v, f)
            self._normals.append(np.asarray(m.face_normals, dtype=np.float64).reshape(-1, 3))
        self._fcl: list | None = None

    def _run(self, origins: np.ndarray, directions: np.ndarray) -> dict:
        o = np.ascontiguousarray(np.asarray(origins).reshape(-1, 3), dtype=np.float32)
        d = np.ascontiguousarray(np.asarray(directions).reshape(-1, 3), dtype=np.float32)
        return self.scene.run(o, d, output=1)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits of rays ``(N, 3)`` origins and directions: ``(N,)`` distance along the (unit)
        direction, inf for none, and ``(N,)`` geometry id (undefined where there is no hit)."""
        r = self._run(origins, directions)
        hit = r["primID"] >= 0
        t = np.where(hit, r["tfar"].astype(np.float64), np.inf)
        return t, r["geomID"].astype(np.int64)

    def cast_normals(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hits of rays ``(N, 3)``: ``(N,)`` distance (inf for none) and ``(N, 3)`` unit normal of the
        triangle hit (its winding's outward side, the mesh's ``face_normals``; zeros where there is no hit)."""
        r = self._run(origins, directions)
        prim, geom = r["primID"], r["geomID"]
        hit = prim >= 0
        t = np.where(hit, r["tfar"].astype(np.float64), np.inf)
        normals = np.zeros((len(t), 3))
        for g, face_normals in enumerate(self._normals):
            sel = hit & (geom == g)
            normals[sel] = face_normals[prim[sel]]
        return t, normals

    def inside(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: the points lie inside the (watertight) meshes: an odd number of surface crossings
        along a fixed ray from each."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        crossings = np.zeros(len(pts), dtype=np.int64)
        origin = pts.copy()
        live = np.arange(len(pts))
        d = np.broadcast_to(_PARITY_DIRECTION, (len(pts), 3))
        for _ in range(_MAX_CROSSINGS):
            if len(live) == 0:
                break
            t, _ = self.cast(origin[live], d[live])
            hit = np.isfinite(t)
            live, t = live[hit], t[hit]
            crossings[live] += 1
            # step past the surface: a relative step above float32 rounding of the hit point
            step = t + 1e-6 + 1e-6 * np.abs(origin[live]).max(axis=1)
            origin[live] += step[:, None] * _PARITY_DIRECTION
        return crossings % 2 == 1

    def distance(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` unsigned distance (m) from each point to the nearest surface (FCL's exact distance from a
        point to each mesh's triangles; one query per point and mesh, meant for tens of points)."""
        import fcl

        from labels.collide import shared_bvh

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self._fcl is None:
            self._fcl = [fcl.CollisionObject(shared_bvh(m), fcl.Transform()) for m in self.meshes if len(m.faces)]
        out = np.full(len(pts), np.inf)
        request = fcl.DistanceRequest()
        point = fcl.Sphere(_POINT_RADIUS)
        for i, p in enumerate(pts):
            query = fcl.CollisionObject(point, fcl.Transform(p))
            for obj in self._fcl:
                out[i] = min(out[i], fcl.distance(query, obj, request, fcl.DistanceResult()) + _POINT_RADIUS)
        return np.maximum(out, 0.0)
