import h5py
import numpy as np
import pytest
import trimesh

from labels import GraspFileError, GraspSet, load_grasps, panda, read_grasp_file, write_grasp_file

# Stated tolerances of the Panda's models against ACRONYM's Panda collision mesh (docs/gripper.md)
BOUNDS_TOL = 0.0025  # m, box model
FINGER_TOL = 0.001  # m, box model
VOLUME_RATIO = (1.0, 1.8)  # the box model is conservative: it encloses the real mesh
MESH_BOUNDS_TOL = 0.001  # m, mesh model, each piece
MESH_HAUSDORFF = 0.003  # m, mesh model, each piece, both ways
MESH_VOLUME_RATIO = (0.95, 1.15)


def _real_pieces(real):
    """ACRONYM's mesh as palm, +x finger, -x finger."""
    parts = sorted(real.split(only_watertight=False), key=lambda m: -m.volume)
    return [parts[0]] + sorted(parts[1:], key=lambda m: -m.bounds[0, 0])


def _hausdorff(a, b, n=20000):
    """Two-sided Hausdorff distance (m) between two closed meshes, from surface samples."""
    pa, _ = trimesh.sample.sample_surface(a, n, seed=0)
    pb, _ = trimesh.sample.sample_surface(b, n, seed=1)
    return max(np.abs(trimesh.proximity.signed_distance(b, pa)).max(), np.abs(trimesh.proximity.signed_distance(a, pb)).max())


def test_panda_boxes_against_real_collision_mesh(gripper_stl):
    real = trimesh.load(gripper_stl)
    g = panda("boxes")
    model = g.collision_mesh()
    np.testing.assert_allclose(model.bounds, real.bounds, atol=BOUNDS_TOL)
    ratio = sum(b.volume for b in model.split()) / real.volume
    assert VOLUME_RATIO[0] <= ratio <= VOLUME_RATIO[1]
    inside = np.zeros(len(real.vertices), bool)
    for lo, hi in g.collision_boxes():
        inside |= np.all((real.vertices >= lo - 5e-4) & (real.vertices <= hi + 5e-4), axis=1)
    assert inside.all()  # conservative: every real vertex is in a box
    for f, box in zip(_real_pieces(real)[1:], g.collision_boxes()[1:]):
        np.testing.assert_allclose(f.bounds, box, atol=FINGER_TOL)
    assert g.finger_boxes()[0, 0, 0] - g.finger_boxes()[1, 1, 0] == pytest.approx(0.08)


def test_panda_mesh_against_real_collision_mesh(gripper_stl):
    """The convex pieces against ACRONYM's Panda mesh, piece by piece: bounds, volume, Hausdorff."""
    real = _real_pieces(trimesh.load(gripper_stl))
    g = panda()
    pieces = g.collision_pieces()
    assert len(pieces) == 3
    for mine, theirs in zip(pieces, real):
        assert mine.is_watertight and mine.is_convex
        np.testing.assert_allclose(mine.bounds, theirs.bounds, atol=MESH_BOUNDS_TOL)
        assert MESH_VOLUME_RATIO[0] <= mine.volume / theirs.volume <= MESH_VOLUME_RATIO[1]
        assert _hausdorff(mine, theirs) <= MESH_HAUSDORFF
    # the finger pads are 8 cm apart when open, and the box model encloses every piece
    assert pieces[1].bounds[0, 0] - pieces[2].bounds[1, 0] == pytest.approx(0.08, abs=1e-4)  # rubber tips 0.02 mm proud
    for piece, (lo, hi) in zip(pieces, g.collision_boxes()):
        assert (piece.vertices >= lo - 1e-12).all() and (piece.vertices <= hi + 1e-12).all()
    assert g.hand_model == "panda/mesh" and panda("boxes").hand_model == "panda/boxes"
    with pytest.raises(ValueError, match="collision model 'capsules'"):
        g.with_collision("capsules")


def test_control_points_and_distances():
    g = panda()
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, :3, 3] = [0, 0, 0.01]
    d = g.grasp_distances(T, T)
    assert d[0, 0] == 0 and d[0, 1] == pytest.approx(0.01)
    assert g.marker_mesh().bounds[1, 2] == pytest.approx(g.finger_z[1], abs=0.003)


