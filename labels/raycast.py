"""Ray casting, inside tests and surface distances over triangle meshes.

The one ray-query wrapper of the project. Rays go to Embree through ``embreex`` (the bindings trimesh itself
uses), which loads in milliseconds; open3d's Embree scene, used before, cost 0.6-0.9 s of import in every
command that sampled grasps, computed features or placed cameras. Inside tests are trimesh's parity test over the
same Embree rays; distances to the surface are FCL's exact point-to-triangle distances (on the BVHs that
:mod:`labels.collide` shares).

Embree works in float32: hit distances are exact to float32 rounding (about 1e-7 relative).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

__all__ = ["RayCaster"]

#: The radius (m) of the sphere that stands for a point in FCL's distance query (added back).
_POINT_RADIUS = 1e-9


class RayCaster:
    """Ray queries against one or more meshes (all in the same frame).

    Args:
        meshes: the meshes; geometry id k is ``meshes[k]``.
        frames: optionally, per mesh, the same mesh in its own frame and its ``(4, 4)`` pose in the common
            frame. Distances are then measured against the own-frame meshes, whose FCL BVHs are built once per
            mesh content and shared (a scene's objects are placed copies of assets that other scenes place too).
    """

    def __init__(
        self,
        meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh],
        *,
        frames: Sequence[tuple[trimesh.Trimesh, np.ndarray]] | None = None,
    ) -> None:
        try:
            from embreex import rtcore_scene  # noqa: F401  (checked here: the scene is built on first use)
        except ImportError as e:  # pragma: no cover - a declared dependency
            raise ImportError("ray casting needs embreex: pip install embreex") from e
        self.meshes = [meshes] if isinstance(meshes, trimesh.Trimesh) else list(meshes)
        if frames is not None and len(frames) != len(self.meshes):
            raise ValueError(f"RayCaster: {len(frames)} frames for {len(self.meshes)} meshes")
        self._frames = None if frames is None else [(m, np.asarray(T, dtype=np.float64)) for m, T in frames]
        self._scene = None
        self._normals: list[np.ndarray] = []
        self._fcl: list | None = None
        self._contains = None

    @property
    def scene(self):
        """The Embree scene of :attr:`meshes` (built on the first ray query: the inside and distance tests,
        all that a camera's free-space test asks, need none)."""
        if self._scene is None:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            scene = rtcore_scene.EmbreeScene()
            for m in self.meshes:  # Embree numbers the geometries in the order they are added
                v = np.ascontiguousarray(m.vertices, dtype=np.float32)
                f = np.ascontiguousarray(m.faces, dtype=np.int32)
                TriangleMesh(scene, v, f)
            self._scene = scene
        return self._scene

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
        if not self._normals:
            self._normals = [np.asarray(m.face_normals, dtype=np.float64).reshape(-1, 3) for m in self.meshes]
        for g, face_normals in enumerate(self._normals):
            sel = hit & (geom == g)
            normals[sel] = face_normals[prim[sel]]
        return t, normals

    def inside(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: the points lie inside the (watertight, disjoint) meshes: trimesh's parity test over
        Embree rays (``contains_points``, which casts again the other way where a ray grazes an edge)."""
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self._contains is None:
            union = self.meshes[0] if len(self.meshes) == 1 else trimesh.util.concatenate(self.meshes)
            self._contains = RayMeshIntersector(union)
        return np.asarray(self._contains.contains_points(pts), dtype=bool).reshape(len(pts))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """``(N,)`` unsigned distance (m) from each point to the nearest surface (FCL's exact distance from a
        point to each mesh's triangles; one query per point and mesh, meant for tens of points)."""
        import fcl

        from labels.collide import shared_bvh

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if self._fcl is None:
            if self._frames is None:
                self._fcl = [fcl.CollisionObject(shared_bvh(m), fcl.Transform()) for m in self.meshes if len(m.faces)]
            else:
                self._fcl = [fcl.CollisionObject(shared_bvh(m), fcl.Transform(T[:3, :3], T[:3, 3])) for m, T in self._frames if len(m.faces)]
        out = np.full(len(pts), np.inf)
        request = fcl.DistanceRequest()
        point = fcl.Sphere(_POINT_RADIUS)
        for i, p in enumerate(pts):
            query = fcl.CollisionObject(point, fcl.Transform(p))
            for obj in self._fcl:
                out[i] = min(out[i], fcl.distance(query, obj, request, fcl.DistanceResult()) + _POINT_RADIUS)
        return np.maximum(out, 0.0)
