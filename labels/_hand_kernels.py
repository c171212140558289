"""Warp kernels of the batched hand-vs-mesh collision test (:class:`labels.MeshCollider`).

One thread per grasp tests each piece of the hand against each scene mesh, the meshes that a ball around
the hand reaches, nearest first (a colliding grasp usually stops at its first):

1. broad phase: a bounding-volume tree of the scene mesh's triangles (float64 axis-aligned node boxes in
   the mesh frame, :func:`labels.collide.triangle_tree`), each node tested against the piece's bounding
   box (an oriented box in the gripper frame) on the 6 face axes of both; for a convex piece, a node
   wholly inside or outside it by its distance grid is pruned too;
2. a solid piece (a box, FCL's box-vs-mesh semantics): the box against each triangle of the leaves
   reached (separating axes, float64);
3. a surface piece (a closed mesh, FCL's mesh-vs-mesh semantics: two meshes collide when two of their
   triangles intersect): for a convex piece, the triangle's vertices by the piece's inside/outside grid
   and face planes first (apart, crossing, or undecided); then the piece's own tree with the triangle's
   bounds and an exact triangle-triangle separating-axis test (float64) with the piece's triangles found.
   A mesh too thick to fit inside the piece crosses its surface once one of its points is deep inside.

Warp's ``wp.Mesh`` BVH (``wp.mesh_query_aabb``) was the first broad phase: it gave 112,000 grasps/s on
the box model and 56,000 on the mesh model (``bench_cull.py``'s scene, 2 CPU cores) against 500,000 for
this tree, because its axis-aligned query of a rotated hand box reaches many more triangles and its
bounds are float32 (queries need padding).

Every test classifies as SEPARATED (a gap above ``eps`` on some axis), OVERLAP (an overlap deeper than
``eps`` on every axis) or UNDECIDED (within ``eps`` of touching, or parallel triangles whose in-plane
separation the 11 axes do not see); the host asks FCL about the undecided (grasp, piece, mesh) triples,
so every answer is FCL's.
"""

from __future__ import annotations

import warp as wp

from labels.hand_answers import OVERLAP, SEPARATED, UNDECIDED  # noqa: F401  the kernel's answers, one definition

wp.set_module_options({"enable_backward": False})  # no gradients needed: compiles faster


@wp.struct
class Trees:
    """Triangle trees of several meshes in shared arrays. ``root[k]`` is mesh k's root node (-1: no
    faces). A node has float64 bounds ``lo``/``hi`` and either ``count = 0`` (children ``first`` and
    ``first + 1``) or ``count`` faces from ``first``; ``faces`` index ``verts``."""

    root: wp.array(dtype=wp.int32)
    lo: wp.array(dtype=wp.vec3d)
    hi: wp.array(dtype=wp.vec3d)
    first: wp.array(dtype=wp.int32)
    count: wp.array(dtype=wp.int32)
    verts: wp.array(dtype=wp.vec3d)
    faces: wp.array(dtype=wp.vec3i)


@wp.struct
class HandPieces:
    """The hand's P pieces in the gripper frame: each with its bounding box (``centre``, ``half``) and,
    unless ``solid[p]`` (the box itself is the piece), a closed surface: tree ``p`` of ``trees``. A convex
    surface piece also has ``plane_count[p] > 0`` face planes from ``plane_first[p]``: ``(n, d)`` with
    unit outward ``n``, inside where ``n . x <= d``, and an axis-aligned box inside it (``inner_centre``,
    ``inner_half``; zero half-sizes for none): scene geometry deep inside that box cannot meet the surface.
    Its grid of cubic cells (``grid_origin``, ``grid_cell`` m, ``grid_dims``; cell ``(i, j, k)`` at
    ``grid[grid_offset[p] + (i * ny + j) * nz + k]``) says per cell CELL_IN (every point deeper than
    ``eps`` inside), CELL_NEAR (near the surface) or, for a cell whose every point lies beyond one face
    plane by more than ``eps``, that plane's index (counted from ``plane_first[p]``); ``sdf`` holds, per
    cell, ``max_k (n_k . x - d_k)`` at its centre (the signed distance inside, a lower bound outside;
    1-Lipschitz), as float32. ``max_fit_width[p]`` (m) is the piece's smallest width along its face
    normals: no body whose every width is larger fits inside it."""

    solid: wp.array(dtype=wp.int32)
    centre: wp.array(dtype=wp.vec3d)
    half: wp.array(dtype=wp.vec3d)
    trees: Trees
    plane_first: wp.array(dtype=wp.int32)
    plane_count: wp.array(dtype=wp.int32)
    planes: wp.array(dtype=wp.vec4d)
    inner_centre: wp.array(dtype=wp.vec3d)
    inner_half: wp.array(dtype=wp.vec3d)
    max_fit_width: wp.array(dtype=wp.float64)
    grid_origin: wp.array(dtype=wp.vec3d)
    grid_cell: wp.array(dtype=wp.float64)
    grid_dims: wp.array(dtype=wp.vec3i)
    grid_offset: wp.array(dtype=wp.int32)
    grid: wp.array(dtype=wp.int16)
    sdf: wp.array(dtype=wp.float32)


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


