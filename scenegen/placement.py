"""Placement of objects on support surfaces.

A candidate pose: a surface chosen by area, a position from a 2D Gaussian around the polygon's centroid
(or uniform in the polygon), an orientation from the asset's stable poses (by probability) or upright, a
random yaw, and a small lift. It is kept only if the projected centre of mass lies in the support polygon
and the object collides with nothing already placed (python-fcl, each asset's BVH built once; a candidate
that surely overlaps a placed object is told by ``scenegen.interior`` first, with the same answer).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import fcl
import numpy as np
import trimesh
import shapely

from labels import shared_bvh
from scenegen.assets import ObjectAsset
from scenegen.errors import UsageError
from scenegen.interior import InteriorCells, OverlapProbe, interior_cells, surface_probes
from scenegen.support import SupportSurface

__all__ = ["PlacementOptions", "PlacementFailure", "Placer", "prepare_asset", "yaw_matrix"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlacementOptions:
    """How candidate poses are drawn.

    Attributes:
        placement: ``"gaussian"`` around the polygon centroid, or ``"uniform"`` in the polygon.
        gaussian_offset: ``(2,)`` mean offset from the centroid (m).
        gaussian_std: standard deviation of the Gaussian, per axis (m).
        orientation: ``"stable"`` (a trimesh stable pose by probability) or ``"upright"`` (the object's
            +z kept up).
        lift: gap between the object's lowest point and the surface (m).
        max_attempts: candidate poses per object before it is reported as not placed.
    """

    placement: Literal["gaussian", "uniform"] = "gaussian"
    gaussian_offset: tuple[float, float] = (0.0, 0.0)
    gaussian_std: float = 0.1
    orientation: Literal["stable", "upright"] = "stable"
    lift: float = 0.001
    max_attempts: int = 100

    def __post_init__(self) -> None:
        if self.placement not in ("gaussian", "uniform"):
            raise UsageError(f"placement must be 'gaussian' or 'uniform', got {self.placement!r}")
        if self.orientation not in ("stable", "upright"):
            raise UsageError(f"orientation must be 'stable' or 'upright', got {self.orientation!r}")
        if not (self.gaussian_std > 0 and np.isfinite(self.gaussian_std)):
            raise UsageError(f"gaussian std must be a positive length in metres, got {self.gaussian_std}")
        if not self.lift >= 0:
            raise UsageError(f"lift must be >= 0, got {self.lift}")
        if self.max_attempts < 1:
            raise UsageError(f"max attempts must be >= 1, got {self.max_attempts}")


def prepare_asset(asset: ObjectAsset, options: PlacementOptions) -> None:
    """Build what placing ``asset`` reads and the disk cache keeps (its stable poses where ``options`` draws
    them, its interior cells), so that the processes that place it read them instead of each building them.
    A dataset's objects phase calls this once per object, in parallel (``scenegen.app.dataset``).

    Raises:
        MeshError: as :attr:`ObjectAsset.stable_poses`.
    """
    if options.orientation == "stable":
        asset.stable_poses
    interior_cells(asset.work_mesh)


@dataclass
class PlacementFailure:
    """An object that could not be placed, with why its attempts were rejected."""

    name: str
    source: str
    attempts: int
    reasons: dict[str, int] = field(default_factory=dict)

    def __str__(self) -> str:
        why = ", ".join(f"{k} x{v}" for k, v in sorted(self.reasons.items()))
        return f"{self.name} ({self.source}): not placed after {self.attempts} attempts ({why})"


def yaw_matrix(yaw: float) -> np.ndarray:
    """``(4, 4)`` rotation about world +z by ``yaw`` (rad)."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _fcl_transform(T: np.ndarray) -> fcl.Transform:
    return fcl.Transform(T[:3, :3], T[:3, 3])


def _cdf(p: np.ndarray) -> np.ndarray:
    """The cumulative distribution ``numpy.random.Generator.choice`` builds from the probabilities ``p``."""
    cdf = np.cumsum(p)
    cdf /= cdf[-1]
    return cdf


def _draw(cdf: np.ndarray, rng: np.random.Generator) -> int:
    """``rng.choice(len(cdf), p=p)`` for the ``cdf`` of ``p`` (:func:`_cdf`): the same draw from the same
    stream (numpy's own method: one uniform, searched in the cdf), without re-checking ``p`` every call."""
    return int(cdf.searchsorted(rng.random(), side="right"))