def test_read_every_dataset_of_the_mug(mug_h5):
    gf = read_grasp_file(mug_h5)
    assert gf.grasps.transforms.shape == (2000, 4, 4)
    flex = gf.grasps.qualities["flex"]
    assert set(flex) == {
        "object_in_gripper",
        "object_motion_during_closing_angular",
        "object_motion_during_closing_linear",
        "object_motion_during_shaking_angular",
        "object_motion_during_shaking_linear",
    }
    assert int(gf.grasps.success_of().sum()) == 1290
    assert gf.gripper_type == "panda" and gf.gripper_configuration.tolist() == [0.04]
    assert gf.object.file == "meshes/Mug/10f6e09036350e92b3f21f1137c3c347.obj"
    assert gf.object.scale == pytest.approx(0.0002682458) and gf.object.density == 150.0
    assert gf.object.mesh_path(mug_h5.parents[1]).is_file()
    assert load_grasps(mug_h5).grasps.success_of().sum() == 1290  # the one-line consumer API


def _all(path):
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda n, o: out.__setitem__(n, (o[()], o.dtype, dict(o.attrs))) if isinstance(o, h5py.Dataset) else None)
    return out


def test_round_trip_identical(tmp_path, mug_h5):
    gf = read_grasp_file(mug_h5)
    out = write_grasp_file(tmp_path / "mug.h5", gf)
    a, b = _all(mug_h5), _all(out)
    assert set(a) == set(b)
    for k in a:
        assert a[k][1] == b[k][1], k
        assert a[k][2] == b[k][2], k
        if a[k][1].kind == "O":
            assert a[k][0] == b[k][0]
        else:
            np.testing.assert_array_equal(a[k][0], b[k][0], err_msg=k)
    again = read_grasp_file(out)
    np.testing.assert_array_equal(again.grasps.transforms, gf.grasps.transforms)


def test_path_outside_mesh_root(tmp_path, mug_h5):
    gf = read_grasp_file(mug_h5)
    gf.object.file = "../../etc/passwd"
    with pytest.raises(GraspFileError, match="outside the mesh root"):
        gf.object.mesh_path(tmp_path)


def _copy(tmp_path, mug_h5, name="g.h5"):
    p = tmp_path / name
    p.write_bytes(mug_h5.read_bytes())
    return p


def test_bad_grasp_files(tmp_path, mug_h5):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF garbage")
    with pytest.raises(GraspFileError, match="junk.h5: not a readable HDF5"):
        read_grasp_file(junk)
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(mug_h5.read_bytes()[:5000])
    with pytest.raises(GraspFileError, match="trunc.h5"):
        read_grasp_file(trunc)
    p = _copy(tmp_path, mug_h5, "missing.h5")
    with h5py.File(p, "a") as f:
        del f["object/scale"]
    with pytest.raises(GraspFileError, match="missing.h5: missing dataset 'object/scale'"):
        read_grasp_file(p)
    p = _copy(tmp_path, mug_h5, "shape.h5")
    with h5py.File(p, "a") as f:
        del f["grasps/qualities/flex/object_in_gripper"]
        f["grasps/qualities/flex/object_in_gripper"] = np.zeros(10)
    with pytest.raises(GraspFileError, match="object_in_gripper' has shape"):
        read_grasp_file(p)
    p = _copy(tmp_path, mug_h5, "nan.h5")
    with h5py.File(p, "a") as f:
        f["grasps/transforms"][5, 0, 3] = np.nan
    with pytest.raises(GraspFileError, match="nan.h5: grasps/transforms: 1 transform"):
        read_grasp_file(p)
    p = _copy(tmp_path, mug_h5, "skew.h5")
    with h5py.File(p, "a") as f:
        f["grasps/transforms"][7, 0, 1] = 0.5
    with pytest.raises(GraspFileError, match="not rigid .first at index 7"):
        read_grasp_file(p)


def test_failed_write_leaves_nothing(tmp_path):
    bad = GraspSet(np.tile(np.eye(4), (3, 1, 1)))
    bad.transforms[1, 0, 0] = 2.0
    from labels import GraspFile, ObjectInfo

    info = ObjectInfo("m.obj", 1.0, 1.0, 150.0, 1.0, 1.0, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="not rigid"):
        write_grasp_file(tmp_path / "x.h5", GraspFile(bad, info))
    assert list(tmp_path.iterdir()) == []
