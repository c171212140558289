"""Geometric features of parallel-jaw grasps on an object: what the hand meets when it closes.

One vectorised pass per batch of grasps: rays from a grid on each finger's inner pad towards the other finger
and from the palm towards the fingertips (Embree, through :class:`labels.raycast.RayCaster`), plus the
object's mass properties in the gripper frame. No simulation. These are the inputs of label calibration
(:mod:`sim.calibration`); their definitions are versioned by :data:`FEATURES_VERSION` and listed in
:data:`FEATURE_NAMES` (every feature in metres, kilograms or a dimensionless ratio).

"near" is the finger whose pad is closer to the object at the start (it touches first), "far" the other.
"""

from __future__ import annotations

import numpy as np
import trimesh

from labels.gripper import Gripper
from labels.raycast import RayCaster

__all__ = ["FEATURES_VERSION", "FEATURE_NAMES", "PAD_RAYS", "grasp_features"]

#: Version of the feature definitions below; a calibration model records the version it was fitted with.
FEATURES_VERSION = 3

#: Ray grid on each pad: rows along the finger (z) and columns across the pad (y).
PAD_RAYS = (9, 5)

_SIDE = [
    "gap",  # distance from the pad to the object along the closing axis, nearest ray (m); aperture if none
    "gap_mean",  # mean over the rays that hit (m)
    "hit_fraction",  # fraction of the pad's rays that meet the object
    "patch1",  # fraction of the pad's rays within 1 mm of its nearest hit: the contact patch after closing
    "patch3",  # likewise within 3 mm
    "normal_x",  # cosine between the surface normal at the nearest hit and the pad's normal
    "normal_x_patch",  # mean of that cosine over the 3 mm patch
    "tip_distance",  # distance along the finger from the nearest hit to the fingertip (m)
    "patch_z_spread",  # std along the finger of the 3 mm patch's rays (m)
    "patch_y_spread",  # std across the pad of the 3 mm patch's rays (m)
    "y",  # |y| of the nearest hit: offset across the pad (m)
    *[f"row{r}" for r in range(PAD_RAYS[0])],
    *[f"ray{r}_{c}" for r in range(PAD_RAYS[0]) for c in range(PAD_RAYS[1])],  # each ray's hit beyond the
    # pad's nearest (m; the aperture where it meets nothing): the shape the pad closes on, row r along the
    # finger (palm to tip), column c across the pad (version 2)
    "slope_z",  # the surface's slope along the finger at the nearest hit (see _slope)
    "normal_z",  # approach-axis component of the surface normal at the nearest hit (gripper frame)
    "normal_y",  # |pad-width component| of it
    "push_arm",  # distance of the centre of mass from the line along the closing axis through the 1 mm patch's centre (m)
    "push_arm_ratio",  # push_arm over the radius of gyration about the axis it turns the object around
]

#: Column names of :func:`grasp_features`' output, in order.
FEATURE_NAMES = tuple(
    [f"near_{s}" for s in _SIDE]
    + [f"far_{s}" for s in _SIDE]
    + [
        "gap_asymmetry",  # far gap - near gap (m): how far the near finger pushes the object alone
        "width",  # object width between the nearest hits: aperture - both gaps (m)
        "width_ratio",  # width / aperture
        "contact_offset",  # distance in the pad plane (y, z) between the two nearest hits (m)
        "normal_opposition",  # product of the two normal cosines: 1 for parallel opposed faces
        "eject_z",  # approach-axis component of -(n_near + n_far): where an equal squeeze on both pads pushes
        # the object (positive: towards the tips, out of the hand), nearest hits
        "eject_y",  # |pad-width component| of it
        "eject_z_patch",  # likewise with the 3 mm patches' mean normals
        "eject_y_patch",
        "palm_gap",  # from the palm's front towards the tips, nearest hit on the object (m); finger length if none
        "palm_hit_fraction",  # fraction of the palm's rays that meet the object
        "com_x",  # centre of mass along the closing axis from the middle of the two contacts (m)
        "com_y",  # |centre of mass| across the pads (m)
        "com_z",  # centre of mass along the approach axis from the contacts' mean height (m)
        "com_arm",  # distance of the centre of mass from the line through the two contacts (m)
        "log_mass",  # ln(mass / kg)
        "gyration_x",  # radius of gyration about the closing axis through the centre of mass (m)
        "gyration_y",  # about the pad-width axis (m)
        "gyration_z",  # about the approach axis (m)
        "extent_max",  # object's bounding-box sides, sorted (m)
        "extent_mid",
        "extent_min",
        "fill",  # volume / bounding-box volume
        # in the object's own frame (version 3): ACRONYM's FleX labels depend on where a grasp lies against
        # the object frame's z axis, whatever the object's shape (docs/sim.md); a reference without such a
        # dependence leaves these uninformative, and a fitted model then gives them no weight
        "frame_z_line",  # distance of the grasp centre from the line along the object's z axis through the centre of mass (m)
        "frame_z_closing",  # |cosine| between the closing axis and the object's z axis
    ]
)


