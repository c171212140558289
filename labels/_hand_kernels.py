"""Warp kernels of the batched hand-vs-mesh collision test (:class:`labels.MeshCollider`).

One thread per grasp tests each piece of the hand against each scene mesh:

1. broad phase: Warp's own BVH of the scene mesh (``wp.mesh_query_aabb``) with the piece's bounding box
   (an oriented box in the gripper frame, queried as its axis-aligned bound in the mesh frame, padded
   for the BVH's float32 bounds);
2. the oriented box against each triangle found (separating axes, float64);
3. for a surface piece (a closed mesh, FCL's mesh-vs-mesh semantics: two meshes collide when two of
   their triangles intersect), the piece's own Warp BVH with the triangle's bounds, then an exact
   triangle-triangle separating-axis test (float64) with the piece's triangles found. A solid piece (a
   box, FCL's box-vs-mesh semantics) stops at step 2.

Every test classifies as SEPARATED (a gap above ``eps`` on some axis), OVERLAP (an overlap deeper than
``eps`` on every axis) or UNDECIDED (within ``eps`` of touching, or parallel triangles whose in-plane
separation the 11 axes do not see); the host asks FCL about the undecided (grasp, piece, mesh) triples,
so every answer is FCL's.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})  # no gradients needed: compiles faster

SEPARATED = 0
OVERLAP = 1
UNDECIDED = 2


@wp.struct
class SceneMeshes:
    """The scene's M meshes. ``bvh[m]`` is a ``wp.Mesh`` id in mesh m's frame (0: a mesh with no faces);
    ``faces`` index ``verts`` globally and mesh m's faces start at ``face_offset[m]``; ``pad`` (m) widens
    every query for the float32 bounds of Warp's BVH."""

    bvh: wp.array(dtype=wp.uint64)
    T_mesh_world: wp.array(dtype=wp.mat44d)
    face_offset: wp.array(dtype=wp.int32)
    verts: wp.array(dtype=wp.vec3d)
    faces: wp.array(dtype=wp.vec3i)
    pad: wp.float64


@wp.struct
class HandPieces:
    """The hand's P pieces in the gripper frame: each with its bounding box (``centre``, ``half``) and,
    unless ``solid[p]`` (the box itself is the piece), a closed surface: ``bvh[p]`` a ``wp.Mesh`` id with
    faces from ``face_offset[p]`` into the global ``faces``/``verts``."""

    solid: wp.array(dtype=wp.int32)
    centre: wp.array(dtype=wp.vec3d)
    half: wp.array(dtype=wp.vec3d)
    bvh: wp.array(dtype=wp.uint64)
    face_offset: wp.array(dtype=wp.int32)
    verts: wp.array(dtype=wp.vec3d)
    faces: wp.array(dtype=wp.vec3i)
    pad: wp.float64


@wp.func
def _axis_gap(a: wp.vec3d, v0: wp.vec3d, v1: wp.vec3d, v2: wp.vec3d, h: wp.vec3d) -> wp.float64:
    """Gap (m, < 0 for overlap) between the triangle and the centred box ``|x_k| <= h_k`` along axis ``a``.

    Returns a large negative value for a degenerate (near-zero) axis, which then decides nothing.
    """
    length = wp.length(a)
    if length < wp.float64(1.0e-12):
        return wp.float64(-1.0e30)
    p0 = wp.dot(a, v0)
    p1 = wp.dot(a, v1)
    p2 = wp.dot(a, v2)
    r = h[0] * wp.abs(a[0]) + h[1] * wp.abs(a[1]) + h[2] * wp.abs(a[2])
    lo = wp.min(p0, wp.min(p1, p2))
    hi = wp.max(p0, wp.max(p1, p2))
    return wp.max(lo - r, -r - hi) / length


