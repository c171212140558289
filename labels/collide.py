"""Batched collision checks of a gripper's hand against posed meshes.

All grasps go through one Warp launch (:mod:`labels._hand_kernels`): Warp's BVH of each scene mesh as
broad phase, then exact float64 separating-axis tests: the hand piece's bounding box against each
triangle found and, for the hand's surface pieces, its triangles against the triangle (through the
piece's own Warp BVH). Whatever those tests cannot decide - within ``eps`` (1 micrometre) of touching,
or parallel triangles - goes to python-fcl, so every answer is FCL's:

- a surface piece (the ``"mesh"`` hand model) touches a mesh when one of its triangles touches one of the
  mesh's (FCL's mesh-vs-mesh test, BVH against BVH, as ACRONYM checks its grasps);
- a solid box (the ``"boxes"`` model, or :meth:`MeshCollider.collide_boxes`) touches a mesh when it
  touches one of its triangles (FCL's box-vs-mesh test; a box wholly inside a closed mesh does not).
"""

from __future__ import annotations

from collections.abc import Sequence

import fcl
import numpy as np
import trimesh

from labels.gripper import Gripper

__all__ = ["MeshCollider", "bvh_model"]

#: Below this distance (m) from touching, FCL decides.
EPS = 1e-6


def bvh_model(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    """An FCL BVH of ``mesh`` (vertices in the mesh frame)."""
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))
    bvh.endModel()
    return bvh


def _float32_pad(vertices: np.ndarray) -> float:
    """Padding (m) that covers float32 rounding of coordinates up to ``max |vertices|``, for BVH queries."""
    scale = float(np.abs(vertices).max()) if len(vertices) else 0.0
    return 1e-7 + 1e-6 * max(scale, 1e-3)


class _Triangles:
    """Meshes as Warp BVHs (one ``wp.Mesh`` per mesh) over shared float64 vertex and face arrays."""

    def __init__(self, meshes: Sequence[trimesh.Trimesh], device: str) -> None:
        from labels.warp_init import init_warp

        wp = init_warp()
        self.wp_meshes, ids, offsets, verts, faces = [], [], [], [], []
        n_verts = n_faces = 0
        for mesh in meshes:
            v = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
            f = np.asarray(mesh.faces, dtype=np.int32).reshape(-1, 3)
            offsets.append(n_faces)
            if len(f) == 0:  # touches nothing
                ids.append(0)
                continue
            wm = wp.Mesh(
                points=wp.array(v.astype(np.float32), dtype=wp.vec3f, device=device),
                indices=wp.array(f.reshape(-1), dtype=wp.int32, device=device),
            )
            self.wp_meshes.append(wm)  # keeps the BVH alive
            ids.append(wm.id)
            verts.append(v)
            faces.append(f + n_verts)
            n_verts += len(v)
            n_faces += len(f)
        if not verts:
            verts, faces = [np.zeros((1, 3))], [np.zeros((1, 3), np.int32)]
        all_verts = np.concatenate(verts)
        self.pad = _float32_pad(all_verts)
        self.ids = wp.array(np.asarray(ids, dtype=np.uint64), dtype=wp.uint64, device=device)
        self.offsets = wp.array(np.asarray(offsets, dtype=np.int32), dtype=wp.int32, device=device)
        self.verts = wp.array(all_verts, dtype=wp.vec3d, device=device)
        self.faces = wp.array(np.concatenate(faces).astype(np.int32), dtype=wp.vec3i, device=device)


