"""The sure-overlap test placement runs before FCL (scenegen.interior): never a claim FCL would not make."""

import fcl
import numpy as np
import pytest
import trimesh

from labels import shared_bvh
from scenegen import PlacementOptions, demo_asset, demo_table, make_scene
from scenegen.interior import OverlapProbe, interior_cells, surface_probes
from scenegen.placement import yaw_matrix


def _cell_corners(cells, k: np.ndarray) -> np.ndarray:
    """The 8 corners of each cell of ``k`` ``(N, 3)`` indices, ``(N * 8, 3)``."""
    offsets = np.array([[i, j, l] for i in (0, 1) for j in (0, 1) for l in (0, 1)], dtype=np.float64)
    return (cells.lo + (k[:, None, :] + offsets[None]) * cells.pitch).reshape(-1, 3)


@pytest.mark.parametrize("name", ["mug", "bowl", "bottle", "box"])
def test_marked_cells_lie_wholly_inside_the_solid(name):
    """Every corner of every marked cell is inside the mesh and farther from its surface than a hair; and the
    cells fill much of the solid (a box: its inner part within two cells of the faces)."""
    mesh = demo_asset(name).mesh
    cells = interior_cells(mesh)
    assert cells is not None
    k = np.argwhere(cells.inside.reshape(tuple(cells.shape)))
    assert len(k) > 0
    corners = _cell_corners(cells, k[np.random.default_rng(0).permutation(len(k))[:400]])
    assert mesh.contains(corners).all()
    _, distance, _ = trimesh.proximity.closest_point(mesh, corners)
    assert distance.min() > 1e-5
    if name == "box":
        assert len(k) * cells.pitch**3 > 0.6 * mesh.volume


def test_a_cavity_behind_a_pinhole_is_not_taken_for_inside():
    """A hollow block whose 5 cm cavity opens to the outside through a 0.6 mm channel: one closed body, and the
    cavity is outside its solid. The channel's cells are all marked by its walls, so the cavity's cells form a
    region the flood fill cannot reach from the border; the ray test must leave it out."""
    outer = trimesh.creation.box(extents=[0.08, 0.08, 0.08])
    cavity = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    channel = trimesh.creation.cylinder(radius=0.0003, segment=[[0, 0, 0.0], [0, 0, 0.05]], sections=12)
    mesh = trimesh.boolean.difference([outer, trimesh.boolean.union([cavity, channel], engine="manifold")], engine="manifold")
    assert mesh.is_watertight and mesh.body_count == 1
    cells = interior_cells(mesh)
    k = np.argwhere(cells.inside.reshape(tuple(cells.shape)))
    assert len(k) > 0
    centres = cells.lo + (k + 0.5) * cells.pitch
    assert not (np.abs(centres) < 0.025).all(axis=1).any()  # no marked cell in the cavity
    assert mesh.contains(_cell_corners(cells, k[np.random.default_rng(0).permutation(len(k))[:400]])).all()


def test_open_or_split_meshes_get_no_cells():
    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)
    two = trimesh.util.concatenate([box, box.copy().apply_translation([0.2, 0, 0])])
    assert interior_cells(open_box) is None
    assert interior_cells(two) is None and surface_probes(two) is None


def _fcl_collide(bvh, Ta, Tb) -> bool:
    r = fcl.CollisionResult()
    fcl.collide(fcl.CollisionObject(bvh, fcl.Transform(Ta[:3, :3], Ta[:3, 3])), fcl.CollisionObject(bvh, fcl.Transform(Tb[:3, :3], Tb[:3, 3])), fcl.CollisionRequest(), r)
    return bool(r.is_collision)


def test_sure_overlap_only_where_fcl_finds_a_collision_and_most_of_them():
    """1,500 random poses of one demo mug against another: every "sure" is an FCL collision, and most of FCL's
    collisions are told surely."""
    asset = demo_asset("mug")
    mesh = asset.mesh
    bvh, cells, probes = shared_bvh(mesh), interior_cells(mesh), surface_probes(mesh)
    probe = OverlapProbe()
    probe.add(cells, np.eye(4), mesh.volume)
    rng = np.random.default_rng(0)
    sure, hit = [], []
    for _ in range(1500):
        T = yaw_matrix(rng.uniform(0, 2 * np.pi))
        T[:3, :3] = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3] if rng.random() < 0.3 else T[:3, :3]
        T[:3, 3] = rng.uniform(-0.09, 0.09, 3)
        sure.append(probe.surely_overlaps(probes, T, mesh.volume))
        hit.append(_fcl_collide(bvh, np.eye(4), T))
    sure, hit = np.array(sure), np.array(hit)
    assert hit.sum() > 300
    assert not (sure & ~hit).any()
    assert sure[hit].mean() > 0.6


def test_an_object_wholly_inside_a_larger_solid_is_not_claimed():
    """A small cube inside a large solid block: their surfaces never meet, so FCL finds no collision; the
    probes all lie in the block's inside cells, yet the test must not say "sure" (the smaller solid may be
    contained); with the small cube poking out of the block, it does."""
    block = trimesh.creation.box(extents=[0.2, 0.2, 0.2])
    cube = trimesh.creation.box(extents=[0.02, 0.02, 0.02])
    probe = OverlapProbe()
    probe.add(interior_cells(block), np.eye(4), block.volume)
    probes = surface_probes(cube)
    inside = np.eye(4)
    assert not probe.surely_overlaps(probes, inside, cube.volume)
    poking = np.eye(4)
    poking[0, 3] = 0.1  # half out through the +x face
    assert probe.surely_overlaps(probes, poking, cube.volume)


@pytest.mark.parametrize("placement,orientation", [("gaussian", "stable"), ("uniform", "upright")])
def test_scenes_are_the_same_with_and_without_the_sure_test(monkeypatch, placement, orientation):
    """The test only spares FCL calls: demo scenes of 12 objects come out bit for bit the same when it always
    says "don't know"."""
    objs = [demo_asset(n) for n in ("mug", "bowl", "bottle", "box", "cylinder", "mug")] * 2
    opts = PlacementOptions(placement=placement, orientation=orientation, gaussian_std=0.05)
    fast = [make_scene(demo_table(), objs, rng=np.random.default_rng(s), options=opts) for s in range(3)]
    calls = []
    real = OverlapProbe.surely_overlaps
    monkeypatch.setattr(OverlapProbe, "surely_overlaps", lambda self, *a: calls.append(real(self, *a)) and False)
    slow = [make_scene(demo_table(), objs, rng=np.random.default_rng(s), options=opts) for s in range(3)]
    assert sum(calls) >= 5  # the sure test had work to do
    for a, b in zip(fast, slow):
        assert [o.name for o in a.placed] == [o.name for o in b.placed]
        for x, y in zip(a.placed, b.placed):
            np.testing.assert_array_equal(x.T_world_object, y.T_world_object)