@wp.func
def box_triangle(v0: wp.vec3d, v1: wp.vec3d, v2: wp.vec3d, h: wp.vec3d, eps: wp.float64) -> int:
    """SEPARATED, OVERLAP or UNDECIDED for a triangle (box frame) against the centred box of half-sizes ``h``."""
    worst = wp.float64(-1.0e30)
    # the box's face axes: the triangle's bounding box against the box
    for k in range(3):
        lo = wp.min(v0[k], wp.min(v1[k], v2[k]))
        hi = wp.max(v0[k], wp.max(v1[k], v2[k]))
        g = wp.max(lo - h[k], -h[k] - hi)
        if g > eps:
            return SEPARATED
        worst = wp.max(worst, g)
    e0 = v1 - v0
    e1 = v2 - v1
    e2 = v0 - v2
    n = wp.cross(e0, e1)
    if wp.length(n) > wp.float64(1.0e-18):
        g = _axis_gap(n, v0, v1, v2, h)
        if g > eps:
            return SEPARATED
        worst = wp.max(worst, g)
    edges = wp.matrix_from_rows(e0, e1, e2)
    for k in range(3):
        u = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
        u[k] = wp.float64(1.0)
        for j in range(3):
            g = _axis_gap(wp.cross(u, edges[j]), v0, v1, v2, h)
            if g > eps:
                return SEPARATED
            worst = wp.max(worst, g)
    if worst < -eps:
        return OVERLAP
    return UNDECIDED


@wp.func
def _tri_gap(
    axis: wp.vec3d, a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d
) -> wp.float64:
    """Gap (m, < 0 for overlap) between the projections of two triangles on ``axis`` (any length > 0)."""
    pa0 = wp.dot(axis, a0)
    pa1 = wp.dot(axis, a1)
    pa2 = wp.dot(axis, a2)
    pb0 = wp.dot(axis, b0)
    pb1 = wp.dot(axis, b1)
    pb2 = wp.dot(axis, b2)
    a_lo = wp.min(pa0, wp.min(pa1, pa2))
    a_hi = wp.max(pa0, wp.max(pa1, pa2))
    b_lo = wp.min(pb0, wp.min(pb1, pb2))
    b_hi = wp.max(pb0, wp.max(pb1, pb2))
    return wp.max(b_lo - a_hi, a_lo - b_hi) / wp.length(axis)


@wp.func
def triangle_triangle(
    a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d, eps: wp.float64
) -> int:
    """SEPARATED, OVERLAP or UNDECIDED for two triangles (same frame, m).

    Separating axes: both normals and the 9 edge-edge cross products, complete for triangles in
    non-parallel planes. Parallel (or degenerate) triangles that no axis separates are UNDECIDED.
    An axis shorter than 1e-8 of its edges' product decides nothing (its normalised gap is not reliable).
    """
    ea0 = a1 - a0
    ea1 = a2 - a1
    ea2 = a0 - a2
    eb0 = b1 - b0
    eb1 = b2 - b1
    eb2 = b0 - b2
    na = wp.cross(ea0, ea1)
    nb = wp.cross(eb0, eb1)
    la = wp.length(na)
    lb = wp.length(nb)
    worst = wp.float64(-1.0e30)
    tiny = wp.float64(1.0e-8)
    decided = True
    if la > tiny * wp.length(ea0) * wp.length(ea1):
        g = _tri_gap(na, a0, a1, a2, b0, b1, b2)
        if g > eps:
            return SEPARATED
        worst = wp.max(worst, g)
    else:
        decided = False
    if lb > tiny * wp.length(eb0) * wp.length(eb1):
        g = _tri_gap(nb, a0, a1, a2, b0, b1, b2)
        if g > eps:
            return SEPARATED
        worst = wp.max(worst, g)
    else:
        decided = False
    if wp.length(wp.cross(na, nb)) <= tiny * la * lb:
        decided = False  # parallel planes: the in-plane axes would be needed
    ea = wp.matrix_from_rows(ea0, ea1, ea2)
    eb = wp.matrix_from_rows(eb0, eb1, eb2)
    for i in range(3):
        for j in range(3):
            axis = wp.cross(ea[i], eb[j])
            if wp.length(axis) > tiny * wp.length(ea[i]) * wp.length(eb[j]):
                g = _tri_gap(axis, a0, a1, a2, b0, b1, b2)
                if g > eps:
                    return SEPARATED
                worst = wp.max(worst, g)
            else:
                # parallel edges: this axis is missing from the set
                decided = False
    if decided and worst < -eps:
        return OVERLAP
    return UNDECIDED


@wp.func
def _lower32(v: wp.vec3d, pad: wp.float64) -> wp.vec3f:
    return wp.vec3f(wp.float32(v[0] - pad), wp.float32(v[1] - pad), wp.float32(v[2] - pad))


@wp.func
def _upper32(v: wp.vec3d, pad: wp.float64) -> wp.vec3f:
    return wp.vec3f(wp.float32(v[0] + pad), wp.float32(v[1] + pad), wp.float32(v[2] + pad))