def _pad_grid(gripper: Gripper) -> np.ndarray:
    """``(R, 2)`` (y, z) of the pad rays in the gripper frame (m)."""
    nz, ny = PAD_RAYS
    half = gripper.finger_size[1] / 2
    z0, z1 = gripper.finger_z
    ys = np.linspace(-half + 1e-3, half - 1e-3, ny)
    zs = np.linspace(z0 + 2e-3, z1 - 1e-3, nz)
    zz, yy = np.meshgrid(zs, ys, indexing="ij")
    return np.stack([yy.ravel(), zz.ravel()], axis=1)


def _side(t: np.ndarray, normal_x: np.ndarray, normals_g: np.ndarray, grid: np.ndarray, none: float, tip: float) -> dict:
    """Per-pad features from ``(N, R)`` hit distances (inf: miss), normal cosines and ``(N, R, 3)`` surface
    normals in the gripper frame."""
    hit = np.isfinite(t)
    any_hit = hit.any(axis=1)
    tt = np.where(hit, t, np.inf)
    k = np.argmin(tt, axis=1)
    rows = np.arange(len(t))
    gap = np.where(any_hit, tt[rows, k], none)
    nhit = hit.sum(axis=1)
    gap_mean = np.where(any_hit, np.where(hit, t, 0.0).sum(axis=1) / np.maximum(nhit, 1), none)
    p1 = hit & (tt <= gap[:, None] + 1e-3)
    p3 = hit & (tt <= gap[:, None] + 3e-3)
    n3 = np.maximum(p3.sum(axis=1), 1)
    y, z = grid[:, 0][None, :], grid[:, 1][None, :]

    def spread(v):
        m = (p3 * v).sum(axis=1) / n3
        return np.sqrt(np.maximum((p3 * v**2).sum(axis=1) / n3 - m**2, 0.0))

    return {
        "gap": gap,
        "gap_mean": gap_mean,
        "hit_fraction": nhit / t.shape[1],
        "patch1": p1.sum(axis=1) / t.shape[1],
        "patch3": p3.sum(axis=1) / t.shape[1],
        "normal_x": np.where(any_hit, normal_x[rows, k], 0.0),
        "normal_x_patch": np.where(any_hit, (np.where(p3, normal_x, 0.0)).sum(axis=1) / n3, 0.0),
        "tip_distance": np.where(any_hit, tip - grid[k, 1], 0.0),
        "patch_z_spread": spread(z),
        "patch_y_spread": spread(y),
        "y": np.where(any_hit, np.abs(grid[k, 0]), 0.0),
        "_yz": np.where(any_hit[:, None], grid[k], 0.0),
        "_n": np.where(any_hit[:, None], normals_g[rows, k], 0.0),
        "_n3": (p3[:, :, None] * normals_g).sum(axis=1) / n3[:, None],
        "slope_z": _slope(tt, k, gap),
        **_rows(tt, gap),
        **_rays(tt, gap, none),
        "_c1": np.column_stack([(p1 * y).sum(axis=1), (p1 * z).sum(axis=1)]) / np.maximum(p1.sum(axis=1), 1)[:, None],
        "_any": any_hit,
    }


def _rows(tt: np.ndarray, gap: np.ndarray) -> dict[str, np.ndarray]:
    """The gap profile along the finger: per ray row, its nearest hit beyond the pad's nearest (m); 2 cm
    where the row meets nothing."""
    row_min = tt.reshape(len(tt), PAD_RAYS[0], PAD_RAYS[1]).min(axis=2)
    rel = np.where(np.isfinite(row_min), row_min - gap[:, None], 0.02)
    return {f"row{r}": rel[:, r] for r in range(PAD_RAYS[0])}


def _rays(tt: np.ndarray, gap: np.ndarray, aperture: float) -> dict[str, np.ndarray]:
    """Per ray of the pad's grid, its hit beyond the pad's nearest (m); the aperture less that nearest where it
    meets nothing."""
    rel = np.minimum(tt, aperture) - gap[:, None]
    nz, ny = PAD_RAYS
    return {f"ray{r}_{c}": rel[:, r * ny + c] for r in range(nz) for c in range(ny)}


