"""Warp kernels of the batched box-vs-mesh test (:class:`labels.MeshCollider`).

One thread per grasp: each of its gripper boxes against each mesh, as
broad phase down a bounding-volume tree of the mesh's triangles (axis-aligned node boxes, mesh frame;
each tested against the oriented gripper box on the 6 face axes of both), then a separating-axis test of
the box against each triangle of the leaves reached (13 axes: 3 box faces, the triangle normal, 9 edge
cross products), all in float64.

A triangle is *separated* when some axis shows a gap above ``eps`` (m), *overlapping* when every axis
shows an overlap deeper than ``eps``, and *undecided* otherwise (within ``eps`` of touching). The host
side asks FCL about undecided triples only, so the answer is FCL's on every triple.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})  # no gradients needed: compiles faster

SEPARATED = 0
OVERLAP = 1
UNDECIDED = 2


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
def box_node_apart(
    c: wp.vec3d, R: wp.mat33d, h: wp.vec3d, ext: wp.vec3d, lo: wp.vec3d, hi: wp.vec3d, eps: wp.float64
) -> bool:
    """True if the oriented box (centre ``c``, rotation ``R`` box-to-mesh, half-sizes ``h``, axis-aligned
    half-extent ``ext``) is farther than ``eps`` from the axis-aligned node box ``[lo, hi]`` on one of the
    6 face axes (a sufficient condition for separation)."""
    cl = (lo + hi) * wp.float64(0.5)
    el = (hi - lo) * wp.float64(0.5)
    d = cl - c
    for i in range(3):
        if wp.abs(d[i]) > el[i] + ext[i] + eps:
            return True
    for j in range(3):
        dj = d[0] * R[0, j] + d[1] * R[1, j] + d[2] * R[2, j]
        rj = el[0] * wp.abs(R[0, j]) + el[1] * wp.abs(R[1, j]) + el[2] * wp.abs(R[2, j])
        if wp.abs(dj) > h[j] + rj + eps:
            return True
    return False


@wp.kernel
def boxes_vs_meshes(
    T_world_gripper: wp.array(dtype=wp.mat44d),
    exclude: wp.array(dtype=wp.int32),
    box_centre: wp.array(dtype=wp.vec3d),
    box_half: wp.array(dtype=wp.vec3d),
    T_mesh_world: wp.array(dtype=wp.mat44d),
    root: wp.array(dtype=wp.int32),
    node_lo: wp.array(dtype=wp.vec3d),
    node_hi: wp.array(dtype=wp.vec3d),
    node_first: wp.array(dtype=wp.int32),
    node_count: wp.array(dtype=wp.int32),
    verts: wp.array(dtype=wp.vec3d),
    faces: wp.array(dtype=wp.vec3i),
    eps: wp.float64,
    stop_at_first: int,
    status: wp.array3d(dtype=wp.int8),
):
    """Per grasp n, ``status[n, b, m]``: OVERLAP if box b touches mesh m, UNDECIDED if within eps, else 0.

    Shapes: ``T_world_gripper`` (N,), ``exclude`` (N,) (mesh index to skip, -1 none), boxes (B,) in the
    gripper frame, meshes (M,) with ``root[m]`` the root node of mesh m's tree (-1: no faces). Nodes: bounds, and either
    ``node_count = 0`` with children ``node_first`` and ``node_first + 1``, or a leaf of ``node_count``
    faces from ``node_first`` (``faces`` index ``verts`` globally). With ``stop_at_first`` a grasp stops at
    its first overlap.
    """
    n = wp.tid()
    Tg = T_world_gripper[n]
    for m in range(root.shape[0]):
        if exclude[n] == m or root[m] < 0:
            continue
        T = T_mesh_world[m] * Tg
        R = wp.mat33d(T[0, 0], T[0, 1], T[0, 2], T[1, 0], T[1, 1], T[1, 2], T[2, 0], T[2, 1], T[2, 2])
        t = wp.vec3d(T[0, 3], T[1, 3], T[2, 3])
        Rt = wp.transpose(R)
        for b in range(box_centre.shape[0]):
            h = box_half[b]
            c = R * box_centre[b] + t
            ext = wp.vec3d(
                h[0] * wp.abs(R[0, 0]) + h[1] * wp.abs(R[0, 1]) + h[2] * wp.abs(R[0, 2]),
                h[0] * wp.abs(R[1, 0]) + h[1] * wp.abs(R[1, 1]) + h[2] * wp.abs(R[1, 2]),
                h[0] * wp.abs(R[2, 0]) + h[1] * wp.abs(R[2, 1]) + h[2] * wp.abs(R[2, 2]),
            )
            result = int(SEPARATED)
            stack = wp.vector(length=64, dtype=wp.int32)
            stack[0] = root[m]
            sp = int(1)
            while sp > 0:
                sp -= 1
                node = stack[sp]
                if box_node_apart(c, R, h, ext, node_lo[node], node_hi[node], eps):
                    continue
                count = node_count[node]
                first = node_first[node]
                if count == 0:
                    stack[sp] = first
                    stack[sp + 1] = first + 1
                    sp += 2
                    continue
                for f_i in range(first, first + count):
                    f = faces[f_i]
                    r = box_triangle(Rt * (verts[f[0]] - c), Rt * (verts[f[1]] - c), Rt * (verts[f[2]] - c), h, eps)
                    if r == OVERLAP:
                        result = OVERLAP
                        break
                    if r == UNDECIDED:
                        result = UNDECIDED
                if result == OVERLAP:
                    break
            status[n, b, m] = wp.int8(result)
            if result == OVERLAP:
                if stop_at_first != 0:
                    return
                break