class _Hand:
    """A hand as kernel input: P pieces (solid boxes or closed surfaces), gripper frame, and their FCL shapes."""

    def __init__(self, pieces: Sequence[trimesh.Trimesh], solid: bool, device: str) -> None:
        from labels import _hand_kernels
        from labels.warp_init import init_warp

        wp = init_warp()
        self.pieces = list(pieces)
        self.solid = solid
        lo = np.array([p.bounds[0] for p in self.pieces])
        hi = np.array([p.bounds[1] for p in self.pieces])
        self.centres, self.halves = (lo + hi) / 2, (hi - lo) / 2
        self.triangles = _Triangles([trimesh.Trimesh() if solid else p for p in self.pieces], device)
        s = _hand_kernels.HandPieces()
        s.solid = wp.array(np.full(len(self.pieces), int(solid), dtype=np.int32), dtype=wp.int32, device=device)
        s.centre = wp.array(self.centres, dtype=wp.vec3d, device=device)
        s.half = wp.array(self.halves, dtype=wp.vec3d, device=device)
        s.bvh, s.face_offset = self.triangles.ids, self.triangles.offsets
        s.verts, s.faces = self.triangles.verts, self.triangles.faces
        s.pad = wp.float64(self.triangles.pad + EPS)
        self.struct = s
        self._fcl: list | None = None

    def fcl_object(self, k: int, T_world_gripper: np.ndarray) -> fcl.CollisionObject:
        """Piece ``k`` at ``T_world_gripper`` as an FCL object (a box, or a BVH of its surface)."""
        if self._fcl is None:
            self._fcl = [fcl.Box(*(2 * h)) for h in self.halves] if self.solid else [bvh_model(p) for p in self.pieces]
        R, t = T_world_gripper[:3, :3], T_world_gripper[:3, 3]
        if self.solid:
            return fcl.CollisionObject(self._fcl[k], fcl.Transform(R, R @ self.centres[k] + t))
        return fcl.CollisionObject(self._fcl[k], fcl.Transform(R, t))