def _collide(a: fcl.CollisionObject, b: fcl.CollisionObject) -> bool:
    data = fcl.CollisionData()
    fcl.collide(a, b, data.request, data.result)
    return bool(data.result.is_collision)


#: The support's parts above each surface, by (support mesh content hash, pose, heights, lift).
_ABOVE: dict = {}


def _parts_above(support: ObjectAsset, T_ws: np.ndarray, heights: tuple[float, ...], lift: float) -> list:
    """Per surface height ``h``: an FCL object of the support's triangles (world frame) with a vertex above
    ``h + lift / 2``, or None when there are none (a table top open from above).

    An object placed on that surface has every point at or above ``h + lift``, so it can meet no other triangle
    of the support: checking it against this part gives the same answer as against the whole support, for
    far less work (most candidates rest just above the table top's own triangles). Kept by content, as the
    support's surfaces are.
    """
    key = (hash(support.mesh), np.asarray(T_ws, dtype=np.float64).tobytes(), heights, float(lift))
    if key in _ABOVE:
        return _ABOVE[key]
    from labels import bvh_model

    mesh = support.work_mesh
    V = np.asarray(mesh.vertices) @ T_ws[:3, :3].T + T_ws[:3, 3]
    top = V[mesh.faces][:, :, 2].max(axis=1)
    parts = []
    for h in heights:
        faces = mesh.faces[top > h + lift / 2]
        if len(faces) == 0:
            parts.append(None)
            continue
        used, inverse = np.unique(faces, return_inverse=True)
        part = trimesh.Trimesh(V[used], inverse.reshape(-1, 3), process=False)
        parts.append(fcl.CollisionObject(bvh_model(part), fcl.Transform()))
    if len(_ABOVE) >= 16:
        _ABOVE.pop(next(iter(_ABOVE)))
    _ABOVE[key] = parts
    return parts


@dataclass
class _Body:
    """A placer's view of one asset: what its sampling loop reads, resolved once (the asset's BVH included)."""

    asset: ObjectAsset
    bvh: fcl.BVHModel
    com: np.ndarray
    hull_vertices: np.ndarray
    poses: np.ndarray | None
    pose_cdf: np.ndarray | None
    exact_mesh: bool
    cells: InteriorCells | None  # the cells inside the BVH's mesh
    probes: np.ndarray | None  # (P, 3) points on the BVH's mesh, or None
    volume: float  # of the BVH's mesh (m^3)
    z_min: dict = field(default_factory=dict)  # pose index (-1: upright) -> lowest hull z after it (m)


