"""Batched collision checks of gripper boxes against posed meshes (python-fcl).

Broad phase in numpy over all grasps at once (bounding boxes, then leaf boxes of the mesh's triangles);
then a vectorised sure-hit test (a box with corners both inside and outside a watertight mesh must cross
its surface; open3d's occupancy query); then FCL's exact box-vs-BVH test only for what is still undecided.
Collision geometry is built once per :class:`MeshCollider`. The result equals FCL on every triple
(up to points that lie within float precision of a surface).
"""

from __future__ import annotations

from collections.abc import Sequence

import fcl
import numpy as np
import trimesh

from labels.raycast import RayCaster

__all__ = ["MeshCollider", "bvh_model", "leaf_bounds"]

_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64)


def leaf_bounds(mesh: trimesh.Trimesh, *, leaf_size: int = 128) -> np.ndarray:
    """Bounds of a flat partition of the triangles (median splits on centroids).

    Every triangle lies inside one leaf box, so a box that overlaps no leaf touches no triangle.

    Returns:
        ``(L, 2, 3)`` min/max corners of the leaves, mesh frame.
    """
    tris = np.asarray(mesh.triangles, dtype=np.float64)
    centroids = tris.mean(axis=1)
    stack = [np.arange(len(tris))]
    leaves = []
    while stack:
        idx = stack.pop()
        if len(idx) <= leaf_size:
            pts = tris[idx].reshape(-1, 3)
            leaves.append([pts.min(axis=0), pts.max(axis=0)])
            continue
        c = centroids[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        order = idx[np.argsort(c[:, axis], kind="stable")]
        half = len(order) // 2
        stack += [order[:half], order[half:]]
    return np.asarray(leaves, dtype=np.float64)



def bvh_model(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    """An FCL BVH of ``mesh`` (vertices in the mesh frame)."""
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))
    bvh.endModel()
    return bvh


