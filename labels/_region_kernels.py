"""Warp kernels that find an object's surface points inside a gripper-frame box, one thread per grasp.

Grasp sampling counts the points between the fingers (:func:`labels.antipodal.points_in_box`); the shake
simulator lists the points near the hand that each environment simulates (``sim.shake``). One place for the
test, in float64.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def _in_region(p: wp.vec3d, rz: wp.vec4d, rx: wp.vec4d, ry: wp.vec4d, lo: wp.vec3d, hi: wp.vec3d):
    """Whether the object-frame point ``p`` lies in the gripper-frame box ``[lo, hi]``; ``rx``, ``ry``, ``rz``
    are the rows of the object-to-gripper transform. The approach coordinate first: it rejects most points."""
    z = rz[0] * p[0] + rz[1] * p[1] + rz[2] * p[2] + rz[3]
    if z < lo[2] or z > hi[2]:
        return False
    x = rx[0] * p[0] + rx[1] * p[1] + rx[2] * p[2] + rx[3]
    if x < lo[0] or x > hi[0]:
        return False
    y = ry[0] * p[0] + ry[1] * p[1] + ry[2] * p[2] + ry[3]
    return y >= lo[1] and y <= hi[1]


@wp.func
def _row(T: wp.mat44d, i: int):
    """Row ``i`` of ``T``."""
    return wp.vec4d(T[i, 0], T[i, 1], T[i, 2], T[i, 3])


@wp.kernel
def count_region_points(
    cloud: wp.array(dtype=wp.vec3d),
    T_g_o: wp.array(dtype=wp.mat44d),
    lo: wp.vec3d,
    hi: wp.vec3d,
    counts: wp.array(dtype=int),
):
    """Per environment, how many cloud points (object frame) lie in the gripper-frame box ``[lo, hi]``."""
    e = wp.tid()
    T = T_g_o[e]
    rx = _row(T, 0)
    ry = _row(T, 1)
    rz = _row(T, 2)
    c = int(0)
    for i in range(cloud.shape[0]):
        if _in_region(cloud[i], rz, rx, ry, lo, hi):
            c = c + 1
    counts[e] = c


@wp.kernel
def list_region_points(
    cloud: wp.array(dtype=wp.vec3d),
    body: wp.array(dtype=wp.vec3),
    T_g_o: wp.array(dtype=wp.mat44d),
    lo: wp.vec3d,
    hi: wp.vec3d,
    stride: wp.array(dtype=int),
    env_points: wp.array2d(dtype=int),
    radius: wp.array(dtype=float),
):
    """Per environment, every ``stride``-th cloud point in the box ``[lo, hi]`` (ascending index) into
    ``env_points[e]``, and the largest distance of those points from the centre of mass (``body``: the cloud
    relative to it) into ``radius[e]``."""
    e = wp.tid()
    T = T_g_o[e]
    rx = _row(T, 0)
    ry = _row(T, 1)
    rz = _row(T, 2)
    k = stride[e]
    c = int(0)  # points in the region so far
    nxt = int(0)  # the next of them to keep (no integer division per point: it would cost more than the test)
    m = int(0)  # points kept
    r = float(0.0)
    for i in range(cloud.shape[0]):
        if _in_region(cloud[i], rz, rx, ry, lo, hi):
            if c == nxt:
                env_points[e, m] = i
                m = m + 1
                nxt = nxt + k
                r = wp.max(r, wp.length(body[i]))
            c = c + 1
    radius[e] = r
