"""Support surfaces: upward-facing facets of a support mesh, as eroded polygons.

A facet qualifies when its normal is within ``normal_tolerance`` of up (-gravity, +z) and its area is at
least ``min_area``. Its outline is the union of its triangles projected on the horizontal plane, eroded by
``clearance``. Rays cast upward from a grid inside it measure the free height above it, which tells a
surface open from above (a table top) from one under an overhang (a table's lower shelf).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon
from trimesh.ray.ray_triangle import RayMeshIntersector

from scenegen.errors import SupportError

__all__ = ["SupportSurface", "find_support_surfaces", "select_surfaces"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SupportSurface:
    """One horizontal support surface, world frame.

    Attributes:
        polygon: the eroded outline in world x-y (shapely Polygon, m).
        height: world z of the surface (m).
        facet_area: area of the facet before erosion (m^2).
        free_height: smallest clear height above the surface, over a grid of points (m; inf when open).
    """

    polygon: Polygon
    height: float
    facet_area: float
    free_height: float

    @property
    def area(self) -> float:
        """Area of the eroded polygon (m^2)."""
        return float(self.polygon.area)

    @property
    def is_open(self) -> bool:
        """Nothing of the support lies above it."""
        return bool(np.isinf(self.free_height))


def _grid_points(polygon: Polygon, count: int) -> np.ndarray:
    """About ``count`` points on a regular grid inside ``polygon``: ``(P, 2)``."""
    x0, y0, x1, y1 = polygon.bounds
    step = max(np.sqrt(polygon.area / max(count, 1)), 1e-4)
    xs = np.arange(x0 + step / 2, x1, step)
    ys = np.arange(y0 + step / 2, y1, step)
    pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    inside = shapely.contains_xy(polygon, pts[:, 0], pts[:, 1]) if len(pts) else np.zeros(0, bool)
    pts = pts[inside]
    if len(pts) == 0:
        c = polygon.representative_point()
        pts = np.array([[c.x, c.y]])
    return pts


def find_support_surfaces(
    mesh: trimesh.Trimesh,
    *,
    normal_tolerance: float = np.deg2rad(5.0),
    min_area: float = 0.01,
    clearance: float = 0.02,
    rays: int = 200,
) -> list[SupportSurface]:
    """All upward-facing support surfaces of a mesh given in the world frame.

    Args:
        mesh: the support mesh, world frame (m), +z up.
        normal_tolerance: largest angle between a facet normal and +z (rad).
        min_area: smallest facet area (m^2).
        clearance: erosion of the outline (m): object centres stay this far from edges.
        rays: about how many upward rays measure the free height of each surface.

    Returns:
        Surfaces sorted from the highest down.
    """
    up = np.array([0.0, 0.0, 1.0])
    groups = [np.asarray(f) for f in mesh.facets]
    in_facet = np.zeros(len(mesh.faces), dtype=bool)
    for f in groups:
        in_facet[f] = True
    groups += [np.array([i]) for i in np.flatnonzero(~in_facet)]
    normals = mesh.face_normals
    areas = mesh.area_faces
    cos_tol = np.cos(normal_tolerance)
    # trimesh's float64 ray-triangle test, not mesh.ray (Embree's float32 when embreex is installed)
    rays_up = RayMeshIntersector(mesh)
    surfaces = []
    for faces in groups:
        n = normals[faces].mean(axis=0)
        n /= np.linalg.norm(n)
        area = float(areas[faces].sum())
        if n @ up < cos_tol or area < min_area:
            continue
        tris = mesh.triangles[faces]
        outline = shapely.union_all([Polygon(t[:, :2]) for t in tris]).buffer(0)
        if outline.geom_type == "MultiPolygon":
            outline = max(outline.geoms, key=lambda g: g.area)
        eroded = outline.buffer(-clearance)
        if eroded.is_empty:
            continue
        if eroded.geom_type == "MultiPolygon":
            eroded = max(eroded.geoms, key=lambda g: g.area)
        height = float(tris[:, :, 2].mean())
        pts = _grid_points(eroded, rays)
        origins = np.column_stack([pts, np.full(len(pts), height + 1e-4)])
        dirs = np.tile(up, (len(pts), 1))
        locs, ray_idx, _ = rays_up.intersects_location(origins, dirs, multiple_hits=False)
        free = float(np.min(locs[:, 2] - height)) if len(locs) else np.inf
        surfaces.append(SupportSurface(eroded, height, area, free))
    surfaces.sort(key=lambda s: -s.height)
    return surfaces


def select_surfaces(
    surfaces: list[SupportSurface], *, min_free_height: float | None = None, where: str = "support"
) -> list[SupportSurface]:
    """The surfaces objects may be placed on.

    Args:
        surfaces: from :func:`find_support_surfaces`.
        min_free_height: None (default): only surfaces open from above. A length (m): every surface with
            at least that much free height above it (shelves).

    Raises:
        SupportError: none qualifies.
    """
    if not surfaces:
        raise SupportError(f"{where}: no horizontal surface large enough to support objects")
    if min_free_height is None:
        chosen = [s for s in surfaces if s.is_open]
        reason = "open from above"
    else:
        chosen = [s for s in surfaces if s.free_height >= min_free_height]
        reason = f"with {min_free_height} m free above"
    if not chosen:
        raise SupportError(f"{where}: {len(surfaces)} horizontal surface(s) but none {reason}")
    return chosen
