import numpy as np
import pytest
import trimesh

from scenegen import MeshError, demo_asset, load_asset, load_mesh
from scenegen.assets import SIZE_RANGE, choose_scale
from scenegen.demo import DEMO_OBJECTS


def _box(extents=(0.1, 0.2, 0.3)):
    return trimesh.creation.box(extents=extents)


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".off", ".glb"])
def test_load_each_format(tmp_path, suffix):
    path = tmp_path / f"box{suffix}"
    _box().export(path)
    mesh = load_mesh(path)
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.extents, [0.1, 0.2, 0.3], atol=1e-6)


def test_mass_properties_of_a_box(tmp_path):
    path = tmp_path / "box.stl"
    _box().export(path)
    a = load_asset(path)
    assert a.density == 150.0 and a.friction == 1.0
    assert a.volume == pytest.approx(0.006, rel=1e-6)
    assert a.mass == pytest.approx(0.9, rel=1e-6)
    ixx = a.mass / 12 * (0.2**2 + 0.3**2)
    assert a.inertia[0, 0] == pytest.approx(ixx, rel=1e-6)
    np.testing.assert_allclose(a.com, 0, atol=1e-9)


def test_missing_file_names_it(tmp_path):
    with pytest.raises(MeshError, match="nope.obj: no such file"):
        load_mesh(tmp_path / "nope.obj")


def test_unreadable_and_empty(tmp_path):
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\x00garbage" * 3)
    with pytest.raises(MeshError, match="bad.stl"):
        load_mesh(bad)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(MeshError, match="empty.obj"):
        load_mesh(empty)


def test_nan_vertices(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with pytest.raises(MeshError, match="NaN"):
        load_mesh(path)


def test_components_refused_or_largest_kept(tmp_path):
    a, b = _box(), _box((0.05, 0.05, 0.05))
    b.apply_translation([1, 0, 0])
    path = tmp_path / "two.stl"
    trimesh.util.concatenate([a, b]).export(path)
    with pytest.raises(MeshError, match="2 connected components"):
        load_mesh(path)
    kept = load_mesh(path, keep_largest=True)
    np.testing.assert_allclose(kept.extents, [0.1, 0.2, 0.3], atol=1e-6)


def test_holes_refused_then_repaired(tmp_path):
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=128)
    keep = np.ones(len(cyl.faces), bool)
    keep[[0, 130, 260]] = False  # three separate small triangular holes
    holed = trimesh.Trimesh(cyl.vertices, cyl.faces[keep], process=False)
    path = tmp_path / "holed.stl"
    holed.export(path)
    with pytest.raises(MeshError, match="not watertight"):
        load_mesh(path)
    fixed = load_mesh(path, repair=True)
    assert fixed.is_watertight and fixed.body_count == 1
    assert fixed.volume == pytest.approx(cyl.volume, rel=0.01)  # the holes are patched, nothing else changes


def test_repair_of_a_big_hole(tmp_path):
    """A sphere with a cap cut off: a lid over the opening would be far from the input, so the repair is the
    cut sphere as a thin closed wall (a bowl), within 2 % of the input both ways."""
    from scenegen.assets import _distance_to

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    keep = sphere.triangles_center[:, 2] < 0.03  # cut off a cap: one large hole
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=True)
    path = tmp_path / "cap.ply"
    holed.export(path)
    fixed = load_mesh(path, repair=True)
    assert fixed.is_watertight and fixed.body_count == 1
    size = holed.extents.max()
    assert _distance_to(fixed, holed) <= 0.02 * size and _distance_to(holed, fixed) <= 0.02 * size
    assert 0 < fixed.volume < 0.2 * sphere.volume  # a wall, not a filled ball


def test_scale_options():
    mesh = _box()
    assert choose_scale(mesh, scale=2.0) == 2.0
    assert choose_scale(mesh, size=0.15) == pytest.approx(0.5)
    rng = np.random.default_rng(0)
    sizes = [choose_scale(mesh, random_size=True, rng=rng) * 0.3 for _ in range(200)]
    assert SIZE_RANGE[0] <= min(sizes) and max(sizes) <= SIZE_RANGE[1]
    assert np.ptp(sizes) > 0.2  # spread over the range
    with pytest.raises(ValueError, match="positive"):
        choose_scale(mesh, scale=-1.0)
    with pytest.raises(ValueError, match="at most one"):
        choose_scale(mesh, scale=1.0, size=0.1)


@pytest.mark.parametrize("name", DEMO_OBJECTS + ("table",))
def test_demo_assets_are_valid(name):
    a = demo_asset(name)
    assert a.mesh.is_watertight and a.mesh.body_count == 1 and a.volume > 0
    assert np.isfinite(a.mesh.vertices).all()
    assert a.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)
    T, p = a.stable_poses
    assert T.shape[1:] == (4, 4) and p.sum() == pytest.approx(1.0)
    assert a.stable_poses is a.stable_poses  # computed once


