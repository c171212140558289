"""Batched collision checks of a gripper's hand against posed meshes.

All grasps go through one Warp launch (:mod:`labels._hand_kernels`): a bounding-volume tree of each
scene mesh's triangles as broad phase, then exact float64 separating-axis tests: the hand piece's
bounding box against each triangle found and, for the hand's surface pieces, its triangles against the
triangle (through the piece's own tree). Whatever those tests cannot decide - within ``eps`` (1 micrometre) of touching,
or parallel triangles - goes to python-fcl, so every answer is FCL's:

- a surface piece (the ``"mesh"`` hand model) touches a mesh when one of its triangles touches one of the
  mesh's (FCL's mesh-vs-mesh test, BVH against BVH, as ACRONYM checks its grasps);
- a solid box (the ``"boxes"`` model, or :meth:`MeshCollider.collide_boxes`) touches a mesh when it
  touches one of its triangles (FCL's box-vs-mesh test; a box wholly inside a closed mesh does not).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import fcl
import numpy as np
import trimesh

from labels.gripper import Gripper, box_meshes

__all__ = ["MeshCollider", "bvh_model", "shared_bvh", "triangle_tree"]

#: Below this distance (m) from touching, FCL decides.
EPS = 1e-6
#: version of the hand arrays' disk cache entries (:func:`_hand_arrays`)
HAND_ARRAYS_VERSION = 1


def bvh_model(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    """An FCL BVH of ``mesh`` (vertices in the mesh frame)."""
    bvh = fcl.BVHModel()
    bvh.beginModel(len(mesh.vertices), len(mesh.faces))
    bvh.addSubModel(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))
    bvh.endModel()
    return bvh


#: FCL BVHs and Warp hands built by this stage, keyed by the content of the geometry they are built from (as
#: trimesh keys its own caches), so that the records that cross stages (assets, scenes, grippers) carry data only.
#: Bounded: the oldest entries go first.
_BVHS: dict = {}
_HANDS: dict = {}
_CACHE_ENTRIES = 256


def _remember(cache: dict, key, build):
    value = cache.get(key)
    if value is None:
        value = cache[key] = build()
        while len(cache) > _CACHE_ENTRIES:
            del cache[next(iter(cache))]
    return value


def shared_bvh(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    """The FCL BVH of ``mesh``, built once per mesh content (vertices and faces) in this process and shared by
    every caller; a mesh changed in place gets a new one."""
    return _remember(_BVHS, (hash(mesh), len(mesh.vertices), len(mesh.faces)), lambda: bvh_model(mesh))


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



def _cached_triangle_tree(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`triangle_tree` (default leaf size), built once per machine and mesh content
    (:func:`labels.diskcache.cached_arrays`, keyed by the vertices and faces), and read once per process
    (its arrays are read-only)."""
    from labels.diskcache import cached_arrays

    def build() -> dict[str, np.ndarray]:
        bounds, first, count, order = triangle_tree(mesh)
        return {"bounds": bounds, "first": first, "count": count, "order": order}

    t = cached_arrays("triangle_trees", 1, [mesh.vertices, mesh.faces], build, keep=True)  # read-only: shared
    return t["bounds"], t["first"], t["count"], t["order"]


