"""Batched collision checks of gripper boxes against posed meshes.

All grasps go through one Warp launch (:mod:`labels._box_mesh_kernels`, CPU): a bounding-volume tree of
each mesh's triangles as broad phase, then an exact box-triangle separating-axis test in float64. Whatever that
test cannot decide - a box within ``eps`` (1 micrometre) of touching a triangle - goes to python-fcl's
box-vs-BVH test, so every answer is FCL's. Collision geometry (Warp meshes, FCL BVHs) is built once per
:class:`MeshCollider`.

Semantics are FCL's for a triangle soup: a box touches a mesh when it touches one of its triangles (a box
wholly inside a closed mesh does not).
"""

from __future__ import annotations

from collections.abc import Sequence

import fcl
import numpy as np
import trimesh

__all__ = ["MeshCollider", "bvh_model", "triangle_tree"]

#: Below this distance (m) from touching, FCL decides.
EPS = 1e-6


def bvh_model(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    """An FCL BVH of ``mesh`` (vertices in the mesh frame)."""
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))
    bvh.endModel()
    return bvh


def triangle_tree(mesh: trimesh.Trimesh, *, leaf_size: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A bounding-volume tree of the triangles (median splits of centroids along the widest axis).

    Returns:
        ``(K, 2, 3)`` node bounds (mesh frame), ``(K,)`` int first, ``(K,)`` int count, ``(F,)`` face order.
        Node 0 is the root. An inner node has ``count == 0`` and children ``first``, ``first + 1``; a leaf
        holds faces ``order[first:first + count]``. Every triangle lies inside each node on its path.
    """
    tris = np.asarray(mesh.triangles, dtype=np.float64).reshape(-1, 3, 3)
    if len(tris) == 0:
        raise ValueError("triangle_tree: the mesh has no faces")
    t_lo, t_hi = tris.min(axis=1), tris.max(axis=1)
    centroids = tris.mean(axis=1)
    bounds, first, count, order = [None], [0], [0], []
    todo = [(0, np.arange(len(tris)))]
    while todo:
        node, idx = todo.pop()
        bounds[node] = (t_lo[idx].min(axis=0), t_hi[idx].max(axis=0))
        if len(idx) <= leaf_size:
            first[node], count[node] = len(order), len(idx)
            order.extend(idx.tolist())
            continue
        c = centroids[idx]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        idx = idx[np.argsort(c[:, axis], kind="stable")]
        half = len(idx) // 2
        first[node] = len(bounds)
        bounds += [None, None]
        first += [0, 0]
        count += [0, 0]
        todo += [(first[node], idx[:half]), (first[node] + 1, idx[half:])]
    return (
        np.asarray(bounds, dtype=np.float64).reshape(-1, 2, 3),
        np.asarray(first, dtype=np.int32),
        np.asarray(count, dtype=np.int32),
        np.asarray(order, dtype=np.int64),
    )


class _WarpGeometry:
    """The meshes as Warp arrays: one triangle tree per distinct mesh, float64 vertices, global indices."""

    def __init__(self, meshes: Sequence[trimesh.Trimesh], poses: np.ndarray) -> None:
        from labels import _box_mesh_kernels
        from labels.warp_init import init_warp

        wp = init_warp()
        self.wp, self.kernels = wp, _box_mesh_kernels
        unique: dict[int, int] = {}
        verts, faces, lo, hi, first, count, roots = [], [], [], [], [], [], []
        n_verts = n_faces = n_nodes = 0
        root_of = []
        for mesh in meshes:
            key = id(mesh)
            if len(mesh.faces) == 0:  # touches nothing
                root_of.append(-1)
                continue
            if key not in unique:
                unique[key] = len(roots)
                v = np.asarray(mesh.vertices, dtype=np.float64)
                f = np.asarray(mesh.faces, dtype=np.int32)
                bounds, fst, cnt, order = triangle_tree(mesh)
                verts.append(v)
                faces.append(f[order] + n_verts)
                lo.append(bounds[:, 0])
                hi.append(bounds[:, 1])
                first.append(np.where(cnt > 0, fst + n_faces, fst + n_nodes))
                count.append(cnt)
                roots.append(n_nodes)
                n_verts += len(v)
                n_faces += len(f)
                n_nodes += len(bounds)
            root_of.append(roots[unique[key]])
        if not roots:  # no mesh has faces: one dummy node that no query reaches
            lo, hi, first, count = [np.zeros((1, 3))], [np.zeros((1, 3))], [np.zeros(1, np.int32)], [np.zeros(1, np.int32)]
            verts, faces = [np.zeros((1, 3))], [np.zeros((1, 3), np.int32)]
        cpu = "cpu"
        self.root = wp.array(np.asarray(root_of, dtype=np.int32), dtype=wp.int32, device=cpu)
        self.node_lo = wp.array(np.concatenate(lo), dtype=wp.vec3d, device=cpu)
        self.node_hi = wp.array(np.concatenate(hi), dtype=wp.vec3d, device=cpu)
        self.node_first = wp.array(np.concatenate(first).astype(np.int32), dtype=wp.int32, device=cpu)
        self.node_count = wp.array(np.concatenate(count), dtype=wp.int32, device=cpu)
        self.verts = wp.array(np.concatenate(verts), dtype=wp.vec3d, device=cpu)
        self.faces = wp.array(np.concatenate(faces), dtype=wp.vec3i, device=cpu)
        self.T_mesh_world = wp.array(np.linalg.inv(poses), dtype=wp.mat44d, device=cpu)

    def status(self, boxes: np.ndarray, T_world_gripper: np.ndarray, exclude: np.ndarray, stop_at_first: bool) -> np.ndarray:
        """``(N, B, M)`` int8: OVERLAP / UNDECIDED / SEPARATED per (grasp, box, mesh)."""
        wp, k = self.wp, self.kernels
        n, nb, nm = len(T_world_gripper), len(boxes), self.root.shape[0]
        out = wp.zeros((n, nb, nm), dtype=wp.int8, device="cpu")
        wp.launch(
            k.boxes_vs_meshes,
            dim=n,
            inputs=[
                wp.array(T_world_gripper, dtype=wp.mat44d, device="cpu"),
                wp.array(exclude.astype(np.int32), dtype=wp.int32, device="cpu"),
                wp.array((boxes[:, 0] + boxes[:, 1]) / 2, dtype=wp.vec3d, device="cpu"),
                wp.array((boxes[:, 1] - boxes[:, 0]) / 2, dtype=wp.vec3d, device="cpu"),
                self.T_mesh_world,
                self.root,
                self.node_lo,
                self.node_hi,
                self.node_first,
                self.node_count,
                self.verts,
                self.faces,
                wp.float64(EPS),
                int(stop_at_first),
                out,
            ],
            device="cpu",
        )
        return out.numpy()


class MeshCollider:
    """Collision geometry of M posed meshes, for many box queries.

    Args:
        meshes: M meshes, each in its own frame (m). The same mesh object given twice is stored once.
        poses: M ``(4, 4)`` poses ``T_world_mesh``.
        bvhs: optional prebuilt FCL BVHs (one per mesh, e.g. cached per asset), so that nothing is rebuilt.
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
        if not np.isfinite(poses).all():
            raise ValueError(f"mesh poses {np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2))).tolist()} are not finite")
        self.poses = poses
        self._meshes = list(meshes)
        self._bvhs = None if bvhs is None else list(bvhs)
        self._objects: list[fcl.CollisionObject] | None = None
        self._warp: _WarpGeometry | None = None
        self._request = fcl.CollisionRequest()
        #: how many FCL box-vs-mesh calls the last query needed (the undecided triples)
        self.fcl_calls = 0

    def __len__(self) -> int:
        return len(self._meshes)

    @property
    def fcl_objects(self) -> list[fcl.CollisionObject]:
        """The meshes as posed FCL collision objects (built on first use)."""
        if self._objects is None:
            bvhs = self._bvhs or [bvh_model(m) for m in self._meshes]
            self._objects = [fcl.CollisionObject(b, fcl.Transform(p[:3, :3], p[:3, 3])) for b, p in zip(bvhs, self.poses)]
        return self._objects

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
            ``(N, M)`` bool: grasp n's gripper touches or penetrates mesh m (FCL's answer).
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
        from labels._box_mesh_kernels import OVERLAP, UNDECIDED

        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 3)
        T_world_gripper = np.ascontiguousarray(np.asarray(T_world_gripper, dtype=np.float64).reshape(-1, 4, 4))
        n = len(T_world_gripper)
        exclude = np.full(n, -1, dtype=np.int64) if exclude is None else np.asarray(exclude, dtype=np.int64).reshape(n)
        if n == 0 or len(self) == 0:
            return np.zeros((n, len(self)), dtype=bool)
        bad = ~np.isfinite(T_world_gripper).all(axis=(1, 2))
        if bad.any():
            raise ValueError(f"{int(bad.sum())} gripper poses are not finite (first: index {int(np.flatnonzero(bad)[0])})")
        if self._warp is None:
            self._warp = _WarpGeometry(self._meshes, self.poses)
        status = self._warp.status(boxes, T_world_gripper, exclude, stop_at_first)
        hit = (status == OVERLAP).any(axis=1)
        # FCL for the triples the separating-axis test left undecided (within EPS of touching)
        undecided = (status == UNDECIDED) & ~hit[:, None, :]
        if stop_at_first:
            undecided &= ~hit.any(axis=1)[:, None, None]
        self.fcl_calls = 0
        if undecided.any():
            sizes = boxes[:, 1] - boxes[:, 0]
            shapes = [fcl.Box(*s) for s in sizes]
            centres = (boxes[:, 0] + boxes[:, 1]) / 2
            result = fcl.CollisionResult()
            for i, b, m in zip(*np.nonzero(undecided)):
                if hit[i, m] or (stop_at_first and hit[i].any()):
                    continue
                R, t = T_world_gripper[i, :3, :3], T_world_gripper[i, :3, 3]
                box = fcl.CollisionObject(shapes[b], fcl.Transform(R, R @ centres[b] + t))
                self.fcl_calls += 1
                if fcl.collide(box, self.fcl_objects[m], self._request, result):
                    hit[i, m] = True
        return hit