def test_demo_mug_has_cavity_and_handle():
    a = demo_asset("mug")
    top = a.mesh.bounds[1, 2]
    inside_cup = np.array([[0, 0, top - 0.01]])
    assert not a.mesh.contains(inside_cup)[0]  # cavity
    assert a.mesh.extents[0] > a.mesh.extents[1] + 0.02  # handle sticks out along x


def test_acronym_mug_loads_with_its_scale(mug_h5):
    from labels import read_grasp_file

    a = load_asset(mug_h5)
    info = read_grasp_file(mug_h5).object
    assert a.scale == info.scale
    assert a.mass == pytest.approx(info.mass, rel=1e-3)
    np.testing.assert_allclose(a.com, info.com, atol=1e-5)
    assert len(a.grasps) == 2000


def _outward(mesh: trimesh.Trimesh) -> float:
    """Fraction of faces whose normal points away from the centroid (1 for a convex body facing out)."""
    return float(np.mean(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center - mesh.centroid) > 0))


def test_textured_obj_with_seams_is_one_closed_body(tmp_path):
    """A textured export repeats each corner once per face (other UVs and normals): still one closed body."""
    box = trimesh.creation.box(extents=[0.05, 0.04, 0.03])
    tri = box.triangles  # (12, 3, 3): every face its own three vertices, as at UV seams
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in tri.reshape(-1, 3)]
    lines += [f"vt {u:.3f} {v:.3f}" for u, v in np.random.default_rng(0).random((len(tri) * 3, 2))]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.repeat(box.face_normals, 3, axis=0)]
    lines += [" ".join(["f"] + [f"{3 * i + k + 1}/{3 * i + k + 1}/{3 * i + k + 1}" for k in range(3)]) for i in range(len(tri))]
    path = tmp_path / "seams.obj"
    path.write_text("\n".join(lines) + "\n")
    mesh = load_mesh(path)
    assert mesh.is_watertight and mesh.body_count == 1 and len(mesh.vertices) == 8
    assert mesh.volume == pytest.approx(0.05 * 0.04 * 0.03, rel=1e-6)


@pytest.mark.parametrize("suffix", [".obj", ".stl"])
def test_inside_out_box_faces_out_and_gets_grasps(tmp_path, suffix):
    """Every face turned round (normals in, as written in the file): the object faces out after loading, and
    the antipodal sampler finds grasps on it (with inward normals it found none)."""
    from scenegen.app.pipeline import sample_object_grasps

    box = trimesh.creation.box(extents=[0.05, 0.04, 0.06])
    box.invert()
    path = tmp_path / f"inside_out{suffix}"
    box.export(path)
    assert _outward(trimesh.load(path, force="mesh", process=False)) == 0.0
    mesh = load_mesh(path)
    assert _outward(mesh) == 1.0 and mesh.volume > 0
    asset = load_asset(path)
    grasps = sample_object_grasps(asset, num=50, rng=np.random.default_rng(0))
    assert len(grasps) == 50


def test_stable_poses_of_a_fine_sphere_are_bounded():
    """A 327,680-face sphere: stable poses come from its hull decimated to at most STABLE_POSE_HULL_FACES faces, in
    bounded time."""
    import time

    from scenegen.assets import STABLE_POSE_HULL_FACES, ObjectAsset, stable_pose_hull

    sphere = trimesh.creation.icosphere(subdivisions=7, radius=0.05)
    assert len(sphere.faces) == 327_680
    hull = stable_pose_hull(sphere)
    assert len(hull.faces) <= STABLE_POSE_HULL_FACES and hull.is_watertight
    assert np.abs(np.linalg.norm(hull.vertices, axis=1) - 0.05).max() < 0.002  # close to the sphere
    t0 = time.perf_counter()
    T, p = ObjectAsset(name="sphere", mesh=sphere, source="icosphere").stable_poses
    assert time.perf_counter() - t0 < 60
    assert len(T) >= 1 and p.sum() == pytest.approx(1.0)
    for Ti in T[:5]:  # each pose rests the sphere on z = 0
        assert (sphere.vertices @ Ti[:3, :3].T + Ti[:3, 3])[:, 2].min() == pytest.approx(0.0, abs=2e-3)


def test_centre_of_mass_outside_the_hull_is_a_clear_error():
    """trimesh's stable-pose search never ends for a centre of mass outside the hull: that is refused first."""
    from scenegen.assets import com_inside_hull

    hull = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    assert com_inside_hull(hull, [0.0, 0.0, 0.0]) and com_inside_hull(hull, [0.049, 0.0, 0.0])
    assert not com_inside_hull(hull, [0.05, 0.0, 0.0]) and not com_inside_hull(hull, [0.2, 0.0, 0.0])
    assert not com_inside_hull(hull, [np.nan, 0.0, 0.0])