def _tree_arrays(meshes: Sequence[trimesh.Trimesh]) -> dict[str, np.ndarray]:
    """The meshes' triangle trees in shared arrays (float64, mesh frames), as :mod:`labels.hand_status` names
    them (``tree_root``, ``tree_lo``, ...; :class:`labels._hand_kernels.Trees`)."""
    verts, faces, lo, hi, first, count, roots = [], [], [], [], [], [], []
    n_verts = n_faces = n_nodes = 0
    for mesh in meshes:
        if len(mesh.faces) == 0:  # touches nothing
            roots.append(-1)
            continue
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int32)
        bounds, fst, cnt, order = _cached_triangle_tree(mesh)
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
    if n_nodes == 0:  # no mesh has faces: one dummy node that no query reaches
        lo, hi, first, count = [np.zeros((1, 3))], [np.zeros((1, 3))], [np.zeros(1, np.int32)], [np.zeros(1, np.int32)]
        verts, faces = [np.zeros((1, 3))], [np.zeros((1, 3), np.int32)]
    return {
        "tree_root": np.asarray(roots, dtype=np.int32),
        "tree_lo": np.concatenate(lo), "tree_hi": np.concatenate(hi),
        "tree_first": np.concatenate(first).astype(np.int32), "tree_count": np.concatenate(count).astype(np.int32),
        "tree_verts": np.concatenate(verts), "tree_faces": np.concatenate(faces).astype(np.int32),
    }


def _face_planes(mesh: trimesh.Trimesh) -> np.ndarray:
    """``(F, 4)`` distinct face planes ``(n, d)`` of a convex mesh: unit outward ``n``, inside ``n . x <= d``.

    Ordered by the area of the faces on them, largest first, so that a separating plane is met early.
    """
    n = np.asarray(mesh.face_normals, dtype=np.float64)
    d = np.einsum("ij,ij->i", n, np.asarray(mesh.triangles, dtype=np.float64)[:, 0])
    planes = np.c_[n, d]
    _, first, group = np.unique(np.round(planes, 9), axis=0, return_index=True, return_inverse=True)
    area = np.bincount(group.reshape(-1), weights=mesh.area_faces, minlength=len(first))
    return planes[first[np.argsort(-area, kind="stable")]]


#: Cell size (m) of a convex piece's inside/outside grid.
GRID_CELL = 0.002