@wp.func
def triangle_vs_surface(trees: Trees, k: int, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, eps: wp.float64) -> int:
    """A triangle against the surface of mesh ``k`` of ``trees`` (same frame): the worst of its triangle pairs."""
    lo = wp.min(a, wp.min(b, c))
    hi = wp.max(a, wp.max(b, c))
    # the triangle's plane prunes nodes too (a node wholly on one side holds no crossing triangle)
    nt = wp.cross(b - a, c - a)
    lt = wp.length(nt)
    use_plane = lt > wp.float64(1.0e-20)
    if use_plane:
        nt = nt / lt
    dt = wp.dot(nt, a)
    result = int(SEPARATED)
    stack = wp.vector(length=48, dtype=wp.int32)
    stack[0] = trees.root[k]
    sp = int(1)
    while sp > 0:
        sp -= 1
        node = stack[sp]
        nlo = trees.lo[node]
        nhi = trees.hi[node]
        if (
            nlo[0] > hi[0] + eps or nlo[1] > hi[1] + eps or nlo[2] > hi[2] + eps
            or nhi[0] < lo[0] - eps or nhi[1] < lo[1] - eps or nhi[2] < lo[2] - eps
        ):
            continue
        if use_plane:
            nc = (nlo + nhi) * wp.float64(0.5)
            ne = (nhi - nlo) * wp.float64(0.5)
            rad = ne[0] * wp.abs(nt[0]) + ne[1] * wp.abs(nt[1]) + ne[2] * wp.abs(nt[2])
            if wp.abs(wp.dot(nt, nc) - dt) > rad + wp.float64(2.0) * eps:
                continue
        count = trees.count[node]
        first = trees.first[node]
        if count == 0:
            stack[sp] = first
            stack[sp + 1] = first + 1
            sp += 2
            continue
        for f_i in range(first, first + count):
            f = trees.faces[f_i]
            r = triangle_triangle(a, b, c, trees.verts[f[0]], trees.verts[f[1]], trees.verts[f[2]], eps)
            if r == OVERLAP:
                return OVERLAP
            if r == UNDECIDED:
                result = UNDECIDED
    return result


@wp.func
def _side(g: wp.vec3d, eps: wp.float64) -> int:
    """Per-vertex worst plane distances ``g`` -> 1 if some vertex is farther than ``eps`` outside, and
    -1 if one is deeper than ``eps`` inside, packed as ``2 * outside + inside``."""
    out = int(0)
    ins = int(0)
    for k in range(3):
        if g[k] > eps:
            out = 1
        if g[k] < -eps:
            ins = 1
    return 2 * out + ins


CELL_IN = -1
CELL_NEAR = -2
CELL_FAR = -3


@wp.func
def _cell(hand: HandPieces, p: int, v: wp.vec3d) -> int:
    """CELL_IN, CELL_NEAR or a separating plane's index for a point (gripper frame) in piece ``p``'s grid;
    CELL_FAR outside the grid (which covers the piece with a margin: the point is outside the piece)."""
    q = (v - hand.grid_origin[p]) / hand.grid_cell[p]
    dims = hand.grid_dims[p]
    i = int(wp.floor(q[0]))
    j = int(wp.floor(q[1]))
    k = int(wp.floor(q[2]))
    if i < 0 or j < 0 or k < 0 or i >= dims[0] or j >= dims[1] or k >= dims[2]:
        return CELL_FAR
    return int(hand.grid[hand.grid_offset[p] + (i * dims[1] + j) * dims[2] + k])