def _slope(tt: np.ndarray, k: np.ndarray, gap: np.ndarray) -> np.ndarray:
    """How the object's surface recedes from the pad along the finger around the nearest hit: the gap one
    ray row towards the tip minus one row towards the palm, over their distance (dimensionless; positive:
    the surface falls away towards the tip, a squeeze pushes the object out). Missing rows count as the
    nearest hit plus 1 cm."""
    nz, ny = PAD_RAYS
    row, col = k // ny, k % ny
    rows = np.arange(len(tt))
    up = np.where(row + 1 < nz, tt[rows, np.minimum(row + 1, nz - 1) * ny + col], np.inf)
    down = np.where(row > 0, tt[rows, np.maximum(row - 1, 0) * ny + col], np.inf)
    up = np.where(np.isfinite(up), up, gap + 0.01)
    down = np.where(np.isfinite(down), down, gap + 0.01)
    return (up - down) / 2.0


def grasp_features(
    mesh: trimesh.Trimesh,
    transforms: np.ndarray,
    gripper: Gripper,
    *,
    mass: float,
    com: np.ndarray,
    inertia: np.ndarray,
    caster: RayCaster | None = None,
    batch: int = 4096,
) -> np.ndarray:
    """Geometric features of grasps on one object.

    Args:
        mesh: the object's (watertight) mesh in its own frame (m).
        transforms: ``(N, 4, 4)`` grasp poses, gripper to object frame (ACRONYM's ``grasps/transforms``).
        gripper: the hand (its aperture, finger and palm dimensions place the rays).
        mass: object mass (kg). com: ``(3,)`` centre of mass, object frame (m).
        inertia: ``(3, 3)`` inertia tensor about the centre of mass, object frame (kg m^2).
        caster: a ray caster over ``mesh``, to reuse one across calls.
        batch: grasps per ray-casting call.

    Returns:
        ``(N, len(FEATURE_NAMES))`` float64, columns as :data:`FEATURE_NAMES`.
    """
    T = np.asarray(transforms, dtype=np.float64).reshape(-1, 4, 4)
    caster = caster or RayCaster(mesh)
    out = np.empty((len(T), len(FEATURE_NAMES)), dtype=np.float64)
    for s in range(0, len(T), batch):
        out[s : s + batch] = _batch(mesh, T[s : s + batch], gripper, mass, np.asarray(com, float), np.asarray(inertia, float), caster)
    return out