class MeshCollider:
    """FCL geometry of M posed meshes, for many box queries.

    Args:
        meshes: M meshes, each in its own frame (m).
        poses: M ``(4, 4)`` poses ``T_world_mesh``.
        bvhs: optional prebuilt BVHs (one per mesh, e.g. cached per asset), so that nothing is rebuilt.
    """

    def __init__(
        self,
        meshes: Sequence[trimesh.Trimesh],
        poses: Sequence[np.ndarray] | np.ndarray,
        *,
        bvhs: Sequence[fcl.BVHModel] | None = None,
    ) -> None:
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        if len(poses) != len(meshes):
            raise ValueError(f"{len(meshes)} meshes but {len(poses)} poses")
        self.poses = poses
        self.T_mesh_world = np.linalg.inv(poses)
        self.bounds = np.array([m.bounds for m in meshes], dtype=np.float64).reshape(-1, 2, 3)
        self.leaves = [leaf_bounds(m) for m in meshes]
        self._meshes = list(meshes)
        self._scenes: dict[int, object] = {}
        world = []
        for b, p in zip(self.bounds, poses):
            pts = (b[0] + _CORNERS * (b[1] - b[0])) @ p[:3, :3].T + p[:3, 3]
            world.append([pts.min(axis=0), pts.max(axis=0)])
        self.world_bounds = np.asarray(world, dtype=np.float64).reshape(-1, 2, 3)
        bvhs = [bvh_model(m) for m in meshes] if bvhs is None else list(bvhs)
        self._objects = [fcl.CollisionObject(b, fcl.Transform(p[:3, :3], p[:3, 3])) for b, p in zip(bvhs, poses)]
        self._request = fcl.CollisionRequest()

    def __len__(self) -> int:
        return len(self._objects)

    def _occupancy_scene(self, m: int):
        """A ray caster of mesh m (for inside tests), or None if it is not watertight."""
        if m not in self._scenes:
            mesh = self._meshes[m]
            self._scenes[m] = RayCaster(mesh) if mesh.is_watertight else None
        return self._scenes[m]

    def candidates(
        self,
        boxes: np.ndarray,
        T_world_gripper: np.ndarray,
        *,
        exclude: np.ndarray | None = None,
        margin: float = 0.0,
    ) -> np.ndarray:
        """Broad phase: which (grasp, box, mesh) may touch.

        Three conservative tests, each only on what passed the one before: world bounding boxes, the
        box's bounding box in the mesh frame against the mesh bounds, then against the leaf boxes of the
        mesh's triangles (:func:`leaf_bounds`). A triple that fails any of them cannot collide.

        Args:
            boxes: ``(B, 2, 3)`` min/max box corners in the gripper frame.
            T_world_gripper: ``(N, 4, 4)`` gripper poses.
            exclude: optional ``(N,)`` int mesh index to skip per grasp (-1: none).
            margin: grow the mesh bounds by this much (m).

        Returns:
            ``(N, B, M)`` bool.
        """
        boxes = np.asarray(boxes, dtype=np.float64)
        T_world_gripper = np.asarray(T_world_gripper, dtype=np.float64).reshape(-1, 4, 4)
        world = self._world_boxes(boxes, T_world_gripper)
        out = np.zeros((len(T_world_gripper), len(boxes), len(self)), dtype=bool)
        everyone = np.arange(len(T_world_gripper))
        for m in range(len(self)):
            n_idx, b_idx = self._mesh_candidates(m, boxes, T_world_gripper, world, everyone, exclude, margin)
            out[n_idx, b_idx, m] = True
        return out

    @staticmethod
    def _world_boxes(boxes: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World bounding boxes of the gripper boxes: centres and half-sizes, each ``(N, B, 3)``."""
        c = (boxes[:, 0] + boxes[:, 1]) / 2
        h = (boxes[:, 1] - boxes[:, 0]) / 2
        R = T[:, None, :3, :3]
        mid = (R * c[None, :, None, :]).sum(axis=-1) + T[:, None, :3, 3]
        half = (np.abs(R) * h[None, :, None, :]).sum(axis=-1)
        return mid, half

    def _mesh_candidates(self, m, boxes, T_world_gripper, world, active, exclude, margin=0.0):
        """Broad phase against mesh ``m`` for the grasps ``active``: the (grasp, box) index pairs left."""
        mid_w, half_w = world[0][active], world[1][active]
        wb = self.world_bounds[m]
        near = np.all((mid_w + half_w >= wb[0] - margin) & (mid_w - half_w <= wb[1] + margin), axis=-1)
        if exclude is not None:
            near &= (np.asarray(exclude)[active] != m)[:, None]
        a_idx, b_idx = np.nonzero(near)
        n_idx = active[a_idx]
        if len(n_idx) == 0:
            return n_idx, b_idx
        c = (boxes[:, 0] + boxes[:, 1]) / 2
        h = (boxes[:, 1] - boxes[:, 0]) / 2
        # the box's bounding box in the mesh frame: centre R c + t, half-size |R| h
        T = self.T_mesh_world[m] @ T_world_gripper[n_idx]  # (P,4,4) T_mesh_gripper
        mid = (T[:, :3, :3] * c[b_idx, None, :]).sum(axis=-1) + T[:, :3, 3]
        half = (np.abs(T[:, :3, :3]) * h[b_idx, None, :]).sum(axis=-1)
        lo, hi = mid - half, mid + half
        keep = np.all((hi >= self.bounds[m, 0] - margin) & (lo <= self.bounds[m, 1] + margin), axis=-1)
        n_idx, b_idx, lo, hi = n_idx[keep], b_idx[keep], lo[keep], hi[keep]
        leaves = self.leaves[m]
        fine = np.zeros(len(n_idx), dtype=bool)
        step = max(1, 1_000_000 // max(len(leaves), 1))
        for s in range(0, len(n_idx), step):
            l, u = lo[s : s + step, None], hi[s : s + step, None]
            fine[s : s + step] = np.any(
                np.all((u >= leaves[None, :, 0] - margin) & (l <= leaves[None, :, 1] + margin), axis=-1), axis=1
            )
        return n_idx[fine], b_idx[fine]

    def collide_boxes(
        self,
        boxes: np.ndarray,
        T_world_gripper: np.ndarray,
        *,
        exclude: np.ndarray | None = None,
    ) -> np.ndarray:
        """Which gripper poses put a box in contact with which mesh.

        Args:
            boxes: ``(B, 2, 3)`` min/max box corners in the gripper frame (m).
            T_world_gripper: ``(N, 4, 4)`` gripper poses.
            exclude: optional ``(N,)`` int, a mesh index to ignore for each grasp (-1: none), e.g. the
                object the grasp belongs to.

        Returns:
            ``(N, M)`` bool: grasp n's gripper touches or penetrates mesh m (FCL box-vs-BVH test).
        """
        return self._collide(boxes, T_world_gripper, exclude, stop_at_first=False)

    def in_collision(
        self,
        boxes: np.ndarray,
        T_world_gripper: np.ndarray,
        *,
        exclude: np.ndarray | None = None,
    ) -> np.ndarray:
        """``(N,)`` bool: grasp n's gripper touches any mesh (but its excluded one).

        Same as ``collide_boxes(...).any(axis=1)``, faster: a grasp is not tested further once it hits.
        """
        return self._collide(boxes, T_world_gripper, exclude, stop_at_first=True).any(axis=1)

    def _collide(self, boxes, T_world_gripper, exclude, *, stop_at_first: bool) -> np.ndarray:
        boxes = np.asarray(boxes, dtype=np.float64)
        T_world_gripper = np.asarray(T_world_gripper, dtype=np.float64).reshape(-1, 4, 4)
        n = len(T_world_gripper)
        exclude = None if exclude is None else np.asarray(exclude).reshape(n)
        hit = np.zeros((n, len(self)), dtype=bool)
        done = np.zeros(n, dtype=bool)
        sizes = boxes[:, 1] - boxes[:, 0]
        corners = boxes[:, 0, None, :] + _CORNERS[None] * sizes[:, None, :]  # (B,8,3)
        world = self._world_boxes(boxes, T_world_gripper)
        box_objects = [fcl.CollisionObject(fcl.Box(*s), fcl.Transform()) for s in sizes]
        R = T_world_gripper[:, :3, :3]
        t_box = world[0]  # box centres in the world, (N,B,3)
        request, result = self._request, fcl.CollisionResult()
        everyone = np.arange(n)
        for m, target in enumerate(self._objects):
            active = np.flatnonzero(~done) if stop_at_first else everyone
            n_idx, b_idx = self._mesh_candidates(m, boxes, T_world_gripper, world, active, exclude)
            if len(n_idx) == 0:
                continue
            # sure hits: a box with corners both inside and outside a watertight mesh crosses its surface
            scene = self._occupancy_scene(m)
            if scene is not None:
                T = self.T_mesh_world[m] @ T_world_gripper[n_idx]
                pts = np.matmul(corners[b_idx], T[:, :3, :3].transpose(0, 2, 1)) + T[:, None, :3, 3]
                occ = scene.inside(pts.reshape(-1, 3)).reshape(-1, 8)
                sure = occ.any(axis=1) & ~occ.all(axis=1)
                hit[n_idx[sure], m] = True
                n_idx, b_idx = n_idx[~sure], b_idx[~sure]
            # FCL narrow phase for what is still undecided, grouped by box
            for b in np.unique(b_idx):
                obj = box_objects[b]
                for i in n_idx[b_idx == b]:
                    if hit[i, m]:
                        continue
                    obj.setTransform(fcl.Transform(R[i], t_box[i, b]))
                    if fcl.collide(obj, target, request, result):
                        hit[i, m] = True
            done |= hit[:, m]
        return hit