@wp.func
def _ball_side(hand: HandPieces, p: int, c: wp.vec3d, r: wp.float64, eps: wp.float64) -> int:
    """-1 if the ball of radius ``r`` (m) around ``c`` (gripper frame) lies wholly deeper than ``eps``
    inside convex piece ``p``, 1 if wholly farther than ``eps`` outside one of its planes, else 0, by its
    distance grid: ``max_k (n_k . x - d_k)`` is 1-Lipschitz, so it changes by at most the distance moved."""
    cell = hand.grid_cell[p]
    q = (c - hand.grid_origin[p]) / cell
    dims = hand.grid_dims[p]
    i = int(wp.floor(q[0]))
    j = int(wp.floor(q[1]))
    k = int(wp.floor(q[2]))
    if i < 0 or j < 0 or k < 0 or i >= dims[0] or j >= dims[1] or k >= dims[2]:
        return 0
    d = wp.float64(hand.sdf[hand.grid_offset[p] + (i * dims[1] + j) * dims[2] + k])
    # from the cell centre to the ball's farthest point, plus float32 rounding of the stored value
    off = q - wp.vec3d(wp.float64(i) + wp.float64(0.5), wp.float64(j) + wp.float64(0.5), wp.float64(k) + wp.float64(0.5))
    reach = r + wp.length(off) * cell + wp.float64(1.0e-6) + eps
    if d > reach:
        return 1
    if d < -reach:
        return -1
    return 0


@wp.func
def _beyond(q: wp.vec4d, v: wp.vec3d, eps: wp.float64) -> bool:
    """``v`` lies farther than ``eps`` outside the plane ``q = (n, d)``."""
    return q[0] * v[0] + q[1] * v[1] + q[2] * v[2] - q[3] > eps


@wp.func
def triangle_vs_piece(
    hand: HandPieces, p: int, a: wp.vec3d, b: wp.vec3d, c: wp.vec3d, certain: bool, eps: wp.float64
) -> int:
    """A triangle (gripper frame) against the surface of piece ``p``.

    For a convex piece the vertices decide first, by its grid and then by its face planes: all three
    deeper than ``eps`` inside, the triangle cannot meet the surface (SEPARATED); one deep inside and one
    far outside, it crosses it (OVERLAP); all three beyond one plane, it is SEPARATED. A vertex beyond the
    grid brings in the piece's bounding box. Otherwise (and for a non-convex piece, after its bounding
    box) the triangle pairs decide. With ``certain`` (the triangle's mesh cannot lie wholly inside the
    piece, see :func:`piece_vs_mesh`) one vertex deep inside is enough for OVERLAP.
    """
    count = hand.plane_count[p]
    hc = hand.centre[p]
    if count == 0:
        if box_triangle(a - hc, b - hc, c - hc, hand.half[p], eps) == SEPARATED:
            return SEPARATED
    else:
        # the grid first: all three deep inside cannot meet the surface, one inside and one outside
        # crosses it, all three beyond one cell's separating plane are apart
        first = hand.plane_first[p]
        ga = _cell(hand, p, a)
        gb = _cell(hand, p, b)
        gc = _cell(hand, p, c)
        if ga == CELL_IN and gb == CELL_IN and gc == CELL_IN:
            return SEPARATED
        far = ga == CELL_FAR or gb == CELL_FAR or gc == CELL_FAR
        if (ga == CELL_IN or gb == CELL_IN or gc == CELL_IN) and (certain or far or ga >= 0 or gb >= 0 or gc >= 0):
            return OVERLAP
        if ga >= 0 and _beyond(hand.planes[first + ga], b, eps) and _beyond(hand.planes[first + ga], c, eps):
            return SEPARATED
        if gb >= 0 and _beyond(hand.planes[first + gb], a, eps) and _beyond(hand.planes[first + gb], c, eps):
            return SEPARATED
        if gc >= 0 and _beyond(hand.planes[first + gc], a, eps) and _beyond(hand.planes[first + gc], b, eps):
            return SEPARATED
        if far:
            # beyond the grid: the bounding box may separate it, and a triangle through the inner box
            # with a vertex beyond the bounding box crosses the surface
            if box_triangle(a - hc, b - hc, c - hc, hand.half[p], eps) == SEPARATED:
                return SEPARATED
            ic = hand.inner_centre[p]
            ih = hand.inner_half[p] - wp.vec3d(eps, eps, eps)
            if ih[0] > wp.float64(0.0) and ih[1] > wp.float64(0.0) and ih[2] > wp.float64(0.0):
                if box_triangle(a - ic, b - ic, c - ic, ih, eps) == OVERLAP:
                    return OVERLAP
        worst = wp.vec3d(wp.float64(-1.0e30), wp.float64(-1.0e30), wp.float64(-1.0e30))
        for k in range(first, first + count):
            q = hand.planes[k]
            n = wp.vec3d(q[0], q[1], q[2])
            g = wp.vec3d(wp.dot(n, a) - q[3], wp.dot(n, b) - q[3], wp.dot(n, c) - q[3])
            if wp.min(g[0], wp.min(g[1], g[2])) > eps:
                return SEPARATED
            worst = wp.max(worst, g)
        if wp.max(worst[0], wp.max(worst[1], worst[2])) < -eps:
            return SEPARATED
        if _side(worst, eps) == 3:
            return OVERLAP
    return triangle_vs_surface(hand.trees, p, a, b, c, eps)


