"""Placement of objects on support surfaces.

A candidate pose: a surface chosen by area, a position from a 2D Gaussian around the polygon's centroid
(or uniform in the polygon), an orientation from the asset's stable poses (by probability) or upright, a
random yaw, and a small lift. It is kept only if the projected centre of mass lies in the support polygon
and the object collides with nothing already placed (python-fcl, each asset's BVH built once).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import fcl
import numpy as np
import shapely

from scenegen.assets import ObjectAsset
from scenegen.errors import UsageError
from scenegen.support import SupportSurface

__all__ = ["PlacementOptions", "PlacementFailure", "Placer", "yaw_matrix"]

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
        self._surface_p = areas / areas.sum()
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        self._objects: list[fcl.CollisionObject] = []
        self._add(support, T_world_support)

    def _add(self, asset: ObjectAsset, T: np.ndarray) -> None:
        obj = fcl.CollisionObject(asset.bvh, _fcl_transform(T))
        self._objects.append(obj)
        self.manager.registerObject(obj)
        self.manager.update()

    def collides(self, asset: ObjectAsset, T: np.ndarray) -> bool:
        """Whether ``asset`` at pose ``T`` touches anything placed so far (FCL)."""
        obj = fcl.CollisionObject(asset.bvh, _fcl_transform(T))
        data = fcl.CollisionData()
        self.manager.collide(obj, data, fcl.defaultCollisionCallback)
        return bool(data.result.is_collision)

    def _position(self, surface: SupportSurface, rng: np.random.Generator) -> np.ndarray:
        poly = surface.polygon
        if self.options.placement == "uniform":
            x0, y0, x1, y1 = poly.bounds
            for _ in range(100):
                p = rng.uniform([x0, y0], [x1, y1])
                if shapely.contains_xy(poly, p[0], p[1]):
                    return p
            return p
        c = poly.centroid
        mean = np.array([c.x, c.y]) + np.asarray(self.options.gaussian_offset, dtype=np.float64)
        return rng.normal(mean, self.options.gaussian_std)

    def candidate(self, asset: ObjectAsset, rng: np.random.Generator) -> tuple[np.ndarray, int]:
        """Draw one candidate pose ``T_world_object (4, 4)`` and the index of its surface."""
        k = int(rng.choice(len(self.surfaces), p=self._surface_p))
        surface = self.surfaces[k]
        if self.options.orientation == "stable":
            poses, probs = asset.stable_poses
            R = poses[int(rng.choice(len(probs), p=probs))].copy()
            R[:3, 3] = 0.0
        else:
            R = np.eye(4)
        T = yaw_matrix(rng.uniform(0.0, 2.0 * np.pi)) @ R
        xy = self._position(surface, rng)
        com = T[:3, :3] @ asset.com
        z_min = float((asset.hull_vertices @ T[:3, :3].T)[:, 2].min())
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
            com = T[:3, :3] @ asset.com + T[:3, 3]
            if not shapely.contains_xy(self.surfaces[k].polygon, com[0], com[1]):
                reasons["centre of mass off the surface"] += 1
                continue
            if self.collides(asset, T):
                reasons["collision"] += 1
                continue
            self._add(asset, T)
            return T, k
        return PlacementFailure(name, asset.source, self.options.max_attempts, dict(reasons))