def test_a_model_in_millimetres_is_refused_without_a_scale(tmp_path):
    """An 80 mm box modelled in millimetres would be an 80 m object: refused, naming the file and the fix;
    with a scale or a size it loads."""
    box = trimesh.creation.box(extents=[80.0, 60.0, 40.0])
    path = tmp_path / "box_mm.stl"
    box.export(path)
    with pytest.raises(MeshError, match=r"box_mm.stl: its longest side is 80 .*--object-size"):
        load_asset(path)
    assert load_asset(path, scale=0.001).mesh.extents.max() == pytest.approx(0.08)
    assert load_asset(path, size=0.1).mesh.extents.max() == pytest.approx(0.1)
    tiny = trimesh.creation.box(extents=[0.0005, 0.0005, 0.0005])
    tiny.export(tmp_path / "tiny.stl")
    with pytest.raises(MeshError, match="outside 1 mm - 10 m"):
        load_asset(tmp_path / "tiny.stl")


def _open_cylinder() -> trimesh.Trimesh:
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=48)
    return trimesh.Trimesh(cyl.vertices, cyl.faces[cyl.face_normals[:, 2] < 0.5], process=True)  # top removed


def test_repair_of_an_open_topped_cylinder_is_close_closed_and_deterministic(tmp_path):
    """An open-topped cylinder becomes a cup (a thin closed wall), not a capped can: one closed body within 2 % of
    the input both ways, its bounds those of the input within a voxel, its centre of mass inside its hull, no
    stray vertex, and the same bytes on every run."""
    from scenegen.assets import REPAIR_HAUSDORFF, _distance_to, com_inside_hull

    path = tmp_path / "open.stl"
    _open_cylinder().export(path)
    with pytest.raises(MeshError, match="not watertight"):
        load_mesh(path)
    a, b = load_mesh(path, repair=True), load_mesh(path, repair=True)
    assert a.is_watertight and a.body_count == 1 and a.volume > 0
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    src = trimesh.load(path, force="mesh")
    assert np.isfinite(a.vertices).all() and np.abs(a.vertices).max() < 0.1  # no stray (uninitialised) vertex
    assert _distance_to(a, src) <= REPAIR_HAUSDORFF * 0.1 and _distance_to(src, a) <= REPAIR_HAUSDORFF * 0.1
    np.testing.assert_allclose(a.bounds, src.bounds, atol=0.002 + 0.1 / 128)
    assert com_inside_hull(a.convex_hull, a.center_mass) and a.volume < 0.2 * src.convex_hull.volume  # a cup


def test_repair_refuses_a_flat_plane(tmp_path):
    """A single flat sheet through --repair would become a plate a cell thick: refused as a surface."""
    plane = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]])
    path = tmp_path / "plane.stl"
    plane.export(path)
    with pytest.raises(MeshError, match="plane.stl: .*a surface rather than an object"):
        load_mesh(path, repair=True)


def test_derived_values_follow_the_mesh_and_records_carry_no_library_objects():
    """An asset's derived values are kept by its mesh's content (a mesh changed in place recomputes them, as
    trimesh's caches do), and neither the asset nor a scene built from it holds FCL or Warp objects: those
    stay with the stages that use them."""
    import pickle

    import fcl

    from scenegen import demo_table, make_scene

    asset = demo_asset("box", rng=np.random.default_rng(0))
    mass, com = asset.mass, asset.com.copy()
    asset.mesh.apply_scale(2.0)
    assert asset.mass == pytest.approx(8 * mass, rel=1e-9)
    np.testing.assert_allclose(asset.com, 2 * com, atol=1e-12)
    scene = make_scene(demo_table(), [asset, demo_asset("mug", rng=np.random.default_rng(1))], rng=np.random.default_rng(2))
    assert scene.placed

    def live(x, depth=0):
        if isinstance(x, (fcl.BVHModel, fcl.CollisionObject)) or type(x).__module__.startswith("warp"):
            return True
        if depth > 3:
            return False
        items = x.values() if isinstance(x, dict) else x if isinstance(x, (list, tuple)) else vars(x).values() if hasattr(x, "__dict__") and not isinstance(x, (np.ndarray, trimesh.Trimesh)) else ()
        return any(live(v, depth + 1) for v in items)

    assert not live(asset) and not live(scene)
    pickle.loads(pickle.dumps(scene))  # plain data all the way down


def test_loaders_take_one_options_record_and_fields_override_it():
    from scenegen.assets import ObjectOptions

    o = ObjectOptions(size=0.1)
    assert demo_asset("box", o).mesh.extents.max() == pytest.approx(0.1)
    assert load_asset("demo:box", o).mesh.extents.max() == pytest.approx(0.1)
    assert load_asset("demo:box", o, size=0.2).mesh.extents.max() == pytest.approx(0.2)
    assert load_asset("demo:box", size=0.2).scale == demo_asset("box", ObjectOptions(size=0.2)).scale
    with pytest.raises(TypeError, match="colour"):
        load_asset("demo:box", colour="red")