class MeshCollider:
    """Collision geometry of M posed meshes, for many gripper queries.

    Args:
        meshes: M meshes, each in its own frame (m). The same mesh object given twice is stored once.
        poses: M ``(4, 4)`` poses ``T_world_mesh``.
        bvhs: optional prebuilt FCL BVHs (one per mesh, e.g. cached per asset), so that nothing is rebuilt.
        device: the Warp device of the batched test (``"cpu"``, ``"cuda"``, ``"cuda:0"``); the answers
            are the same on every device.
    """

    def __init__(
        self,
        meshes: Sequence[trimesh.Trimesh],
        poses: Sequence[np.ndarray] | np.ndarray,
        *,
        bvhs: Sequence[fcl.BVHModel] | None = None,
        device: str = "cpu",
    ) -> None:
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        if len(poses) != len(meshes):
            raise ValueError(f"{len(meshes)} meshes but {len(poses)} poses")
        if not np.isfinite(poses).all():
            raise ValueError(f"mesh poses {np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2))).tolist()} are not finite")
        self.poses = poses
        self.device = device
        self._meshes = list(meshes)
        self._bvhs = None if bvhs is None else list(bvhs)
        self._objects: list[fcl.CollisionObject] | None = None
        self._scene = None
        self._hands: dict = {}
        self._request = fcl.CollisionRequest()
        #: how many FCL calls the last query needed (its undecided (grasp, piece, mesh) triples)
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

    def collide(
        self,
        gripper: Gripper,
        T_world_gripper: np.ndarray,
        *,
        exclude: np.ndarray | None = None,
        opening: float | None = None,
    ) -> np.ndarray:
        """Which gripper poses put the hand in contact with which mesh.

        Args:
            gripper: the hand, checked with its collision model (``gripper.collision``).
            T_world_gripper: ``(N, 4, 4)`` gripper poses.
            exclude: optional ``(N,)`` int, a mesh index to ignore for each grasp (-1: none), e.g. the
                object the grasp belongs to.
            opening: finger opening (m); default fully open (the pre-grasp).

        Returns:
            ``(N, M)`` bool: grasp n's hand touches or penetrates mesh m (FCL's answer).
        """
        return self._collide(self._hand_of(gripper, opening), T_world_gripper, exclude, stop_at_first=False)

    def in_collision(
        self,
        gripper: Gripper,
        T_world_gripper: np.ndarray,
        *,
        exclude: np.ndarray | None = None,
        opening: float | None = None,
    ) -> np.ndarray:
        """``(N,)`` bool: grasp n's hand touches any mesh (but its excluded one).

        Same as ``collide(...).any(axis=1)``, faster: a grasp is not tested further once it hits.
        """
        hand = self._hand_of(gripper, opening)
        return self._collide(hand, T_world_gripper, exclude, stop_at_first=True).any(axis=1)

    def collide_boxes(self, boxes: np.ndarray, T_world_gripper: np.ndarray, *, exclude: np.ndarray | None = None) -> np.ndarray:
        """``(N, M)`` bool for solid boxes ``(B, 2, 3)`` (min/max corners, gripper frame) as the hand."""
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 3)
        key = ("boxes", boxes.tobytes())
        if key not in self._hands:
            pieces = []
            for lo, hi in boxes:
                box = trimesh.creation.box(extents=hi - lo)
                box.apply_translation((lo + hi) / 2)
                pieces.append(box)
            self._hands[key] = _Hand(pieces, True, self.device)
        return self._collide(self._hands[key], T_world_gripper, exclude, stop_at_first=False)

    def _hand_of(self, gripper: Gripper, opening: float | None) -> _Hand:
        key = (gripper.name, gripper.collision, opening, id(gripper))
        if key not in self._hands:
            self._hands[key] = _Hand(gripper.collision_pieces(opening), gripper.collision == "boxes", self.device)
        return self._hands[key]

    def _scene_struct(self):
        if self._scene is None:
            from labels import _hand_kernels
            from labels.warp_init import init_warp

            wp = init_warp()
            unique: dict[int, int] = {}
            distinct, index = [], []
            for mesh in self._meshes:
                if id(mesh) not in unique:
                    unique[id(mesh)] = len(distinct)
                    distinct.append(mesh)
                index.append(unique[id(mesh)])
            tris = _Triangles(distinct, self.device)
            ids, offsets = tris.ids.numpy()[index], tris.offsets.numpy()[index]
            s = _hand_kernels.SceneMeshes()
            s.bvh = wp.array(ids, dtype=wp.uint64, device=self.device)
            s.face_offset = wp.array(offsets, dtype=wp.int32, device=self.device)
            s.T_mesh_world = wp.array(np.linalg.inv(self.poses), dtype=wp.mat44d, device=self.device)
            s.verts, s.faces, s.pad = tris.verts, tris.faces, wp.float64(tris.pad)
            self._scene = (tris, s)
        return self._scene[1]

    def _collide(self, hand: _Hand, T_world_gripper, exclude, *, stop_at_first: bool) -> np.ndarray:
        from labels import _hand_kernels as k
        from labels.warp_init import init_warp

        T_world_gripper = np.ascontiguousarray(np.asarray(T_world_gripper, dtype=np.float64).reshape(-1, 4, 4))
        n = len(T_world_gripper)
        exclude = np.full(n, -1, dtype=np.int64) if exclude is None else np.asarray(exclude, dtype=np.int64).reshape(n)
        if n == 0 or len(self) == 0:
            return np.zeros((n, len(self)), dtype=bool)
        bad = ~np.isfinite(T_world_gripper).all(axis=(1, 2))
        if bad.any():
            raise ValueError(f"{int(bad.sum())} gripper poses are not finite (first: index {int(np.flatnonzero(bad)[0])})")
        wp = init_warp()
        scene = self._scene_struct()
        dev = self.device
        status = wp.zeros((n, len(hand.pieces), len(self)), dtype=wp.int8, device=dev)
        wp.launch(
            k.hand_vs_meshes,
            dim=n,
            inputs=[
                wp.array(T_world_gripper, dtype=wp.mat44d, device=dev),
                wp.array(exclude.astype(np.int32), dtype=wp.int32, device=dev),
                hand.struct,
                scene,
                wp.float64(EPS),
                int(stop_at_first),
                status,
            ],
            device=dev,
        )
        status = status.numpy()
        hit = (status == k.OVERLAP).any(axis=1)
        # FCL for the triples the separating-axis tests left undecided
        undecided = (status == k.UNDECIDED) & ~hit[:, None, :]
        if stop_at_first:
            undecided &= ~hit.any(axis=1)[:, None, None]
        self.fcl_calls = 0
        if undecided.any():
            result = fcl.CollisionResult()
            for i, p, m in zip(*np.nonzero(undecided)):
                if hit[i, m] or (stop_at_first and hit[i].any()):
                    continue
                self.fcl_calls += 1
                if fcl.collide(hand.fcl_object(p, T_world_gripper[i]), self.fcl_objects[m], self._request, result):
                    hit[i, m] = True
        return hit