def _batch(mesh, T, gripper, mass, com, inertia, caster) -> np.ndarray:
    n = len(T)
    R, p = T[:, :3, :3], T[:, :3, 3]
    a = gripper.max_aperture
    grid = _pad_grid(gripper)
    nr = len(grid)
    tip = float(gripper.finger_z[1])
    sides = {}
    for sign in (1.0, -1.0):
        local = np.column_stack([np.full(nr, sign * a / 2), grid])  # (R, 3) on the pad face
        origins = np.matmul(R, local.T).transpose(0, 2, 1) + p[:, None, :]  # (N, R, 3), object frame
        direction = -sign * R[:, :, 0]  # towards the other finger, (N, 3)
        dirs = np.broadcast_to(direction[:, None, :], origins.shape)
        t, normals = caster.cast_normals(origins.reshape(-1, 3), dirs.reshape(-1, 3))
        t = t.reshape(n, nr)
        t = np.where(t <= a, t, np.inf)
        normals = normals.reshape(n, nr, 3)
        cos = -(normals * direction[:, None, :]).sum(axis=2)
        normals_g = np.matmul(normals, R)  # gripper frame: n_g[r, i] = sum_j R[j, i] n[r, j]
        sides[sign] = _side(t, cos, normals_g, grid, a, tip)
    plus_near = sides[1.0]["gap"] <= sides[-1.0]["gap"]

    def pick(key, near):
        a_, b_ = sides[1.0][key], sides[-1.0][key]
        m = plus_near if near else ~plus_near
        m = m.reshape((-1,) + (1,) * (a_.ndim - 1))
        return np.where(m, a_, b_)

    c = np.einsum("nji,nj->ni", R, com[None, :] - p)  # centre of mass, gripper frame (N, 3)
    I_g = np.matmul(np.matmul(R.transpose(0, 2, 1), inertia), R)  # R^T I R, gripper frame (N, 3, 3)
    for side in sides.values():
        side["normal_z"] = side["_n"][:, 2]
        side["normal_y"] = np.abs(side["_n"][:, 1])
        d = c[:, 1:] - side["_c1"]  # (y, z) offset of the COM from the patch centre
        side["push_arm"] = np.where(side["_any"], np.linalg.norm(d, axis=1), 0.0)
        # the push about the axis perpendicular to x and to the offset: inertia about that axis
        u = np.column_stack([np.zeros(n), -d[:, 1], d[:, 0]])
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
        I_u = (np.matmul(I_g, u[:, :, None])[:, :, 0] * u).sum(axis=1)
        side["push_arm_ratio"] = side["push_arm"] / np.sqrt(np.maximum(I_u, 1e-18) / max(mass, 1e-12))
    cols: dict[str, np.ndarray] = {}
    for role in ("near", "far"):
        for s in _SIDE:
            cols[f"{role}_{s}"] = pick(s, role == "near")
    g_near, g_far = cols["near_gap"], cols["far_gap"]
    cols["gap_asymmetry"] = g_far - g_near
    cols["width"] = a - g_near - g_far
    cols["width_ratio"] = cols["width"] / a
    yz_n, yz_f = pick("_yz", True), pick("_yz", False)
    cols["contact_offset"] = np.linalg.norm(yz_n - yz_f, axis=1)
    cols["normal_opposition"] = cols["near_normal_x"] * cols["far_normal_x"]
    e = -(pick("_n", True) + pick("_n", False))
    e3 = -(pick("_n3", True) + pick("_n3", False))
    cols["eject_z"], cols["eject_y"] = e[:, 2], np.abs(e[:, 1])
    cols["eject_z_patch"], cols["eject_y_patch"] = e3[:, 2], np.abs(e3[:, 1])

    # palm: a 3 x 3 grid over the space between the fingers, from the finger joints' height towards the tips
    z0 = float(gripper.finger_z[0])
    length = tip - z0
    px, py = np.meshgrid(np.linspace(-a / 2 + 5e-3, a / 2 - 5e-3, 3), np.linspace(-gripper.finger_size[1] / 2 + 1e-3, gripper.finger_size[1] / 2 - 1e-3, 3))
    local = np.column_stack([px.ravel(), py.ravel(), np.full(px.size, z0)])
    origins = np.matmul(R, local.T).transpose(0, 2, 1) + p[:, None, :]
    dirs = np.broadcast_to(R[:, :, 2][:, None, :], origins.shape)
    t, _ = caster.cast_normals(origins.reshape(-1, 3), dirs.reshape(-1, 3))
    t = t.reshape(n, -1)
    t = np.where(t <= length, t, np.inf)
    cols["palm_gap"] = np.where(np.isfinite(t).any(axis=1), t.min(axis=1), length)
    cols["palm_hit_fraction"] = np.isfinite(t).mean(axis=1)

    # centre of mass and inertia in the gripper frame
    x_n = np.where(plus_near, 1.0, -1.0) * (a / 2 - g_near)
    x_f = -np.where(plus_near, 1.0, -1.0) * (a / 2 - g_far)
    mid_x = (x_n + x_f) / 2
    cz = (yz_n[:, 1] + yz_f[:, 1]) / 2
    cy = (yz_n[:, 0] + yz_f[:, 0]) / 2
    cols["com_x"] = np.abs(c[:, 0] - mid_x)
    cols["com_y"] = np.abs(c[:, 1])
    cols["com_z"] = c[:, 2] - cz
    pn = np.column_stack([x_n, yz_n])
    pf = np.column_stack([x_f, yz_f])
    line = pf - pn
    line /= np.maximum(np.linalg.norm(line, axis=1, keepdims=True), 1e-9)
    rel = c - pn
    cols["com_arm"] = np.linalg.norm(rel - (rel * line).sum(axis=1, keepdims=True) * line, axis=1)
    del cy
    cols["log_mass"] = np.full(n, np.log(max(mass, 1e-12)))
    for k, ax in enumerate("xyz"):
        cols[f"gyration_{ax}"] = np.sqrt(np.maximum(I_g[:, k, k], 0.0) / max(mass, 1e-12))
    ext = np.sort(mesh.extents)[::-1]
    for k, name in enumerate(("extent_max", "extent_mid", "extent_min")):
        cols[name] = np.full(n, ext[k])
    cols["fill"] = np.full(n, abs(mesh.volume) / max(np.prod(mesh.extents), 1e-18))
    centre = R[:, :, 2] * float(gripper.tcp_depth) + p  # grasp centre, object frame (N, 3)
    cols["frame_z_line"] = np.hypot(centre[:, 0] - com[0], centre[:, 1] - com[1])
    cols["frame_z_closing"] = np.abs(R[:, 2, 0])
    return np.column_stack([cols[k] for k in FEATURE_NAMES])
