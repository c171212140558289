import numpy as np
import pytest
import shapely
import trimesh

from scenegen import PlacementOptions, SupportError, demo_asset, demo_table, find_support_surfaces, make_scene
from scenegen.assets import ObjectAsset
from scenegen.support import select_surfaces


def test_table_top_and_shelf_found_top_used(table_asset):
    surfaces = find_support_surfaces(table_asset.mesh)
    heights = sorted(s.height for s in surfaces)
    assert len(surfaces) == 2
    assert heights[0] == pytest.approx(0.084, abs=0.002) and heights[1] == pytest.approx(0.497, abs=0.002)
    top = [s for s in surfaces if s.height > 0.4][0]
    shelf = [s for s in surfaces if s.height < 0.4][0]
    assert top.is_open and not shelf.is_open
    assert shelf.free_height == pytest.approx(0.497 - 0.084 - 0.03, abs=0.03)  # under the top slab
    assert select_surfaces(surfaces) == [top]
    assert set(map(id, select_surfaces(surfaces, min_free_height=0.2))) == {id(top), id(shelf)}


def test_erosion_by_clearance():
    table = demo_table()
    s0 = find_support_surfaces(table.mesh, clearance=0.0)[0]
    s2 = find_support_surfaces(table.mesh, clearance=0.02)[0]
    assert s0.area == pytest.approx(0.9 * 0.7, rel=1e-6)
    assert s2.area == pytest.approx(0.86 * 0.66, rel=1e-3)


def test_no_horizontal_surface():
    ball = ObjectAsset("ball", trimesh.creation.icosphere(subdivisions=2, radius=0.2), "ball")
    with pytest.raises(SupportError, match="no horizontal surface"):
        make_scene(ball, [demo_asset("box")], rng=np.random.default_rng(0))


def _check_scene(scene, *, lift=0.001):
    """Independent checks: trimesh's collision manager (its own FCL geometry), shapely, vertex heights."""
    manager = trimesh.collision.CollisionManager()
    for o in scene.objects:
        manager.add_object(o.name, o.asset.mesh, transform=o.T_world_object)
    hit, pairs = manager.in_collision_internal(return_names=True)
    assert not hit, pairs
    for o in scene.placed:
        surface = scene.surfaces[o.surface]
        com = o.T_world_object[:3, :3] @ o.asset.com + o.T_world_object[:3, 3]
        assert shapely.contains_xy(surface.polygon, com[0], com[1])
        z_min = o.mesh_world.vertices[:, 2].min()
        assert z_min - surface.height == pytest.approx(lift, abs=1e-6)  # rests on it, neither floats nor sinks


def test_mugs_on_the_real_table(mug_table_scene):
    scene = mug_table_scene
    assert len(scene.placed) >= 4
    _check_scene(scene)
    assert all(scene.surfaces[o.surface].height > 0.49 for o in scene.placed)  # on the top, not the shelf
    assert len(scene.placed) + len(scene.failures) == 6
    for f in scene.failures:
        assert f.attempts == 100 and sum(f.reasons.values()) == 100


@pytest.mark.parametrize("placement,orientation", [("gaussian", "stable"), ("uniform", "upright")])
def test_demo_scene_valid(placement, orientation):
    objs = [demo_asset(n) for n in ("mug", "bowl", "bottle", "box", "cylinder")]
    opts = PlacementOptions(placement=placement, orientation=orientation)
    scene = make_scene(demo_table(), objs, rng=np.random.default_rng(1), options=opts)
    assert len(scene.placed) == 5
    _check_scene(scene)
    if orientation == "upright":
        for o in scene.placed:
            np.testing.assert_allclose(o.T_world_object[:3, 2], [0, 0, 1], atol=1e-9)


def test_same_seed_same_scene_different_seed_differs():
    objs = [demo_asset(n) for n in ("mug", "box", "cylinder")]
    a = make_scene(demo_table(), objs, rng=np.random.default_rng(7))
    b = make_scene(demo_table(), objs, rng=np.random.default_rng(7))
    c = make_scene(demo_table(), objs, rng=np.random.default_rng(8))
    for x, y in zip(a.objects, b.objects):
        np.testing.assert_array_equal(x.T_world_object, y.T_world_object)
    assert not np.allclose(a.objects[1].T_world_object, c.objects[1].T_world_object)


def test_object_larger_than_every_surface_is_reported(table_asset):
    big = demo_asset("box", size=2.0)
    small = demo_asset("cylinder")
    scene = make_scene(table_asset, [big, small], rng=np.random.default_rng(0))
    assert [o.asset for o in scene.placed] == [small]
    assert len(scene.failures) == 1 and "box_0" in str(scene.failures[0])


def test_support_checked_by_its_parts_above_a_surface_answers_as_the_whole_support():
    """The placer checks a candidate against the support's triangles above its surface only: on a shelf
    (a top over a lower board, both surfaces used) every candidate, colliding or not, gets the answer the whole
    support gives."""
    from scenegen.placement import Placer

    top = trimesh.creation.box(extents=[0.6, 0.4, 0.02])
    top.apply_translation([0, 0, 0.3])
    board = trimesh.creation.box(extents=[0.6, 0.4, 0.02])
    legs = [trimesh.creation.box(extents=[0.03, 0.03, 0.3]) for _ in range(4)]
    for leg, (x, y) in zip(legs, [(-0.28, -0.18), (0.28, -0.18), (-0.28, 0.18), (0.28, 0.18)]):
        leg.apply_translation([x, y, 0.15])
    shelf = trimesh.util.concatenate([top, board, *legs])
    support = ObjectAsset(mesh=shelf, name="shelf", source="test:shelf")
    surfaces = select_surfaces(find_support_surfaces(shelf, clearance=0.0), min_free_height=0.05)
    assert len(surfaces) == 2
    mug = demo_asset("mug")
    rng = np.random.default_rng(0)
    answers = []
    for options in (PlacementOptions(placement="uniform", gaussian_std=0.3), PlacementOptions(gaussian_std=0.3, orientation="upright")):
        placer = Placer(support, np.eye(4), surfaces, options)
        for _ in range(300):
            T, k = placer.candidate(mug, rng)  # resting lift above surface k, anywhere on it (legs included)
            by_parts, whole = placer.collides(mug, T, k), placer.collides(mug, T)
            answers.append(whole)
            assert by_parts == whole, (k, T)
    assert 0 < sum(answers) < len(answers), sum(answers)  # both answers occur
