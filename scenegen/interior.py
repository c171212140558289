"""A sure test of overlap between placed solids, before FCL: cells wholly inside each solid, and surface probes.

Most candidate poses a placer draws overlap an object already placed (about 19 in 20 on a table of mugs), and
FCL's mesh-against-mesh test costs 100-400 us each. This module answers "surely overlapping" for most of them
in one vectorised step, and "don't know" otherwise, when FCL decides as before, so placements come out the
same:

- :func:`interior_cells`: a voxel grid of a closed, one-body mesh in which a cell is marked when no triangle's
  bounding box (grown by a hair) meets it and it lies in a region enclosed by the surface. Such a cell holds
  no surface point, so the whole cell lies strictly inside the solid.
- :func:`surface_probes`: a fixed set of points on a one-body mesh's surface.
- :class:`OverlapProbe`: the placed objects' grids; ``surely_overlaps(probes, T, volume)`` is True when a
  probe of the candidate lies in a marked cell of a placed object, and either the candidate's solid is at least
  as large or another of its probes lies outside that object's grid. The candidate's surface is one connected
  piece with a point strictly inside the placed solid; it either crosses that solid's surface (the two meshes'
  triangles meet, which is what FCL reports) or lies wholly inside it, which a solid at least as large cannot
  and a probe outside rules out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

__all__ = ["InteriorCells", "OverlapProbe", "interior_cells", "surface_probes"]

#: Cells along the mesh's longest bounding-box side.
CELLS_ALONG = 96
#: Probe points per mesh.
PROBES = 256


@dataclass(frozen=True)
class InteriorCells:
    """A grid over a mesh's bounds (mesh frame): ``lo`` ``(3,)`` the grid's corner (m), ``pitch`` the cell
    side (m), ``shape`` ``(3,)`` cells per axis, ``inside`` ``(X * Y * Z,)`` bool, C order: cells wholly
    inside the solid."""

    lo: np.ndarray
    pitch: float
    shape: np.ndarray
    inside: np.ndarray


def _build(vertices: np.ndarray, faces: np.ndarray) -> dict[str, np.ndarray]:
    from scipy import ndimage

    from labels.raycast import RayCaster

    lo_b, hi_b = vertices.min(axis=0), vertices.max(axis=0)
    pitch = float((hi_b - lo_b).max()) / CELLS_ALONG
    lo = lo_b - 2.0 * pitch  # a layer of empty cells all round: the grid's border is outside
    shape = np.ceil((hi_b + 2.0 * pitch - lo) / pitch).astype(np.int64)
    tri = vertices[faces]  # (F, 3, 3)
    grow = 1e-3 * pitch + 1e-9  # a triangle on a cell face marks both cells
    a = np.clip(np.floor((tri.min(axis=1) - grow - lo) / pitch).astype(np.int64), 0, shape - 1)
    b = np.clip(np.floor((tri.max(axis=1) + grow - lo) / pitch).astype(np.int64), 0, shape - 1)
    ext = b - a + 1
    touched = np.zeros(shape, dtype=bool)
    # every cell of every triangle's box: the triangles grouped by box size, one fancy-index write per group
    sizes, group = np.unique(ext, axis=0, return_inverse=True)
    for g, e in enumerate(sizes):
        off = np.stack(np.meshgrid(*[np.arange(k) for k in e], indexing="ij"), axis=-1).reshape(-1, 3)
        idx = (a[group.reshape(-1) == g][:, None, :] + off[None]).reshape(-1, 3)
        touched[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    # untouched cells hold no surface: each region of them (face-connected) is wholly inside or outside; those
    # that reach the grid's border are outside, the rest are enclosed by the (closed, connected) surface
    labels, count = ndimage.label(~touched)
    border = np.unique(np.concatenate([labels[[0, -1]].ravel(), labels[:, [0, -1]].ravel(), labels[:, :, [0, -1]].ravel()]))
    enclosed = np.setdiff1d(np.arange(1, count + 1), border)
    # a pocket of the outside sealed off by the marked cells (a slot narrower than a few cells) is enclosed too:
    # each region is kept only if the centres of up to 5 of its cells (each at least half a cell from the
    # surface) are inside the mesh by the ray test
    if len(enclosed):
        flat = labels.reshape(-1)
        order = np.argsort(flat, kind="stable")
        starts = np.searchsorted(flat[order], enclosed)
        ends = np.searchsorted(flat[order], enclosed, side="right")
        picks = [order[s : min(e, s + 5)] for s, e in zip(starts, ends)]
        centres = lo + (np.column_stack(np.unravel_index(np.concatenate(picks), tuple(shape))) + 0.5) * pitch
        inside_pt = RayCaster([trimesh.Trimesh(vertices, faces, process=False)]).inside(centres)
        owner = np.repeat(np.arange(len(enclosed)), [len(p) for p in picks])
        bad = np.unique(owner[~inside_pt])
        enclosed = np.delete(enclosed, bad)
    inside = np.isin(labels, enclosed)
    return {"lo": lo, "pitch": np.float64(pitch), "shape": shape, "inside": inside.reshape(-1)}


#: Cells and probes made in this process, by mesh content (bounded: the oldest go first).
_MADE: dict = {}


def _by_content(kind: str, mesh: trimesh.Trimesh, make):
    key = (kind, hash(mesh), len(mesh.vertices), len(mesh.faces))
    if key not in _MADE:
        _MADE[key] = make()
        while len(_MADE) > 64:
            del _MADE[next(iter(_MADE))]
    return _MADE[key]


def interior_cells(mesh: trimesh.Trimesh) -> InteriorCells | None:
    """The cells wholly inside ``mesh``'s solid, or None when it is not one closed body (no inside to trust).
    Built once per machine and mesh content (``labels.diskcache``; about 0.1 s for a 2,300-face mug) and kept
    in this process."""

    def make() -> InteriorCells | None:
        from labels.diskcache import cached_arrays

        if not (mesh.is_watertight and mesh.body_count == 1):
            return None
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces, dtype=np.int64)
        out = cached_arrays("interior_cells", 2, [v, f, CELLS_ALONG], lambda: _build(v, f))
        return InteriorCells(out["lo"], float(out["pitch"]), out["shape"].astype(np.int64), out["inside"].astype(bool))

    return _by_content("cells", mesh, make)


def surface_probes(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """``(PROBES, 3)`` points on ``mesh``'s surface (mesh frame; a fixed sample, the same for the same mesh), or
    None when the mesh is not one body (the sure test needs a connected surface)."""

    def make() -> np.ndarray | None:
        if mesh.body_count != 1:
            return None
        pts, _ = trimesh.sample.sample_surface(mesh, PROBES, seed=0)
        return np.asarray(pts, dtype=np.float64)

    return _by_content("probes", mesh, make)


class OverlapProbe:
    """The placed objects' interior cells, for :meth:`surely_overlaps`."""

    def __init__(self) -> None:
        self._grids: dict[int, int] = {}  # id(cells) -> offset of its cells in _inside
        self._keep: list[InteriorCells] = []  # the grids registered (keeps their ids valid)
        self._inside = np.zeros(0, dtype=bool)
        self._rows: list[tuple] = []  # per placed object: world -> cell coordinates (3, 4), top cell (3,), strides (3,), offset, volume
        self._stacked: tuple | None = None

    def add(self, cells: InteriorCells | None, T_world_object: np.ndarray, volume: float) -> None:
        """Register a placed object's cells at its pose ``(4, 4)``, with its solid's ``volume`` (m^3); None (no
        cells) is skipped."""
        if cells is None:
            return
        if id(cells) not in self._grids:
            self._grids[id(cells)] = len(self._inside)
            self._keep.append(cells)
            self._inside = np.concatenate([self._inside, cells.inside])
        M = np.linalg.inv(T_world_object)[:3] / cells.pitch
        M[:, 3] -= cells.lo / cells.pitch
        stride = np.array([cells.shape[1] * cells.shape[2], cells.shape[2], 1], dtype=np.float64)
        self._rows.append((M, (cells.shape - 1).astype(np.float64), stride, float(self._grids[id(cells)]), float(volume)))
        self._stacked = None

    def surely_overlaps(self, probes: np.ndarray | None, T_world_object: np.ndarray, volume: float) -> bool:
        """Whether the object with surface ``probes`` ``(P, 3)`` at pose ``(4, 4)`` and solid ``volume`` (m^3)
        surely overlaps a placed one. False means "not known", not "free".

        A probe strictly inside a placed solid means the candidate's connected surface crosses that solid's
        surface, or lies wholly inside the solid; the second needs a smaller solid (and, for any other placed
        object, a probe outside its grid rules it out)."""
        if probes is None or not self._rows:
            return False
        if self._stacked is None:
            M, top, stride, offset, vol = (np.stack(x) for x in zip(*self._rows))
            self._stacked = (M[:, :, :3], M[:, :, 3:], top[:, :, None], stride[:, None, :], offset[:, None], vol)
        R, t, top, stride, offset, vol = self._stacked
        world = T_world_object[:3, :3] @ probes.T + T_world_object[:3, 3:]  # (3, P)
        # cell coordinates (K, 3, P), truncated and clipped to the grid: a coordinate outside it lands in the
        # grid's outer layers, which are never inside (InteriorCells keeps two empty layers all round)
        c = R @ world
        c += t
        np.trunc(c, out=c)
        np.maximum(c, 0.0, out=c)
        np.minimum(c, top, out=c)
        flat = (stride @ c)[:, 0] + offset  # (K, P), exact in float64
        hit = self._inside[flat.astype(np.int64)].any(axis=1)  # (K,)
        if not hit.any():
            return False
        if (hit & (vol <= volume)).any():
            return True
        # a smaller candidate might lie wholly inside a larger solid: then a probe outside that grid rules it out
        outside = ((c == 0.0) | (c == top)).any(axis=1).any(axis=1)
        return bool((hit & outside).any())
