"""Object assets: load and check a mesh, scale it, mass properties, stable poses.

An :class:`ObjectAsset` is the one core record for an object: a scaled, checked mesh (metres) with its
physical constants. Derived values (mass properties, stable poses, FCL geometry) are computed once and
cached on the asset.
"""

from __future__ import annotations

import functools
import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from labels import GraspSet
from scenegen.errors import MeshError, UsageError

__all__ = [
    "ObjectAsset",
    "ObjectOptions",
    "load_mesh",
    "check_mesh",
    "repair_mesh",
    "stable_pose_hull",
    "com_inside_hull",
    "signed_volume",
    "STABLE_POSE_HULL_FACES",
    "WORK_MESH_FACES",
    "choose_scale",
    "MESH_SUFFIXES",
    "SIZE_RANGE",
    "PLAUSIBLE_SIZE",
    "DEFAULT_DENSITY",
    "DEFAULT_FRICTION",
]

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
#: The paper's rule for random sizes: longest bounding-box side uniform in this range (m).
SIZE_RANGE = (0.06, 0.35)
#: With no scale option, a mesh's longest side must lie in this range (m), else its units are not metres.
PLAUSIBLE_SIZE = (0.001, 10.0)
DEFAULT_DENSITY = 150.0
DEFAULT_FRICTION = 1.0


def _by_content(build):
    """A read-only property computed once per content of the asset's mesh (and its density), like trimesh's
    own caches: it is kept in the asset's ``_cache`` under the mesh's content hash, and recomputed when the
    mesh has been changed in place."""

    @functools.wraps(build)
    def get(self):
        key = (hash(self.mesh), self.density)
        if self._cache.get("_content") != key:  # first use, or the mesh changed: nothing derived holds
            self._cache.clear()
            self._cache["_content"] = key
        if build.__name__ not in self._cache:
            self._cache[build.__name__] = build(self)
        return self._cache[build.__name__]

    return property(get)


@dataclass(frozen=True)
class ObjectOptions:
    """How object meshes are loaded: the scale (at most one of ``scale``, a factor; ``size``, the longest
    side in m; ``random_size``, drawn from :data:`SIZE_RANGE`), ``repair``, ``keep_largest`` body, and the
    ``mesh_root`` that ACRONYM files' ``object/file`` paths are relative to. The one record that every loader
    (:func:`scenegen.sources.load_asset`, :func:`scenegen.demo.demo_asset`) and command takes and that
    datasets store."""

    scale: float | None = None
    size: float | None = None
    random_size: bool = False
    repair: bool = False
    keep_largest: bool = False
    mesh_root: str | None = None

    @classmethod
    def given(cls, options: ObjectOptions | None = None, **fields) -> ObjectOptions:
        """``options`` (default: the defaults) with ``fields`` replaced: what a loader taking a record and
        keyword overrides (``load_asset(path, options, size=0.1)``) loads with."""
        o = options or cls()
        return replace(o, **fields) if fields else o