@wp.func
def piece_vs_mesh(
    hand: HandPieces,
    p: int,
    scene: Trees,
    m: int,
    R: wp.mat33d,
    t: wp.vec3d,
    min_body_width: wp.float64,
    eps: wp.float64,
) -> int:
    """Hand piece ``p`` against scene mesh ``m``; ``R``, ``t``: the gripper pose in mesh m's frame;
    ``min_body_width`` (m): no body of the mesh fits in a slab thinner than this (0: unknown)."""
    h = hand.half[p]
    hc = hand.centre[p]
    c = R * hc + t
    ext = wp.vec3d(
        h[0] * wp.abs(R[0, 0]) + h[1] * wp.abs(R[0, 1]) + h[2] * wp.abs(R[0, 2]),
        h[0] * wp.abs(R[1, 0]) + h[1] * wp.abs(R[1, 1]) + h[2] * wp.abs(R[1, 2]),
        h[0] * wp.abs(R[2, 0]) + h[1] * wp.abs(R[2, 1]) + h[2] * wp.abs(R[2, 2]),
    )
    Rt = wp.transpose(R)
    solid = hand.solid[p] != 0
    ic = hand.inner_centre[p]
    ih = hand.inner_half[p] - wp.vec3d(eps, eps, eps)
    convex = (not solid) and hand.plane_count[p] > 0
    inner = convex and ih[0] > wp.float64(0.0) and ih[1] > wp.float64(0.0) and ih[2] > wp.float64(0.0)
    # a mesh whose every body is too thick to fit inside the piece, once it has a point deep inside the
    # piece, must cross its surface (each body is connected): then inside means OVERLAP, not apart
    certain = convex and min_body_width > hand.max_fit_width[p] + eps
    result = int(SEPARATED)
    stack = wp.vector(length=48, dtype=wp.int32)
    stack[0] = scene.root[m]
    sp = int(1)
    while sp > 0:
        sp -= 1
        node = stack[sp]
        nlo = scene.lo[node]
        nhi = scene.hi[node]
        if box_node_apart(c, R, h, ext, nlo, nhi, eps):
            continue
        if convex:
            el = (nhi - nlo) * wp.float64(0.5)
            cg = Rt * ((nlo + nhi) * wp.float64(0.5) - t)  # the node's centre, gripper frame
            if inner:
                # a node wholly inside the piece's inner box holds no triangle that meets its surface
                eg = wp.vec3d(
                    el[0] * wp.abs(Rt[0, 0]) + el[1] * wp.abs(Rt[0, 1]) + el[2] * wp.abs(Rt[0, 2]),
                    el[0] * wp.abs(Rt[1, 0]) + el[1] * wp.abs(Rt[1, 1]) + el[2] * wp.abs(Rt[1, 2]),
                    el[0] * wp.abs(Rt[2, 0]) + el[1] * wp.abs(Rt[2, 1]) + el[2] * wp.abs(Rt[2, 2]),
                )
                ci = cg - ic
                if wp.abs(ci[0]) + eg[0] < ih[0] and wp.abs(ci[1]) + eg[1] < ih[1] and wp.abs(ci[2]) + eg[2] < ih[2]:
                    if certain:
                        return OVERLAP  # a node holds at least one triangle
                    continue
            # the node's ball against the piece's distance grid: wholly inside or wholly outside
            side = _ball_side(hand, p, cg, wp.length(el), eps)
            if side == -1 and certain:
                return OVERLAP
            if side != 0:
                continue
        count = scene.count[node]
        first = scene.first[node]
        if count == 0:
            stack[sp] = first
            stack[sp + 1] = first + 1
            sp += 2
            continue
        for f_i in range(first, first + count):
            f = scene.faces[f_i]
            # the triangle in the gripper frame
            a = Rt * (scene.verts[f[0]] - t)
            b = Rt * (scene.verts[f[1]] - t)
            d = Rt * (scene.verts[f[2]] - t)
            if solid:
                r = box_triangle(a - hc, b - hc, d - hc, h, eps)
            else:
                r = triangle_vs_piece(hand, p, a, b, d, certain, eps)
            if r == OVERLAP:
                return OVERLAP
            if r == UNDECIDED:
                result = UNDECIDED
    return result