class Placer:
    """Places objects one by one on a set of surfaces of a posed support.

    Args:
        support: the support asset.
        T_world_support: ``(4, 4)`` its pose.
        surfaces: the surfaces to place on (world frame).
        options: sampling options.
    """

    def __init__(
        self,
        support: ObjectAsset,
        T_world_support: np.ndarray,
        surfaces: list[SupportSurface],
        options: PlacementOptions,
    ) -> None:
        if not surfaces:
            raise UsageError("no surfaces to place on")
        self.surfaces = surfaces
        self.options = options
        areas = np.array([s.area for s in surfaces])
        self._surface_cdf = _cdf(areas / areas.sum())
        self._bounds = [(np.asarray(s.polygon.bounds[:2], dtype=np.float64), np.asarray(s.polygon.bounds[2:], dtype=np.float64)) for s in surfaces]
        self._bodies: dict[int, _Body] = {}
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        self._objects: list[fcl.CollisionObject] = []
        self._probe = OverlapProbe()
        self._support = fcl.CollisionObject(shared_bvh(support.work_mesh), _fcl_transform(T_world_support))
        self._above = _parts_above(support, T_world_support, tuple(s.height for s in surfaces), options.lift)

    def _body(self, asset: ObjectAsset) -> _Body:
        """What the sampler reads of an asset, looked up once per asset and placer (this stage holds the BVH)."""
        body = self._bodies.get(id(asset))
        if body is None or body.asset is not asset:
            poses, probs = asset.stable_poses if self.options.orientation == "stable" else (None, None)
            body = self._bodies[id(asset)] = _Body(
                asset=asset,
                bvh=shared_bvh(asset.work_mesh),
                com=asset.com,
                hull_vertices=asset.hull_vertices,
                poses=poses,
                pose_cdf=None if probs is None else _cdf(np.asarray(probs, dtype=np.float64)),
                exact_mesh=asset.work_mesh is asset.mesh,
                cells=interior_cells(asset.work_mesh),
                probes=surface_probes(asset.work_mesh),
                volume=float(abs(asset.work_mesh.volume)),
            )
        return body

    def _add(self, asset: ObjectAsset, T: np.ndarray) -> None:
        body = self._body(asset)
        self._probe.add(body.cells, T, body.volume)
        obj = fcl.CollisionObject(body.bvh, _fcl_transform(T))
        self._objects.append(obj)
        self.manager.registerObject(obj)
        self.manager.update()

    def collides(self, asset: ObjectAsset, T: np.ndarray, surface: int | None = None) -> bool:
        """Whether ``asset`` at pose ``T`` touches the support or anything placed so far (FCL).

        Args:
            surface: the surface the candidate rests on (its lowest point ``lift`` above it): the support is
                then checked only against its triangles that reach above that height (:func:`_parts_above`),
                with the same result as the whole support; None checks the whole support.
        """
        body = self._body(asset)
        obj = None
        # the part test holds when hull_vertices bound the BVH's mesh from below and the object is lifted
        if surface is not None and body.exact_mesh and self.options.lift > 0:
            part = self._above[surface]
        else:
            part = self._support
        if part is not None:
            obj = fcl.CollisionObject(body.bvh, _fcl_transform(T))
            if _collide(part, obj):
                return True
        if not self._objects:
            return False
        # most candidates overlap a placed object: the cells inside the placed solids say so for most of them
        # at a fraction of FCL's cost, and only when FCL would (scenegen.interior)
        if self._probe.surely_overlaps(body.probes, T, body.volume):
            return True
        if obj is None:
            obj = fcl.CollisionObject(body.bvh, _fcl_transform(T))
        data = fcl.CollisionData()
        self.manager.collide(obj, data, fcl.defaultCollisionCallback)
        return bool(data.result.is_collision)

    def _position(self, k: int, rng: np.random.Generator) -> np.ndarray:
        poly = self.surfaces[k].polygon
        if self.options.placement == "uniform":
            lo, hi = self._bounds[k]
            for _ in range(100):
                p = rng.uniform(lo, hi)
                if shapely.contains_xy(poly, p[0], p[1]):
                    return p
            return p
        c = poly.centroid
        mean = np.array([c.x, c.y]) + np.asarray(self.options.gaussian_offset, dtype=np.float64)
        return rng.normal(mean, self.options.gaussian_std)

    def candidate(self, asset: ObjectAsset, rng: np.random.Generator) -> tuple[np.ndarray, int]:
        """Draw one candidate pose ``T_world_object (4, 4)`` and the index of its surface."""
        k = _draw(self._surface_cdf, rng)
        surface = self.surfaces[k]
        body = self._body(asset)
        if self.options.orientation == "stable":
            i = _draw(body.pose_cdf, rng)
            R = body.poses[i].copy()
            R[:3, 3] = 0.0
        else:
            i = -1
            R = np.eye(4)
        T = yaw_matrix(rng.uniform(0.0, 2.0 * np.pi)) @ R
        xy = self._position(k, rng)
        com = T[:3, :3] @ body.com
        # a yaw leaves heights alone (the rotated z row is the pose's own, bit for bit), so the lowest point
        # depends on the pose only: computed once per pose, by the same product
        z_min = body.z_min.get(i)
        if z_min is None:
            z_min = body.z_min[i] = float((body.hull_vertices @ T[:3, :3].T)[:, 2].min())
        T[:3, 3] = [xy[0] - com[0], xy[1] - com[1], surface.height + self.options.lift - z_min]
        return T, k

    def place(self, asset: ObjectAsset, rng: np.random.Generator, *, name: str) -> tuple[np.ndarray, int] | PlacementFailure:
        """Try to place ``asset``; on success it is added to the scene's collision geometry.

        Returns:
            ``(T_world_object, surface_index)``, or a :class:`PlacementFailure` with the reasons.
        """
        reasons: Counter[str] = Counter()
        for _ in range(self.options.max_attempts):
            T, k = self.candidate(asset, rng)
            com = T[:3, :3] @ self._body(asset).com + T[:3, 3]
            if not shapely.contains_xy(self.surfaces[k].polygon, com[0], com[1]):
                reasons["centre of mass off the surface"] += 1
                continue
            if self.collides(asset, T, k):
                reasons["collision"] += 1
                continue
            self._add(asset, T)
            return T, k
        return PlacementFailure(name, asset.source, self.options.max_attempts, dict(reasons))