@wp.func
def triangle_vs_surface(hand: HandPieces, p: int, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, eps: wp.float64) -> int:
    """A triangle (gripper frame) against the surface of hand piece ``p``: the worst of its triangle pairs."""
    lo = wp.min(a, wp.min(b, c))
    hi = wp.max(a, wp.max(b, c))
    query = wp.mesh_query_aabb(hand.bvh[p], _lower32(lo, hand.pad), _upper32(hi, hand.pad))
    f = int(0)
    result = int(SEPARATED)
    first = hand.face_offset[p]
    while wp.mesh_query_aabb_next(query, f):
        tri = hand.faces[first + f]
        r = triangle_triangle(a, b, c, hand.verts[tri[0]], hand.verts[tri[1]], hand.verts[tri[2]], eps)
        if r == OVERLAP:
            return OVERLAP
        if r == UNDECIDED:
            result = UNDECIDED
    return result


@wp.func
def piece_vs_mesh(
    hand: HandPieces, p: int, scene: SceneMeshes, m: int, R: wp.mat33d, t: wp.vec3d, eps: wp.float64
) -> int:
    """Hand piece ``p`` against scene mesh ``m``; ``R``, ``t``: the gripper pose in mesh m's frame."""
    h = hand.half[p]
    hc = hand.centre[p]
    c = R * hc + t
    ext = wp.vec3d(
        h[0] * wp.abs(R[0, 0]) + h[1] * wp.abs(R[0, 1]) + h[2] * wp.abs(R[0, 2]),
        h[0] * wp.abs(R[1, 0]) + h[1] * wp.abs(R[1, 1]) + h[2] * wp.abs(R[1, 2]),
        h[0] * wp.abs(R[2, 0]) + h[1] * wp.abs(R[2, 1]) + h[2] * wp.abs(R[2, 2]),
    )
    pad = scene.pad + eps
    query = wp.mesh_query_aabb(scene.bvh[m], _lower32(c - ext, pad), _upper32(c + ext, pad))
    Rt = wp.transpose(R)
    first = scene.face_offset[m]
    solid = hand.solid[p] != 0
    result = int(SEPARATED)
    f = int(0)
    while wp.mesh_query_aabb_next(query, f):
        tri = scene.faces[first + f]
        # the triangle in the gripper frame
        a = Rt * (scene.verts[tri[0]] - t)
        b = Rt * (scene.verts[tri[1]] - t)
        d = Rt * (scene.verts[tri[2]] - t)
        r = box_triangle(a - hc, b - hc, d - hc, h, eps)
        if r == SEPARATED:
            continue
        if not solid:
            r = triangle_vs_surface(hand, p, a, b, d, eps)
        if r == OVERLAP:
            return OVERLAP
        if r == UNDECIDED:
            result = UNDECIDED
    return result


@wp.kernel
def hand_vs_meshes(
    T_world_gripper: wp.array(dtype=wp.mat44d),
    exclude: wp.array(dtype=wp.int32),
    hand: HandPieces,
    scene: SceneMeshes,
    eps: wp.float64,
    stop_at_first: int,
    status: wp.array3d(dtype=wp.int8),
):
    """Per grasp n, ``status[n, p, m]``: OVERLAP if hand piece p touches mesh m, UNDECIDED if within eps.

    Shapes: ``T_world_gripper`` (N,), ``exclude`` (N,) (a mesh index to skip, -1 none), ``status``
    (N, P, M), zero-initialised. With ``stop_at_first`` a grasp stops at its first overlap.
    """
    n = wp.tid()
    Tg = T_world_gripper[n]
    for m in range(scene.bvh.shape[0]):
        if exclude[n] == m or scene.bvh[m] == wp.uint64(0):
            continue
        T = scene.T_mesh_world[m] * Tg
        R = wp.mat33d(T[0, 0], T[0, 1], T[0, 2], T[1, 0], T[1, 1], T[1, 2], T[2, 0], T[2, 1], T[2, 2])
        t = wp.vec3d(T[0, 3], T[1, 3], T[2, 3])
        for p in range(hand.solid.shape[0]):
            r = piece_vs_mesh(hand, p, scene, m, R, t, eps)
            status[n, p, m] = wp.int8(r)
            if r == OVERLAP:
                if stop_at_first != 0:
                    return
                break