@wp.func
def _hand_vs_mesh(
    hand: HandPieces,
    scene: Trees,
    T_mesh_world: wp.array(dtype=wp.mat44d),
    m: int,
    Tg: wp.mat44d,
    min_body_width: wp.float64,
    eps: wp.float64,
    n: int,
    status: wp.array3d(dtype=wp.int8),
) -> int:
    """Every piece of the hand at ``Tg`` against mesh ``m``, into ``status[n, :, m]``; OVERLAP as soon as one
    touches (the mesh is hit whatever the other pieces do, so they are not tested)."""
    T = T_mesh_world[m] * Tg
    R = wp.mat33d(T[0, 0], T[0, 1], T[0, 2], T[1, 0], T[1, 1], T[1, 2], T[2, 0], T[2, 1], T[2, 2])
    t = wp.vec3d(T[0, 3], T[1, 3], T[2, 3])
    for p in range(hand.solid.shape[0]):
        r = piece_vs_mesh(hand, p, scene, m, R, t, min_body_width, eps)
        status[n, p, m] = wp.int8(r)
        if r == OVERLAP:
            return OVERLAP
    return SEPARATED


@wp.kernel
def hand_vs_meshes(
    T_world_gripper: wp.array(dtype=wp.mat44d),
    exclude: wp.array(dtype=wp.int32),
    hand: HandPieces,
    scene: Trees,
    T_mesh_world: wp.array(dtype=wp.mat44d),
    world_lo: wp.array(dtype=wp.vec3d),
    world_hi: wp.array(dtype=wp.vec3d),
    body_width: wp.array(dtype=wp.float64),
    sphere: wp.vec4d,
    eps: wp.float64,
    stop_at_first: int,
    status: wp.array3d(dtype=wp.int8),
):
    """Per grasp n, ``status[n, p, m]``: OVERLAP if hand piece p touches mesh m, UNDECIDED if within eps.

    Shapes: ``T_world_gripper`` (N,), ``exclude`` (N,) (a mesh index to skip, -1 none), ``T_mesh_world``
    (M,), the meshes' world bounds ``world_lo``/``world_hi`` (M,), ``status`` (N, P, M), zero-initialised;
    ``sphere``: centre (gripper frame) and radius of a ball around the whole hand. With ``stop_at_first``
    a grasp stops at its first overlap.
    """
    n = wp.tid()
    Tg = T_world_gripper[n]
    centre = wp.vec3d(
        Tg[0, 0] * sphere[0] + Tg[0, 1] * sphere[1] + Tg[0, 2] * sphere[2] + Tg[0, 3],
        Tg[1, 0] * sphere[0] + Tg[1, 1] * sphere[1] + Tg[1, 2] * sphere[2] + Tg[1, 3],
        Tg[2, 0] * sphere[0] + Tg[2, 1] * sphere[1] + Tg[2, 2] * sphere[2] + Tg[2, 3],
    )
    reach = sphere[3] + eps
    # the meshes the ball around the hand reaches, nearest first (a collision, when there is one, is
    # usually with the nearest): up to 32 sorted by the distance from the ball's centre to their bounds,
    # any more after them in index order
    cand = wp.vector(length=32, dtype=wp.int32)
    dist = wp.vector(length=32, dtype=wp.float64)
    nc = int(0)
    for m in range(scene.root.shape[0]):
        if exclude[n] == m or scene.root[m] < 0:
            continue
        lo = world_lo[m]
        hi = world_hi[m]
        gap = wp.max(lo - centre, centre - hi)
        gap = wp.max(gap, wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0)))
        d = wp.length(gap)
        if d > reach:
            continue  # the ball around the hand misses the mesh's bounds
        if nc < 32:
            # insertion into the sorted candidates
            k = nc
            while k > 0 and dist[k - 1] > d:
                cand[k] = cand[k - 1]
                dist[k] = dist[k - 1]
                k -= 1
            cand[k] = m
            dist[k] = d
            nc += 1
        else:
            r = _hand_vs_mesh(hand, scene, T_mesh_world, m, Tg, body_width[m], eps, n, status)
            if r == OVERLAP and stop_at_first != 0:
                return
    for i in range(nc):
        m = cand[i]
        r = _hand_vs_mesh(hand, scene, T_mesh_world, m, Tg, body_width[m], eps, n, status)
        if r == OVERLAP and stop_at_first != 0:
            return