def _cell_grid(planes: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Inside/outside grid of the convex region ``n . x <= d`` of ``planes (F, 4)`` over ``[lo, hi]``.

    Returns the origin ``(3,)``, the cell size (m), ``(nx, ny, nz)`` int16 cells: -1 where every corner
    is deeper than ``EPS`` inside (the region is convex, so the whole cell is); for a cell with every corner
    farther than ``EPS`` beyond some plane, the index of the plane it is farthest beyond; else -2; and
    ``(nx, ny, nz)`` float ``max_k (n_k . x - d_k)`` at the cell centres. One cell of margin all round;
    no planes: one cell of -2 (distance 0).

    A plane's function ``n . x - d`` is linear, so over a cell (a cube of half-size ``h``) its largest and
    smallest values are its value at the centre plus and minus ``h * |n|_1``, at two opposite corners: one
    matrix product of the cell centres and the planes gives every cell's extremes, in blocks of cells (the
    same cells as evaluating the 8 corners plane by plane, 5 times faster on the Panda's palm).
    """
    if len(planes) == 0:
        return np.zeros(3), 1.0, np.full((1, 1, 1), -2, dtype=np.int16), np.zeros((1, 1, 1))
    origin = lo - GRID_CELL
    dims = np.ceil((hi + GRID_CELL - origin) / GRID_CELL).astype(int)
    axes = [origin[i] + GRID_CELL * np.arange(dims[i]) + GRID_CELL / 2 for i in range(3)]  # the cells' centres
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    normals_t, d = np.ascontiguousarray(planes[:, :3].T), planes[:, 3]
    reach = (GRID_CELL / 2) * np.abs(planes[:, :3]).sum(axis=1)  # (F,) how far each function moves in a cell
    cells = np.full(len(centres), -2, dtype=np.int16)
    sdf = np.empty(len(centres))
    block = max(64, min(8192, 2**22 // len(planes)))  # cells per block: at most about 32 MB per array
    spare = np.empty((block, len(planes)))
    for a in range(0, len(centres), block):
        at_centre = centres[a : a + block] @ normals_t
        at_centre -= d
        m = len(at_centre)
        sdf[a : a + m] = at_centre.max(axis=1)
        inside = np.add(at_centre, reach, out=spare[:m]).max(axis=1) < -EPS
        least = np.subtract(at_centre, reach, out=spare[:m])
        k = least.argmax(axis=1)  # the plane the cell lies farthest beyond (the first of equals)
        found = np.where(least[np.arange(m), k] > EPS, k, -2).astype(np.int16)
        found[inside] = -1
        cells[a : a + m] = found
    return origin, GRID_CELL, cells.reshape(tuple(dims)), sdf.reshape(tuple(dims))


def _min_width(vertices: np.ndarray, planes: np.ndarray) -> float:
    """The smallest width (m) of a convex body along its face normals (an upper bound of its true minimum
    width, so a body whose every width exceeds it cannot fit inside)."""
    proj = np.asarray(vertices, dtype=np.float64) @ planes[:, :3].T
    return float((proj.max(axis=0) - proj.min(axis=0)).min())


#: :func:`_body_width` by (id, data hash) of the mesh: scenes reuse their assets' meshes, so each is
#: measured once per process (at most this many kept)
_BODY_WIDTHS: dict[tuple[int, int], float] = {}
_BODY_WIDTHS_MAX = 1024


def _cached_body_width(mesh: trimesh.Trimesh) -> float:
    """:func:`_body_width`, once per mesh and content (trimesh's hash changes when the data does) in this
    process, and once per machine on disk (:func:`labels.diskcache.cached_arrays`)."""
    key = (id(mesh), hash(mesh))
    if key not in _BODY_WIDTHS:
        if len(_BODY_WIDTHS) >= _BODY_WIDTHS_MAX:
            _BODY_WIDTHS.clear()
        from labels.diskcache import cached_arrays

        inputs = [mesh.vertices, mesh.faces]
        _BODY_WIDTHS[key] = float(cached_arrays("body_widths", 1, inputs, lambda: {"width": np.float64(_body_width(mesh))})["width"])
    return _BODY_WIDTHS[key]


def _body_width(mesh: trimesh.Trimesh) -> float:
    """A width (m) below which none of the mesh's bodies fits: twice the radius of the largest ball inside
    the convex hull of its thinnest closed body, scaled down by 0.1 %; 0 if a body is not closed.

    A body is closed and connected, so if it has a point deep inside a convex piece that it cannot fit
    in, its surface crosses the piece's surface.
    """
    from scipy.optimize import linprog

    if len(mesh.faces) == 0:
        return 0.0
    widths = []
    for body in mesh.split(only_watertight=False):
        if not body.is_watertight:
            return 0.0
        hull = body.convex_hull
        n = hull.face_normals
        d = np.einsum("ij,ij->i", n, hull.triangles[:, 0])
        # the Chebyshev centre: maximise r with n . c + r <= d
        res = linprog([0, 0, 0, -1], A_ub=np.c_[n, np.ones(len(n))], b_ub=d, bounds=[(None, None)] * 3 + [(0, None)])
        if not res.success:
            return 0.0
        widths.append(2 * res.x[3])
    return 0.999 * min(widths)


def _inner_box(planes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box inside the convex region ``n . x <= d`` of ``planes (F, 4)``: centre, half-sizes.

    Centred in the region's bounding box; the region's bounding box scaled down until every corner is
    inside, then each axis grown in turn as far as the planes allow (``sum_i |n_i| h_i <= d - n . c``),
    and shrunk by 0.1 % for safety. Zero half-sizes when the centre is not inside.
    """
    from scipy.optimize import linprog

    n, d = planes[:, :3], planes[:, 3]
    lo, hi = np.zeros(3), np.zeros(3)
    for i in range(3):  # the region's bounds
        e = np.eye(3)[i]
        lo[i] = linprog(e, A_ub=n, b_ub=d, bounds=[(None, None)] * 3).fun
        hi[i] = -linprog(-e, A_ub=n, b_ub=d, bounds=[(None, None)] * 3).fun
    c = (lo + hi) / 2
    slack = d - n @ c
    if (slack <= 0).any():
        return c, np.zeros(3)
    a = np.abs(n)
    h = (hi - lo) / 2 * np.min(slack / (a @ ((hi - lo) / 2)))
    for _ in range(3):
        for i in np.argsort(lo - hi):  # the longest axis first
            rest = slack - a @ h + a[:, i] * h[i]
            room = rest[a[:, i] > 1e-12] / a[a[:, i] > 1e-12, i]
            h[i] = max(0.0, min(room.min() if len(room) else h[i], (hi[i] - lo[i]) / 2))
    return c, h * 0.999


def _piece_tables(piece: trimesh.Trimesh, planes: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> dict[str, np.ndarray]:
    """A hand piece's precomputed tables: the smallest width (:func:`_min_width`), the inner box
    (:func:`_inner_box`) and the inside/outside grid (:func:`_cell_grid`), built once per machine and geometry
    (:func:`labels.diskcache.cached_arrays`, keyed by the piece's planes, vertices and bounds)."""
    from labels.diskcache import cached_arrays

    def build() -> dict[str, np.ndarray]:
        c, h = _inner_box(planes) if len(planes) else (np.zeros(3), np.zeros(3))
        origin, cell, grid, sdf = _cell_grid(planes, lo, hi)
        return {
            "max_fit_width": np.float64(_min_width(piece.vertices, planes) if len(planes) else 0.0),
            "inner_centre": c, "inner_half": h,
            "grid_origin": origin, "grid_cell": np.float64(cell), "grid": grid, "sdf": sdf,
        }

    inputs = [planes, piece.vertices, lo, hi, GRID_CELL, EPS]
    return cached_arrays("hand_pieces", 1, inputs, build)


def _pieces_key(pieces: Sequence[trimesh.Trimesh], solid: bool) -> list:
    """The inputs a hand's arrays are keyed by on disk when it is given by its pieces: every piece's vertices
    and faces."""
    inputs: list = [float(solid), len(pieces), GRID_CELL, EPS]
    for p in pieces:
        inputs += [p.vertices, p.faces]
    return inputs


def _gripper_key(gripper: Gripper, opening: float) -> list:
    """The inputs a gripper's hand arrays are keyed by on disk: the gripper's fields and the opening, from
    which its pieces follow (:meth:`Gripper.collision_pieces`), so that the key needs no pieces built."""
    return [np.frombuffer(b"gripper", dtype=np.uint8), *gripper.content(), opening, GRID_CELL, EPS]


def _hand_arrays(pieces: Sequence[trimesh.Trimesh], solid: bool, inputs: list) -> dict[str, np.ndarray]:
    """A hand's kernel input (:mod:`labels.hand_status`'s names): its pieces' boxes, a ball around them, their
    triangle trees, face planes and per-piece tables (:func:`_piece_tables`); built once per machine and hand
    geometry (:func:`labels.diskcache.cached_arrays`, one entry keyed by ``inputs``: :func:`_pieces_key` or
    :func:`_gripper_key`), so a command reads one file for it instead of one per piece and table."""
    from labels.diskcache import cached_arrays

    def build() -> dict[str, np.ndarray]:
        lo = np.array([p.bounds[0] for p in pieces], dtype=np.float64)
        hi = np.array([p.bounds[1] for p in pieces], dtype=np.float64)
        centres, halves = (lo + hi) / 2, (hi - lo) / 2
        # a ball around the whole hand (the centre of its bounds, out to the farthest box corner)
        c = (lo.min(axis=0) + hi.max(axis=0)) / 2
        r = float(np.max(np.linalg.norm(np.abs(centres - c) + halves, axis=1)))
        a = {"solid": np.full(len(pieces), int(solid), dtype=np.int32), "centre": centres, "half": halves,
             "sphere": np.array([*c, r * (1 + 1e-9) + 1e-9])}
        a.update(_tree_arrays([trimesh.Trimesh() if solid else p for p in pieces]))
        planes = [np.zeros((0, 4)) if solid or not p.is_convex else _face_planes(p) for p in pieces]
        counts = np.array([len(q) for q in planes], dtype=np.int32)
        a["plane_count"] = counts
        a["plane_first"] = np.r_[0, np.cumsum(counts)[:-1]].astype(np.int32)
        a["planes"] = np.concatenate(planes) if counts.sum() else np.zeros((1, 4))
        tables = [_piece_tables(p, q, lo_, hi_) for p, q, lo_, hi_ in zip(pieces, planes, lo, hi)]
        a["max_fit_width"] = np.array([float(t["max_fit_width"]) for t in tables])
        a["inner_centre"] = np.array([t["inner_centre"] for t in tables])
        a["inner_half"] = np.array([t["inner_half"] for t in tables])
        a["grid_origin"] = np.array([t["grid_origin"] for t in tables])
        a["grid_cell"] = np.array([float(t["grid_cell"]) for t in tables])
        a["grid_dims"] = np.array([t["grid"].shape for t in tables], dtype=np.int32)
        sizes = np.array([t["grid"].size for t in tables])
        a["grid_offset"] = np.r_[0, np.cumsum(sizes)[:-1]].astype(np.int32)
        a["grid"] = np.concatenate([t["grid"].reshape(-1) for t in tables]).astype(np.int16)
        a["sdf"] = np.concatenate([t["sdf"].reshape(-1) for t in tables]).astype(np.float32)
        return a

    return cached_arrays("hand_arrays", HAND_ARRAYS_VERSION, inputs, build)


class _Hand:
    """A hand as kernel input: P pieces (solid boxes or closed surfaces), gripper frame, and their FCL shapes.

    ``arrays`` holds the kernel's input as NumPy arrays (:mod:`labels.hand_status`), so that building it needs
    no Warp; the Warp struct is made from them on first use per device (:meth:`struct`). The pieces and the
    arrays are made on first use: a culling worker that read the arrays from the disk cache itself
    (:attr:`cache_file`) needs neither here, unless FCL has tests to decide.

    Args:
        pieces: the pieces, or a function that makes them.
        solid: the pieces are solid boxes (else closed surfaces).
        key: identifies the hand's geometry (a culling worker keeps its struct under it).
        inputs: what the arrays are keyed by on disk (:func:`_pieces_key`, :func:`_gripper_key`).
    """

    def __init__(self, pieces, solid: bool, key, inputs: list | None = None) -> None:
        self._pieces = pieces
        self.solid = solid
        self.key = key
        self._inputs = inputs
        self._arrays: dict | None = None
        self._structs: dict = {}
        self._fcl: list | None = None

    @property
    def pieces(self) -> list[trimesh.Trimesh]:
        if callable(self._pieces):
            self._pieces = list(self._pieces())
        return self._pieces

    @property
    def arrays(self) -> dict[str, np.ndarray]:
        if self._arrays is None:
            if self._inputs is None:
                self._inputs = _pieces_key(self.pieces, self.solid)
            self._arrays = _hand_arrays(self.pieces, self.solid, self._inputs)
        return self._arrays

    @property
    def cache_file(self) -> str | None:
        """The disk cache's file of :attr:`arrays` where it exists (a worker may read it instead of being sent
        them), else None."""
        from labels.diskcache import cache_path

        if self._inputs is None:
            return None
        path = cache_path("hand_arrays", HAND_ARRAYS_VERSION, self._inputs)
        return str(path) if path is not None and path.is_file() else None

    def struct(self, device: str):
        """The kernel's :class:`labels._hand_kernels.HandPieces` on ``device`` (built once)."""
        if device not in self._structs:
            from labels.hand_status import hand_struct

            self._structs[device] = hand_struct(self.arrays, device)
        return self._structs[device]

    def fcl_object(self, k: int, T_world_gripper: np.ndarray) -> fcl.CollisionObject:
        """Piece ``k`` at ``T_world_gripper`` as an FCL object (a box, or a BVH of its surface)."""
        if self._fcl is None:
            self._fcl = [fcl.Box(*(2 * h)) for h in self.arrays["half"]] if self.solid else [bvh_model(p) for p in self.pieces]
        R, t = T_world_gripper[:3, :3], T_world_gripper[:3, 3]
        if self.solid:
            return fcl.CollisionObject(self._fcl[k], fcl.Transform(R, R @ self.arrays["centre"][k] + t))
        return fcl.CollisionObject(self._fcl[k], fcl.Transform(R, t))


def gripper_hand(gripper: Gripper, opening: float | None = None) -> _Hand:
    """The hand of ``gripper`` at ``opening`` (default fully open) with its collision model, made once per
    gripper content and opening in this process; its pieces and arrays are made when first needed."""
    w = gripper.max_aperture if opening is None else float(opening)
    inputs = _gripper_key(gripper, w)
    from labels.diskcache import content_digest

    key = ("gripper", content_digest("hand_arrays", HAND_ARRAYS_VERSION, inputs))
    return _remember(_HANDS, key, lambda: _Hand(lambda: gripper.collision_pieces(w), gripper.collision == "boxes", key, inputs))


def distinct_meshes(meshes: Sequence[trimesh.Trimesh]) -> tuple[list[trimesh.Trimesh], list[int]]:
    """The distinct mesh objects of ``meshes`` (the same object given twice counts once, in first-seen order)
    and, per given mesh, its index among them."""
    first: dict[int, int] = {}
    distinct, index = [], []
    for mesh in meshes:
        if id(mesh) not in first:
            first[id(mesh)] = len(distinct)
            distinct.append(mesh)
        index.append(first[id(mesh)])
    return distinct, index


class MeshCollider:
    """Collision geometry of M posed meshes, for many gripper queries.

    Args:
        meshes: M meshes, each in its own frame (m). The same mesh object given twice is stored once.
        poses: M ``(4, 4)`` poses ``T_world_mesh``.
        bvhs: optional prebuilt FCL BVHs (one per mesh, e.g. cached per asset), so that nothing is rebuilt.
        device: the Warp device of the batched test (``"cpu"``, ``"cuda"``, ``"cuda:0"``); the answers
            are the same on every device.
        threads: CPU launches split the grasps over this many threads (default: ``OMP_NUM_THREADS`` where
            set, as in scenegen's worker processes, else the CPU count; at most 8).
        status_by: where the kernel runs, if not here: an object with :meth:`labels.cull_worker.CullWorker.status`'s
            signature (a culling worker). It gets the hand's and the scene's arrays and returns the kernel's
            answer, or None where it cannot (then the kernel runs here); FCL's part stays here.
    """

    _tokens = 0

    def __init__(
        self,
        meshes: Sequence[trimesh.Trimesh],
        poses: Sequence[np.ndarray] | np.ndarray,
        *,
        bvhs: Sequence[fcl.BVHModel] | None = None,
        device: str = "cpu",
        threads: int | None = None,
        status_by=None,
    ) -> None:
        from labels.hand_status import default_threads

        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        if len(poses) != len(meshes):
            raise ValueError(f"{len(meshes)} meshes but {len(poses)} poses")
        if not np.isfinite(poses).all():
            raise ValueError(f"mesh poses {np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2))).tolist()} are not finite")
        self.poses = poses
        self.device = device
        self.threads = default_threads() if threads is None else max(1, int(threads))
        self.status_by = status_by
        self._meshes = list(meshes)
        self._bvhs = None if bvhs is None else list(bvhs)
        self._objects: list[fcl.CollisionObject] | None = None
        self._scene = None
        self._scene_structs: dict = {}
        MeshCollider._tokens += 1
        #: identifies this collider's scene (a culling worker keeps its struct under it)
        self._token = (os.getpid(), MeshCollider._tokens)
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
            bvhs = self._bvhs or [shared_bvh(m) for m in self._meshes]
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
        return self._collide(self._box_hand(boxes), T_world_gripper, exclude, stop_at_first=False)

    def _box_hand(self, boxes: np.ndarray) -> _Hand:
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 3)
        key = ("boxes", boxes.tobytes())
        if key not in self._hands:
            self._hands[key] = _Hand(box_meshes(boxes), True, key)
        return self._hands[key]

    def _hand_of(self, gripper: Gripper, opening: float | None) -> _Hand:
        return gripper_hand(gripper, opening)

    def _scene_arrays(self) -> dict[str, np.ndarray]:
        """The kernel's scene input as NumPy arrays (:mod:`labels.hand_status`): the meshes' trees (one per
        distinct mesh object), ``(M, 4, 4)`` inverse poses, world bounds and body widths; built once."""
        if self._scene is None:
            distinct, index = distinct_meshes(self._meshes)
            a = _tree_arrays(distinct)
            a["tree_root"] = a["tree_root"][index]
            # world-frame bounds of each posed mesh (from its vertices; zeros for a mesh without faces)
            lo, hi = np.zeros((len(self), 3)), np.zeros((len(self), 3))
            for k, (mesh, pose) in enumerate(zip(self._meshes, self.poses)):
                if len(mesh.faces):
                    v = np.asarray(mesh.vertices, dtype=np.float64) @ pose[:3, :3].T + pose[:3, 3]
                    lo[k], hi[k] = v.min(axis=0), v.max(axis=0)
            widths = {id(mesh): _cached_body_width(mesh) for mesh in distinct}
            a.update(T_mesh_world=np.linalg.inv(self.poses), world_lo=lo, world_hi=hi,
                     body_width=np.array([widths[id(m)] for m in self._meshes], dtype=np.float64))
            self._scene = a
        return self._scene

    def _collide(self, hand: _Hand, T_world_gripper, exclude, *, stop_at_first: bool) -> np.ndarray:
        from labels import hand_answers as k  # the answers' values; Warp is imported only where the kernel runs here

        T_world_gripper = np.ascontiguousarray(np.asarray(T_world_gripper, dtype=np.float64).reshape(-1, 4, 4))
        n = len(T_world_gripper)
        exclude = np.full(n, -1, dtype=np.int64) if exclude is None else np.asarray(exclude, dtype=np.int64).reshape(n)
        if n == 0 or len(self) == 0:
            return np.zeros((n, len(self)), dtype=bool)
        bad = ~np.isfinite(T_world_gripper).all(axis=(1, 2))
        if bad.any():
            raise ValueError(f"{int(bad.sum())} gripper poses are not finite (first: index {int(np.flatnonzero(bad)[0])})")
        status = self._status(hand, T_world_gripper, exclude, stop_at_first)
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

    def _status(self, hand: _Hand, T_world_gripper: np.ndarray, exclude: np.ndarray, stop_at_first: bool) -> np.ndarray:
        """``(N, P, M)`` int8 from the kernel: SEPARATED / OVERLAP / UNDECIDED per (grasp, piece, mesh), from
        ``status_by`` where it answers, else from a launch here."""
        if self.status_by is not None:
            got = self.status_by.status(hand, self._token, self._scene_arrays(), T_world_gripper,
                                        exclude, eps=EPS, stop_at_first=stop_at_first)
            if got is not None:
                return got
        from labels.hand_status import launch_status, scene_struct

        if self._scene_structs.get(self.device) is None:
            self._scene_structs[self.device] = scene_struct(self._scene_arrays(), self.device)
        return launch_status(
            hand.struct(self.device), hand.arrays["sphere"], self._scene_structs[self.device],
            T_world_gripper, exclude, eps=EPS, stop_at_first=stop_at_first, device=self.device, threads=self.threads,
        )