@dataclass(eq=False)
class ObjectAsset:
    """A checked, scaled object mesh with its physical constants.

    Attributes:
        name: a short name (used as node and group name).
        mesh: the mesh in its own frame, already scaled (m).
        source: where it came from: a mesh path, an ACRONYM ``.h5`` path, or ``demo:<name>``.
        scale: the factor applied to the source mesh.
        density: kg/m^3. friction: Coulomb coefficient.
        grasps: grasps in the object frame, if known.
        mesh_file: for ``.h5`` sources, the mesh file the grasp file points to.
        keep_largest, repair: the intake options the mesh was loaded with (recorded in grasp files made
            from this asset, so later commands rebuild the same object).

    Derived values (mass properties, stable poses, hull, work mesh) are computed on first use and kept by the
    mesh's content: changing ``mesh`` in place makes them recompute. Live library objects (FCL BVHs, Warp
    arrays) are held by the stages that use them (``labels.collide.shared_bvh``), not by the asset.
    """

    name: str
    mesh: trimesh.Trimesh
    source: str
    scale: float = 1.0
    density: float = DEFAULT_DENSITY
    friction: float = DEFAULT_FRICTION
    grasps: GraspSet | None = None
    mesh_file: str | None = None
    keep_largest: bool = False
    repair: bool = False
    _cache: dict = field(default_factory=dict, repr=False)

    @_by_content
    def mass_properties(self) -> dict:
        """trimesh's mass properties at ``density``: mass (kg), volume (m^3), center_mass (3,), inertia (3,3)."""
        m = self.mesh.copy()
        m.density = self.density
        props = m.mass_properties
        return {k: np.array(getattr(props, k)) for k in ("mass", "volume", "center_mass", "inertia")}

    @property
    def mass(self) -> float:
        """kg."""
        return float(self.mass_properties["mass"])

    @property
    def volume(self) -> float:
        """m^3."""
        return float(self.mass_properties["volume"])

    @property
    def com(self) -> np.ndarray:
        """``(3,)`` centre of mass in the object frame (m)."""
        return np.asarray(self.mass_properties["center_mass"], dtype=np.float64)

    @property
    def inertia(self) -> np.ndarray:
        """``(3, 3)`` inertia tensor about the COM, object-frame axes (kg m^2)."""
        return np.asarray(self.mass_properties["inertia"], dtype=np.float64)

    @_by_content
    def stable_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Stable resting poses from trimesh, computed once per machine and mesh (cached on disk).

        Returns:
            ``(K, 4, 4)`` transforms that rest the mesh on the z = 0 plane and ``(K,)`` probabilities
            (summing to 1). trimesh's computation is deterministic here (no COM noise, one sample), and runs
            on the convex hull simplified to at most ``STABLE_POSE_HULL_FACES`` faces, so its work is bounded.

        Raises:
            MeshError: the centre of mass is not strictly inside the convex hull (a broken mesh).
        """
        from labels.diskcache import cached_arrays

        def build() -> dict[str, np.ndarray]:
            hull = stable_pose_hull(self.mesh)
            if not com_inside_hull(hull, self.com):
                # trimesh's stable-pose search does not end for a centre of mass on or outside the hull
                raise MeshError(
                    f"{self.source}: the centre of mass {np.round(self.com, 6).tolist()} is not inside the object's convex "
                    "hull, so the object has no stable resting pose (the mesh is broken; repair it, or use --orientation upright)"
                )
            T, p = trimesh.poses.compute_stable_poses(hull, center_mass=self.com, sigma=0.0, n_samples=1)
            T = np.asarray(T, dtype=np.float64)
            p = np.asarray(p, dtype=np.float64)
            if len(T) == 0 or p.sum() <= 0:
                T, p = np.eye(4)[None], np.ones(1)
            return {"T": T, "p": p / p.sum()}

        # once per machine and mesh (keyed by the mesh's vertices, faces and centre of mass)
        out = cached_arrays("stable_poses", 1, [self.mesh.vertices, self.mesh.faces, self.com, STABLE_POSE_HULL_FACES], build)
        return out["T"], out["p"]

    @_by_content
    def hull_vertices(self) -> np.ndarray:
        """``(V, 3)`` convex hull vertices (for resting heights)."""
        return np.asarray(self.mesh.convex_hull.vertices, dtype=np.float64)

    @_by_content
    def work_mesh(self) -> trimesh.Trimesh:
        """The mesh the stages that need speed use (grasp sampling, collision, simulation): ``mesh`` itself, or
        for a mesh of more than ``WORK_MESH_FACES`` faces, ``mesh`` decimated to that many by open3d's quadric
        decimation (where the result stays one closed body; else ``mesh``). ``mesh`` stays the object for
        mass properties, rendering and export."""
        if len(self.mesh.faces) <= WORK_MESH_FACES:
            return self.mesh
        small = decimate(self.mesh, WORK_MESH_FACES)
        if small.is_watertight and small.body_count == 1 and signed_volume(small) > 0:
            log.info("%s: %d faces, decimated to %d for sampling, collision and simulation", self.source, len(self.mesh.faces), len(small.faces))
            return small
        log.warning("%s: decimation to %d faces did not stay closed; the full mesh is used", self.source, WORK_MESH_FACES)
        return self.mesh


#: Meshes with more faces are decimated to this many for sampling, collision and simulation (``work_mesh``).
WORK_MESH_FACES = 50_000

#: Stable poses are computed on the convex hull decimated to at most this many faces (bounded work: a
#: 327,680-face sphere's hull has 163,842 vertices, on which trimesh's search does not finish in minutes).
#: Up to here trimesh's search on the hull itself takes about 0.1 ms per face (0.29 s for the demo bowl's
#: 2,764; 2.7 s at worst, a 5,120-face sphere whose every face is a stable pose), less than importing open3d
#: for the decimation (about 1.1 s, once per process).
STABLE_POSE_HULL_FACES = 3000


def stable_pose_hull(mesh: trimesh.Trimesh, *, max_faces: int = STABLE_POSE_HULL_FACES) -> trimesh.Trimesh:
    """The convex hull of ``mesh``, decimated by open3d's quadric decimation to at most ``max_faces`` faces
    (and made convex again) when it has more."""
    hull = mesh.convex_hull
    if len(hull.faces) <= max_faces:
        return hull
    return decimate(hull, max_faces).convex_hull


def decimate(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """``mesh`` simplified to about ``faces`` faces by open3d's quadric decimation (deterministic); the caller
    checks whether the result is still closed."""
    import open3d as o3d

    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces))
    d = m.simplify_quadric_decimation(target_number_of_triangles=faces)
    return trimesh.Trimesh(np.asarray(d.vertices).copy(), np.asarray(d.triangles).copy(), process=True)


def com_inside_hull(hull: trimesh.Trimesh, point: np.ndarray, *, margin: float = 1e-9) -> bool:
    """Whether ``point`` ``(3,)`` lies inside the convex ``hull`` by more than ``margin`` times its size from
    every face plane (outward normals)."""
    v0 = hull.vertices[hull.faces[:, 0]]
    depth = np.einsum("ij,ij->i", hull.face_normals, v0 - np.asarray(point, dtype=np.float64))
    return bool(np.isfinite(depth).all() and depth.min() > margin * float(hull.extents.max()))


def signed_volume(mesh: trimesh.Trimesh) -> float:
    """Volume enclosed by the faces as wound (m^3): negative for a mesh whose faces point inwards."""
    tri = mesh.triangles
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


#: Largest vertex coordinate a mesh file may hold (file units): trimesh merges vertices on a 1e-8 grid in int64,
#: which overflows beyond about 9e10; an object 1e9 units across is no object in any unit (1000 km in mm).
MAX_COORDINATE = 1e9


def check_mesh(mesh: trimesh.Trimesh, *, where: str, keep_largest: bool = False, repair: bool = False) -> trimesh.Trimesh:
    """Check a mesh and return it (possibly its largest body or a repaired copy).

    Checks: non-empty, finite vertices, one connected component (or the largest kept, with a warning,
    when ``keep_largest``), watertight (or repaired when ``repair``).

    Raises:
        MeshError: naming ``where`` and the problem.
    """
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshError(f"{where}: the mesh is empty (no faces)")
    if not np.isfinite(mesh.vertices).all():
        raise MeshError(f"{where}: the mesh has NaN or infinite vertex coordinates")
    biggest = float(np.abs(mesh.vertices).max())
    if biggest > MAX_COORDINATE:
        raise MeshError(
            f"{where}: vertex coordinates reach {biggest:.3g} file units (at most {MAX_COORDINATE:.0e}): no object "
            "is that large in any unit, and its vertices cannot be merged at that magnitude; rescale the file"
        )
    mesh = mesh.copy()
    mesh.process(validate=False)
    # textured exports repeat a vertex along UV and normal seams: one position is one vertex, whatever its
    # UV or normal, else one closed body reads as several open ones
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.remove_unreferenced_vertices()
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        if not keep_largest:
            raise MeshError(f"{where}: the mesh has {len(parts)} connected components, expected 1 (use --keep-largest)")
        areas = [p.area for p in parts]
        mesh = parts[int(np.argmax(areas))]
        log.warning("%s: %d connected components, kept the largest", where, len(parts))
    if not mesh.is_watertight:
        if not repair:
            raise MeshError(f"{where}: the mesh is not watertight (use --repair)")
        mesh = repair_mesh(mesh, where=where)
    trimesh.repair.fix_normals(mesh)  # one winding throughout, facing out
    if signed_volume(mesh) < 0:  # an inside-out body: every face turned round
        mesh.invert()
    if not signed_volume(mesh) > 0:
        raise MeshError(f"{where}: the mesh encloses no volume")
    # a fresh mesh from the oriented faces alone: normals read from the file (which keep pointing the old way
    # after the faces are turned) are dropped and derived again from the winding
    return trimesh.Trimesh(np.asarray(mesh.vertices).copy(), np.asarray(mesh.faces).copy(), process=False)


#: Repair tolerances, as fractions of the input's longest side: two-sided Hausdorff distance (sampled) and
#: the growth of each side of the bounding box; a repaired body thinner than ``REPAIR_MIN_THICKNESS`` cells
#: of the voxel grid is a surface, not an object, and is refused.
REPAIR_HAUSDORFF = 0.02
REPAIR_BOUNDS = 0.02
REPAIR_MIN_THICKNESS = 2.5


def _distance_to(surface: trimesh.Trimesh, source: trimesh.Trimesh, *, samples: int = 4000) -> float:
    """The largest distance from evenly spaced samples of ``source``'s surface to ``surface`` (m): the
    one-sided Hausdorff distance, deterministic."""
    from trimesh.proximity import closest_point

    pts = trimesh.sample.sample_surface_even(source, samples, seed=0)[0]
    return float(closest_point(surface, pts)[1].max())


def _repair_problem(fixed: trimesh.Trimesh, mesh: trimesh.Trimesh, pitch: float) -> str | None:
    """What is wrong with ``fixed`` as a repair of ``mesh`` (None: nothing); see :func:`repair_mesh`."""
    size = float(mesh.extents.max())
    if not (np.isfinite(fixed.vertices).all() and fixed.is_watertight and fixed.body_count == 1 and signed_volume(fixed) > 0):
        return "the result is not one closed body"
    grow = REPAIR_BOUNDS * size + pitch
    if (np.abs(fixed.bounds - mesh.bounds) > grow).any():
        return f"its bounds differ from the input's by more than {grow:.3g}"
    thickness = float(np.min(fixed.bounding_box_oriented.primitive.extents))
    if thickness < REPAIR_MIN_THICKNESS * pitch:
        return f"the body is {thickness:.3g} thick (its smallest side), a surface rather than an object: give a mesh with some thickness"
    hull = mesh.convex_hull
    if fixed.volume > hull.volume + grow * hull.area:
        return "its volume exceeds the input's convex hull"
    h = max(_distance_to(fixed, mesh), _distance_to(mesh, fixed))  # both ways: no patch far from the input either
    if h > REPAIR_HAUSDORFF * size:
        return f"its Hausdorff distance from the input is {h:.3g} ({h / size:.1%} of the size; at most {REPAIR_HAUSDORFF:.0%})"
    if not com_inside_hull(fixed.convex_hull, fixed.center_mass):
        return "its centre of mass is not inside its convex hull"
    return None


def repair_mesh(mesh: trimesh.Trimesh, *, where: str, resolution: int = 128, max_faces: int = 20000) -> trimesh.Trimesh:
    """Make a mesh one closed, manifold body close to the input, or raise.

    Tried in order, the first result that passes the checks below is returned:

    1. trimesh's hole filling (exact: closes triangular and quad holes);
    2. open3d's hole filling (VTK's, closes larger boundary loops) with the input's vertices put back (open3d
       0.20 returns the first of them overwritten by uninitialised memory), then 1. again;
    3. volumetric remeshing, in the spirit of ACRONYM's watertight conversion (Huang et al. 2018): the surface
       is voxelised at ``resolution`` cells along its longest side, closed morphologically (dilate, fill,
       erode by 2 cells, so holes up to ~4 cells close and an open surface becomes a thin closed wall), its
       boundary extracted by marching cubes, the largest closed body kept and decimated (open3d's quadric
       decimation) to at most ``max_faces`` faces where it stays closed.

    Checks against the input: finite, one closed body; two-sided Hausdorff distance (sampled) at most
    ``REPAIR_HAUSDORFF`` of the longest side, so a patch over a large opening (a lid on an open-topped
    cylinder) does not pass and such a surface becomes a thin closed wall (a cup) instead; each side of the bounding box within ``REPAIR_BOUNDS`` of it
    plus one cell; volume at most the input's convex hull's (grown by that margin); the centre of mass inside
    its convex hull; a thickness (smallest side of its oriented bounding box) of at least
    ``REPAIR_MIN_THICKNESS`` cells (the repair runs in the file's units, before scaling). Every step is
    deterministic (same input, same bytes).

    Raises:
        MeshError: no step gives a body that passes, naming ``where`` and what the last one got wrong.
    """
    size = float(mesh.extents.max())
    pitch = size / resolution
    fixed = mesh.copy()
    trimesh.repair.fix_normals(fixed)
    trimesh.repair.fill_holes(fixed)
    if _repair_problem(fixed, mesh, pitch) is None:
        log.info("%s: repaired by filling holes", where)
        return fixed
    import open3d as o3d

    V = np.array(mesh.vertices, dtype=np.float64, order="C")
    t = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(V), o3d.core.Tensor(np.array(mesh.faces, dtype=np.int64, order="C")))
    t = t.fill_holes(hole_size=1e9)
    v = t.vertex.positions.numpy().copy()
    # open3d 0.20's fill_holes overwrites the first vertex (and a half) with uninitialised memory; it adds
    # triangles between existing vertices, so the input's own vertices are put back in their places
    v[: len(V)] = V
    fixed = trimesh.Trimesh(v, t.triangle.indices.numpy().copy(), process=False)
    fixed.process(validate=False)
    trimesh.repair.fill_holes(fixed)  # the small gaps VTK leaves
    trimesh.repair.fix_normals(fixed)
    if _repair_problem(fixed, mesh, pitch) is None:
        log.info("%s: repaired by open3d hole filling", where)
        return fixed
    from scipy import ndimage

    # voxelise with open3d (C++; trimesh's subdivision voxeliser takes ~10 s on a 128-cell grid)
    vg = o3d.geometry.VoxelGrid.create_from_triangle_mesh(
        o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.faces)), voxel_size=pitch
    )
    cells = np.array([v.grid_index for v in vg.get_voxels()], dtype=np.int64).reshape(-1, 3)
    if len(cells) == 0:
        raise MeshError(f"{where}: repair failed, the mesh covers no voxel")
    pad = 4
    grid = np.zeros(cells.max(axis=0) + 1, dtype=bool)
    grid[tuple(cells.T)] = True
    grid = np.pad(grid, pad)
    grid = ndimage.binary_dilation(grid, iterations=2)
    grid = ndimage.binary_fill_holes(grid)
    grid = ndimage.binary_erosion(grid, iterations=2)
    fixed = trimesh.voxel.ops.matrix_to_marching_cubes(grid, pitch=1.0)
    fixed.apply_translation([-pad, -pad, -pad])
    index_to_point = np.eye(4)  # cell (i, j, k) has its centre at origin + (index + 1/2) * pitch
    index_to_point[:3, :3] *= pitch
    index_to_point[:3, 3] = np.asarray(vg.origin) + 0.5 * pitch
    fixed.apply_transform(index_to_point)
    parts = [p for p in fixed.split(only_watertight=True) if signed_volume(p) > 0]
    if not parts:
        raise MeshError(f"{where}: repair failed, voxel remeshing left no closed body")
    fixed = parts[int(np.argmax([p.volume for p in parts]))]
    if len(fixed.faces) > max_faces:
        small = decimate(fixed, max_faces)
        if small.is_watertight and small.body_count == 1:
            fixed = small
    trimesh.repair.fix_normals(fixed)
    problem = _repair_problem(fixed, mesh, pitch)
    if problem is not None:
        raise MeshError(f"{where}: repair failed: {problem}")
    log.info("%s: repaired by voxel remeshing (pitch %.4g)", where, pitch)
    return fixed


def load_mesh(path: str | os.PathLike[str], *, keep_largest: bool = False, repair: bool = False) -> trimesh.Trimesh:
    """Load and check a mesh file (OBJ, STL, PLY, OFF, GLB/GLTF); scenes are merged into one mesh.

    Raises:
        MeshError: missing or unreadable file, unknown format, or a failed check (see :func:`check_mesh`).
    """
    from labels.pathcheck import not_a_file

    path = Path(path)
    problem = not_a_file(path)
    if problem:
        raise MeshError(problem)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {path.suffix!r} (use one of {', '.join(MESH_SUFFIXES)})")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read mesh ({e.__class__.__name__}: {e})") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"{path}: the file holds no triangle mesh")
    return check_mesh(mesh, where=str(path), keep_largest=keep_largest, repair=repair)


def choose_scale(
    mesh: trimesh.Trimesh,
    *,
    scale: float | None = None,
    size: float | None = None,
    random_size: bool = False,
    rng: np.random.Generator | None = None,
    where: str = "mesh",
) -> float:
    """The scale factor for a mesh.

    Args:
        scale: an explicit factor.
        size: target longest bounding-box side (m).
        random_size: draw the longest side uniformly from :data:`SIZE_RANGE` (needs ``rng``).
        (none of them): 1.0 - the mesh keeps its own units.

    Raises:
        UsageError: more than one option, a non-positive value, or a result whose longest side is outside
            :data:`PLAUSIBLE_SIZE`.
    """
    given = [scale is not None, size is not None, bool(random_size)]
    if sum(given) > 1:
        raise UsageError(f"{where}: give at most one of scale, size and random size")
    extent = float(np.max(mesh.extents))

    def plausible(factor: float, what: str) -> float:
        # the same bounds as a file read in its own units: a table-top object or a table, in metres
        side = extent * factor
        if not PLAUSIBLE_SIZE[0] <= side <= PLAUSIBLE_SIZE[1]:
            raise UsageError(
                f"{where}: {what} makes its longest side {side:g} m, outside {PLAUSIBLE_SIZE[0] * 1000:g} mm - "
                f"{PLAUSIBLE_SIZE[1]:g} m"
            )
        return factor

    if scale is not None:
        if not (np.isfinite(scale) and scale > 0):
            raise UsageError(f"{where}: scale must be a positive number, got {scale}")
        return plausible(float(scale), f"scale {scale:g}")
    if size is not None:
        if not (np.isfinite(size) and size > 0):
            raise UsageError(f"{where}: size must be a positive length in metres, got {size}")
        return plausible(float(size) / extent, f"size {size:g} m")
    if random_size:
        if rng is None:
            raise UsageError("random size needs a numpy Generator")
        return float(rng.uniform(*SIZE_RANGE)) / extent
    return 1.0
