import h5py
import numpy as np
import pytest
import trimesh

from scenegen import SceneFileError, add_scene_grasps, export_scene_mesh, load_scene, save_scene


def test_round_trip(tmp_path, mug_table_scene):
    scene = mug_table_scene
    add_scene_grasps(scene)
    path = save_scene(tmp_path / "s.h5", scene)
    back = load_scene(path)
    assert [o.name for o in back.objects] == [o.name for o in scene.objects]
    assert back.support.name == scene.support.name and back.seed == scene.seed
    for a, b in zip(scene.objects, back.objects):
        np.testing.assert_array_equal(a.T_world_object, b.T_world_object)
        np.testing.assert_array_equal(a.asset.mesh.vertices, b.asset.mesh.vertices)
        assert a.asset.scale == b.asset.scale and a.is_support == b.is_support and a.surface == b.surface
        if not a.is_support:
            np.testing.assert_array_equal(a.grasps.transforms, b.grasps.transforms)
            np.testing.assert_array_equal(a.grasps.success, b.grasps.success)
            assert b.grasps.source == "flex"
    assert [s.height for s in back.surfaces] == [s.height for s in scene.surfaces]
    assert [str(f) for f in back.failures] == [str(f) for f in scene.failures]
    # saving the loaded scene gives the same bytes
    save_scene(tmp_path / "t.h5", back)
    assert (tmp_path / "s.h5").read_bytes() == (tmp_path / "t.h5").read_bytes()


def test_bad_scene_files(tmp_path, mug_table_scene):
    with pytest.raises(SceneFileError, match="no such file"):
        load_scene(tmp_path / "missing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(SceneFileError, match="junk.h5: not a readable HDF5"):
        load_scene(junk)
    path = save_scene(tmp_path / "s.h5", mug_table_scene)
    truncated = tmp_path / "trunc.h5"
    truncated.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(SceneFileError, match="trunc.h5"):
        load_scene(truncated)
    with h5py.File(path, "a") as f:
        T = f["objects/Mug_0/T_world_object"]
        T[0, 0] = 3.0
    with pytest.raises(SceneFileError, match="not rigid"):
        load_scene(path)


def test_export_glb_and_obj(tmp_path, mug_table_scene):
    names = [o.name for o in mug_table_scene.objects]
    glb = trimesh.load(export_scene_mesh(tmp_path / "s.glb", mug_table_scene))
    assert sorted(glb.graph.nodes_geometry) == sorted(names)
    obj_text = export_scene_mesh(tmp_path / "s.obj", mug_table_scene).read_text()
    assert [l.split()[1] for l in obj_text.splitlines() if l.startswith("o ")] == names
    merged = trimesh.load(tmp_path / "s.glb", force="mesh")
    world = trimesh.util.concatenate([o.mesh_world for o in mug_table_scene.objects])
    np.testing.assert_allclose(merged.bounds, world.bounds, atol=1e-6)
    with pytest.raises(ValueError, match=".ply"):
        export_scene_mesh(tmp_path / "s.ply", mug_table_scene)
    assert not (tmp_path / "s.ply").exists()


def test_readers_check_format_versions_and_raise_their_own_errors(tmp_path):
    """A newer view file, a newer or foreign manifest, a scene file missing an attribute: each reader
    refuses with its own error naming the file."""
    import json

    import h5py
    import numpy as np

    from scenegen import Dataset, SceneFileError, load_scene, make_scene, save_scene, demo_asset
    from scenegen.errors import DatasetError, ViewFileError
    from scenegen.view_files import VIEW_FORMAT_VERSION, read_view

    view = tmp_path / "v.npz"
    arrays = {k: np.zeros((2, 2)) for k in ("depth", "mask", "K", "T_world_camera", "points_world", "point_ids")}
    np.savez(view, format_version=np.array(VIEW_FORMAT_VERSION + 1), **arrays)
    with pytest.raises(ViewFileError, match=f"{view}: view format version {VIEW_FORMAT_VERSION + 1} is newer"):
        read_view(view)
    np.savez(view, format_version=np.array(VIEW_FORMAT_VERSION), **arrays)
    assert set(read_view(view)) >= set(arrays)

    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "manifest.json").write_text(json.dumps({"format_version": 99, "done": {}}))
    with pytest.raises(DatasetError, match="dataset format version 99 is newer"):
        Dataset(ds)
    (ds / "manifest.json").write_text(json.dumps([1, 2]))
    with pytest.raises(DatasetError, match="not a scenegen dataset manifest"):
        Dataset(ds)

    scene = make_scene(demo_asset("table"), [demo_asset("box")], rng=np.random.default_rng(0))
    path = tmp_path / "s.h5"
    save_scene(path, scene)
    with h5py.File(path, "a") as f:
        del f["surfaces/0"].attrs["height"]
    with pytest.raises(SceneFileError, match="group '/surfaces/0' has no attribute 'height'"):
        load_scene(path)
