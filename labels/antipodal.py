"""Antipodal grasp sampling (ACRONYM's rule), vectorised over batches of candidates.

For each candidate: a point on the surface (area-weighted), a line inside the friction cone around the
inward normal, the second contact where the line leaves the mesh (ray cast with Embree, :class:`labels.raycast.RayCaster`),
the grasp centred between the contacts at the gripper's ``tcp_depth``, with a uniform rotation about the
line. A candidate is kept if the contacts are closer than the aperture, the open hand does not collide
with the object (its collision model, exactly as FCL: :mod:`labels.collide`) and the closing volume between the fingers holds object
surface points.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from labels.collide import MeshCollider
from labels.raycast import RayCaster
from labels.grasps import GraspSet
from labels.gripper import Gripper

__all__ = ["GraspSamplingError", "SamplingResult", "SAMPLER_VERSION", "sample_antipodal", "grasp_frames", "points_in_box"]

#: The version of what :func:`sample_antipodal` returns for the same mesh, gripper, options and random stream:
#: bump it with any change to the sampling, so that grasps cached on disk under the old one are not reused.
SAMPLER_VERSION = 2  # 2: rays through embreex instead of open3d (the same Embree; float32 ties may differ)

log = logging.getLogger(__name__)


class GraspSamplingError(ValueError):
    """Not enough valid grasps could be sampled."""


@dataclass
class SamplingResult:
    """Result of :func:`sample_antipodal`.

    Attributes:
        grasps: the kept grasps, object frame, unlabelled.
        contacts: ``(N, 2, 3)`` the two contact points of each kept grasp (object frame, m).
        candidates: how many candidates were drawn.
        rejected: reason -> count (``"too_wide"``, ``"no_exit"``, ``"collision"``, ``"empty_closing_volume"``).
    """

    grasps: GraspSet
    contacts: np.ndarray
    candidates: int
    rejected: dict[str, int]

    @property
    def rejection_ratio(self) -> float:
        """Rejected candidates / all candidates."""
        return 1.0 - len(self.grasps) / max(self.candidates, 1)


def _perpendicular(x: np.ndarray) -> np.ndarray:
    """``(N, 3)`` unit vectors perpendicular to the unit vectors ``x`` (N, 3)."""
    helper = np.where(np.abs(x[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    p = np.cross(x, helper)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def grasp_frames(centres: np.ndarray, axes: np.ndarray, angles: np.ndarray, gripper: Gripper) -> np.ndarray:
    """Gripper poses that centre the fingers on ``centres`` closing along ``axes``.

    Args:
        centres: ``(N, 3)`` grasp centres (midpoint of the contacts).
        axes: ``(N, 3)`` unit closing directions (gripper x).
        angles: ``(N,)`` rotation of the approach direction about the closing axis (rad).
        gripper: gives ``tcp_depth``, the centre's z in the gripper frame.

    Returns:
        ``(N, 4, 4)`` ``T_object_gripper``.
    """
    x = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    a = _perpendicular(x)
    b = np.cross(x, a)
    z = np.cos(angles)[:, None] * a + np.sin(angles)[:, None] * b
    y = np.cross(z, x)
    T = np.zeros((len(x), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = centres - gripper.tcp_depth * z
    T[:, 3, 3] = 1.0
    return T


def points_in_box(points: np.ndarray, box: np.ndarray, T_object_gripper: np.ndarray) -> np.ndarray:
    """Count object points inside a gripper-frame box for each grasp (one Warp launch on the CPU over the
    grasps, :mod:`labels._region_kernels`).

    Args:
        points: ``(P, 3)`` points in the object frame.
        box: ``(2, 3)`` min/max corners in the gripper frame.
        T_object_gripper: ``(N, 4, 4)``.

    Returns:
        ``(N,)`` int counts.
    """
    from labels import _region_kernels
    from labels.warp_init import init_warp

    wp = init_warp()
    n = len(T_object_gripper)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    T_inv = np.linalg.inv(np.asarray(T_object_gripper, dtype=np.float64))
    box = np.asarray(box, dtype=np.float64)
    with wp.ScopedDevice("cpu"):
        counts = wp.zeros(n, dtype=int)
        wp.launch(
            _region_kernels.count_region_points,
            dim=n,
            inputs=[wp.array(np.asarray(points, np.float64), dtype=wp.vec3d), wp.array(np.ascontiguousarray(T_inv), dtype=wp.mat44d),
                    wp.vec3d(*box[0]), wp.vec3d(*box[1]), counts],
        )
        return counts.numpy().astype(np.int64)


def sample_surface(mesh: trimesh.Trimesh, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted surface samples: ``(count, 3)`` points and ``(count,)`` face indices."""
    areas = mesh.area_faces
    faces = rng.choice(len(areas), size=count, p=areas / areas.sum())
    u = rng.random((count, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    tri = mesh.triangles[faces]
    pts = tri[:, 0] + u[:, :1] * (tri[:, 1] - tri[:, 0]) + u[:, 1:] * (tri[:, 2] - tri[:, 0])
    return pts, faces


def sample_antipodal(
    mesh: trimesh.Trimesh,
    gripper: Gripper,
    *,
    rng: np.random.Generator,
    num: int = 2000,
    friction: float = 1.0,
    batch: int = 4096,
    max_candidates: int | None = None,
    min_points_between: int = 1,
    collider: MeshCollider | None = None,
    progress: Callable[[int], None] | None = None,
    allow_fewer: bool = False,
) -> SamplingResult:
    """Sample ``num`` antipodal grasps of a watertight mesh.

    Args:
        mesh: the object in its own frame (m), watertight.
        gripper: the parallel-jaw gripper (aperture, boxes, tcp depth).
        rng: the only source of randomness.
        num: grasps to keep.
        friction: Coulomb coefficient; the cone half-angle is ``arctan(friction)``.
        batch: candidates per vectorised batch.
        max_candidates: give up after this many candidates (default ``200 * num``).
        min_points_between: surface samples that must lie in the closing volume.
        collider: prebuilt FCL geometry of ``mesh`` at the identity pose (built if None).
        progress: called with the number of grasps kept after each batch.
        allow_fewer: return fewer than ``num`` instead of raising.

    Returns:
        The kept grasps (object frame), their contacts and rejection counts.

    Raises:
        GraspSamplingError: fewer than ``num`` grasps after ``max_candidates`` (e.g. an object wider than
            the aperture everywhere); the message gives the reasons.
    """
    if num < 1:
        raise ValueError(f"num must be >= 1, got {num}")
    max_candidates = 200 * num if max_candidates is None else max_candidates
    caster = RayCaster(mesh)
    collider = collider or MeshCollider([mesh], [np.eye(4)])
    closing = gripper.closing_box()
    cloud, _ = sample_surface(mesh, 4000, rng)
    half_angle = np.arctan(friction)
    normals = mesh.face_normals
    kept_T, kept_c = [], []
    kept = 0
    drawn = 0
    rejected = {"no_exit": 0, "too_wide": 0, "collision": 0, "empty_closing_volume": 0}
    while kept < num and drawn < max_candidates:
        n = min(batch, max_candidates - drawn)
        drawn += n
        p1, faces = sample_surface(mesh, n, rng)
        inward = -normals[faces]
        # direction uniform on the spherical cap of half-angle `half_angle` around the inward normal
        cos_t = 1 - rng.random(n) * (1 - np.cos(half_angle))
        sin_t = np.sqrt(np.clip(1 - cos_t**2, 0, None))
        phi = rng.random(n) * 2 * np.pi
        u = _perpendicular(inward)
        v = np.cross(inward, u)
        d = cos_t[:, None] * inward + sin_t[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
        eps = 1e-5
        t = caster.cast(p1 + eps * d, d)[0] + eps
        angles = rng.random(n) * 2 * np.pi
        no_exit = ~np.isfinite(t)
        too_wide = ~no_exit & (t >= gripper.max_aperture)
        rejected["no_exit"] += int(no_exit.sum())
        rejected["too_wide"] += int(too_wide.sum())
        ok = ~(no_exit | too_wide)
        p1, d, t, angles = p1[ok], d[ok], t[ok], angles[ok]
        p2 = p1 + t[:, None] * d
        T = grasp_frames((p1 + p2) / 2, d, angles, gripper)
        hit = collider.in_collision(gripper, T)
        rejected["collision"] += int(hit.sum())
        T, p1, p2 = T[~hit], p1[~hit], p2[~hit]
        full = points_in_box(cloud, closing, T) >= min_points_between
        rejected["empty_closing_volume"] += int((~full).sum())
        T, p1, p2 = T[full], p1[full], p2[full]
        take = min(len(T), num - kept)
        kept_T.append(T[:take])
        kept_c.append(np.stack([p1[:take], p2[:take]], axis=1))
        kept += take
        if progress is not None:
            progress(kept)
    transforms = np.concatenate(kept_T) if kept_T else np.zeros((0, 4, 4))
    contacts = np.concatenate(kept_c) if kept_c else np.zeros((0, 2, 3))
    result = SamplingResult(GraspSet(transforms), contacts, drawn, rejected)
    if kept < num:
        reasons = ", ".join(f"{k}: {v}" for k, v in rejected.items())
        extent = float(np.max(mesh.extents))
        msg = f"found {kept} of {num} grasps in {drawn} candidates (rejected: {reasons}); object extent {extent:.3f} m"
        if rejected["too_wide"] > 0.9 * drawn:
            msg += f", too big for the {gripper.max_aperture:.3f} m aperture"
        if not allow_fewer or kept == 0:
            raise GraspSamplingError(msg)
        log.warning(msg)
    log.debug("sampled %d grasps from %d candidates", kept, drawn)
    return result
