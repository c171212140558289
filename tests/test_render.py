import dataclasses

import numpy as np
import pytest

import open3d as o3d  # noqa: F401  (required: a broken install fails here instead of skipping)
import render  # noqa: F401

from render import Camera, Renderer, RenderError, RenderItem, look_at, realsense_d435  # noqa: E402
from scenegen import demo_asset, demo_table, make_scene  # noqa: E402
from scenegen.app.views import render_items, render_views, scene_cameras  # noqa: E402
from scenegen.view_files import read_view  # noqa: E402


@pytest.fixture(scope="module")
def scene():
    objs = [demo_asset(n) for n in ("mug", "bowl", "bottle", "box", "cylinder")]
    return make_scene(demo_table(), objs, rng=np.random.default_rng(4))


@pytest.fixture(scope="module")
def renderer(scene):
    with Renderer(render_items(scene)) as r:
        yield r


def _raycast(scene, camera):
    rs = o3d.t.geometry.RaycastingScene()
    ids = {}
    for k, o in enumerate(scene.objects):
        m = o.mesh_world
        g = rs.add_triangles(o3d.core.Tensor(m.vertices.astype(np.float32)), o3d.core.Tensor(m.faces.astype(np.uint32)))
        ids[g] = k + 1
    origins, dirs = camera.pixel_rays()
    ans = rs.cast_rays(o3d.core.Tensor(np.concatenate([origins, dirs], 1).astype(np.float32)))
    t = ans["t_hit"].numpy().copy()
    g = ans["geometry_ids"].numpy().copy()
    hit = np.isfinite(t)
    depth = np.where(hit, t * (dirs @ camera.T_world_camera[:3, 2]), 0).reshape(camera.height, camera.width)
    lut = np.zeros(max(ids) + 2, dtype=np.int32)
    for gi, k in ids.items():
        lut[gi] = k
    mask = np.where(hit, lut[np.where(hit, g, 0).astype(np.int64)], 0).reshape(camera.height, camera.width)
    return depth, mask, rs


CAMERAS = {
    "d435": lambda T: realsense_d435(T),
    "off-centre, non-square": lambda T: Camera(fx=520.0, fy=480.0, cx=230.3, cy=170.8, width=500, height=300, T_world_camera=T),
}


@pytest.mark.parametrize("kind", list(CAMERAS))
def test_depth_mask_and_points_against_ray_casting(scene, renderer, kind):
    cams = scene_cameras(scene, 2, rng=np.random.default_rng(1), camera=CAMERAS[kind](np.eye(4)))
    for cam in cams:
        obs = renderer.render(cam)
        ref_depth, ref_mask, rs = _raycast(scene, cam)
        assert obs.depth.dtype == np.float32 and obs.mask.dtype == np.int32
        assert obs.depth.shape == (cam.height, cam.width)
        assert np.mean(np.abs(obs.depth - ref_depth) <= 1e-4) >= 0.999
        assert np.mean(obs.mask != ref_mask) <= 1e-4
        np.testing.assert_array_equal(obs.depth > 0, obs.mask > 0)  # mask and depth agree
        assert (obs.depth > 0).mean() > 0.05  # the scene is in view
        d = rs.compute_distance(o3d.core.Tensor(obs.points_world)).numpy().copy()
        assert np.median(d) <= 5e-4
        np.testing.assert_array_equal(obs.point_ids, obs.mask.reshape(-1)[obs.pixel_index])
        assert set(np.unique(obs.point_ids)) <= set(range(1, len(scene.objects) + 1))


def _same(a, b):
    for f in ("depth", "mask", "points_world", "point_ids", "pixel_index", "rgb"):
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None), f
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), f


def test_render_many_gives_render_s_observations(scene, renderer):
    """The pipelined batch gives each camera's observation byte for byte, colour images included, cameras of
    another size among them, and with another render() between two of its views (the pending view drawn again)."""
    cams = scene_cameras(scene, 4, rng=np.random.default_rng(5))
    small = scene_cameras(scene, 1, rng=np.random.default_rng(6), camera=CAMERAS["off-centre, non-square"](np.eye(4)))
    cams = cams[:2] + small + cams[2:]
    one = [renderer.render(c, rgb=True) for c in cams]
    for a, b in zip(one, renderer.render_many(cams, rgb=True)):
        _same(a, b)
    got = []
    for k, obs in enumerate(renderer.render_many(cams)):
        got.append(obs)
        if k == 1:
            renderer.render(cams[0])  # draws over the view render_many has pending
    assert len(got) == len(cams)
    for a, b in zip(one, got):
        assert b.rgb is None
        _same(a, dataclasses.replace(b, rgb=a.rgb))
    assert list(renderer.render_many([])) == []


def test_rows_flipped_here_equal_rows_read_top_first(scene, renderer):
    """Where the driver lacks GL_MESA_pack_invert (NVIDIA's EGL), the rows are flipped after reading: the
    same observations."""
    if not renderer._pack_invert:
        pytest.skip("this driver has no GL_MESA_pack_invert: the flipping path is the only one")
    cam = scene_cameras(scene, 1, rng=np.random.default_rng(7))[0]
    a = renderer.render(cam)
    renderer._pack_invert = False
    try:
        b = renderer.render(cam)
    finally:
        renderer._pack_invert = True
    _same(a, b)


def test_draws_queued_through_ctypes_equal_pyopengl_s_calls(scene, renderer, monkeypatch):
    """The pass's per-primitive calls go through ctypes (so that Mesa's GL thread can queue them); where the
    platform gives no address, PyOpenGL's functions draw the same observations."""
    import render.renderer

    assert renderer._gl.raw, "Mesa's EGL gives every entry point's address"
    cams = scene_cameras(scene, 3, rng=np.random.default_rng(8))
    raw = list(renderer.render_many(cams))
    monkeypatch.setattr(render.renderer, "_gl_address", lambda name: None)
    with Renderer(render_items(scene)) as other:
        assert not other._gl.raw
        for a, c in zip(raw, cams):
            _same(a, other.render(c))


_VIEW_HASH = """
import hashlib, os, sys
import numpy as np
from render import Renderer
from scenegen import demo_asset, demo_table, make_scene
from scenegen.app.views import render_items, scene_cameras
scene = make_scene(demo_table(), [demo_asset(n) for n in ("mug", "bowl", "box")], rng=np.random.default_rng(4))
h = hashlib.sha256()
with Renderer(render_items(scene)) as r:
    for o in r.render_many(scene_cameras(scene, 3, rng=np.random.default_rng(9))):
        for a in (o.depth, o.mask, o.points_world, o.point_ids, o.pixel_index):
            h.update(a.tobytes())
print(r.gl_thread, os.environ.get("mesa_glthread", "unset"), os.environ.get("MESA_DEBUG", "unset"), h.hexdigest())
"""


def test_views_are_the_same_with_and_without_mesa_s_gl_thread():
    """The renderer asks for Mesa's GL thread while EGL starts unless the environment says otherwise (read then,
    so each setting runs in a process of its own), and leaves the environment as it was (a dataset's workers
    must not inherit it), without Mesa's notice about it: the same bytes either way."""
    import os
    import subprocess
    import sys

    out = {}
    for setting in (None, "false"):
        env = {k: v for k, v in os.environ.items() if k not in ("mesa_glthread", "MESA_DEBUG")}
        if setting is not None:
            env["mesa_glthread"] = setting
        run = subprocess.run([sys.executable, "-c", _VIEW_HASH], env=env, capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr
        if setting is None:  # Mesa's notice that an option came from the environment, for the user's own only
            assert "ATTENTION" not in run.stderr, run.stderr
        asked, env_after, debug_after, digest = run.stdout.split()
        assert env_after == (setting or "unset") and debug_after == "unset"
        out[asked] = digest
    assert set(out) == {"True", "False"}
    assert out["True"] == out["False"]


def test_same_seed_same_images(scene, renderer, tmp_path):
    a = render_views(scene, tmp_path / "a", 2, rng=np.random.default_rng(9))
    b = render_views(scene, tmp_path / "b", 2, rng=np.random.default_rng(9))
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()
        assert pa.with_name(pa.stem + "_depth.png").read_bytes() == pb.with_name(pb.stem + "_depth.png").read_bytes()
    v = read_view(a[0])
    assert v["depth"].shape == (480, 640) and v["K"].shape == (3, 3) and v["T_world_camera"].shape == (4, 4)
    assert v["points_world"].shape[1] == 3 and len(v["points_world"]) == len(v["point_ids"]) == (v["depth"] > 0).sum()
    from PIL import Image

    png = np.array(Image.open(a[0].with_name("view_000_depth.png")))
    assert png.dtype == np.uint16
    np.testing.assert_allclose(png / 1000.0, v["depth"], atol=5e-4 + 1e-9)


def test_one_renderer_across_scenes_writes_a_new_renderer_s_files(tmp_path, monkeypatch):
    """A renderer whose items are set scene after scene (as a dataset worker's) writes the same view files,
    colour images included, as a new renderer per scene: with meshes shown again, hidden, and released once
    more are kept than KEEP_MESHES."""
    objs = [demo_asset(n) for n in ("mug", "bowl", "bottle", "box", "cylinder")]
    scenes = [make_scene(demo_table(), objs[: 2 + k % 4], rng=np.random.default_rng(k)) for k in range(5)]
    monkeypatch.setattr(Renderer, "KEEP_MESHES", 3)
    shared = Renderer(render_items(scenes[-1]))
    try:
        for k, sc in enumerate(scenes):
            a = render_views(sc, tmp_path / f"a{k}", 2, rng=np.random.default_rng(k), rgb=True)
            b = render_views(sc, tmp_path / f"b{k}", 2, rng=np.random.default_rng(k), rgb=True, renderer=shared)
            names = sorted(q.name for q in (tmp_path / f"a{k}").iterdir())
            assert names == sorted(q.name for q in (tmp_path / f"b{k}").iterdir()) and len(names) >= 6
            for name in names:
                assert (tmp_path / f"a{k}" / name).read_bytes() == (tmp_path / f"b{k}" / name).read_bytes(), (k, name)
            assert len(a) == len(b) == 2
            shown = [n for n, _ in shared._seg.items()]
            assert len(shown) == len(sc.objects) and all(n.mesh.is_visible for n in shown)
            hidden = [n for _, n in shared._nodes.values() if n not in shared._seg]
            assert not any(n.mesh.is_visible for n in hidden) and len(shared._nodes) <= max(3, len(sc.objects))
        import dataclasses as dc

        # the same meshes in other colours (a mesh's node is reused, its colour set anew) and twice over
        recoloured = [dc.replace(it, color=(0.9, 0.2 + 0.1 * k, 0.1)) for k, it in enumerate(render_items(sc))]
        twice = recoloured + [dc.replace(recoloured[-1], instance_id=len(recoloured) + 1, color=(0.1, 0.1, 0.9),
                                         T_world_object=np.array([[1, 0, 0, 0.15], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1.0]]) @ recoloured[-1].T_world_object)]
        cam = scene_cameras(sc, 1, rng=np.random.default_rng(2))[0]
        for items in (recoloured, twice):
            shared.set_items(items)
            got = shared.render(cam, rgb=True)
            with Renderer(items) as fresh:
                want = fresh.render(cam, rgb=True)
            np.testing.assert_array_equal(got.rgb, want.rgb)
            np.testing.assert_array_equal(got.mask, want.mask)
        moved = sc.objects[1].asset.mesh.copy()  # a mesh changed in place after it was drawn is drawn as it is now
        item = RenderItem(moved, sc.objects[1].T_world_object, 1)
        shared.set_items([item])
        before = shared.render(cam).depth
        moved.vertices += [0.0, 0.0, 0.05]
        shared.set_items([item])
        with Renderer([item]) as fresh:
            now = fresh.render(cam).depth
        np.testing.assert_array_equal(shared.render(cam).depth, now)
        assert not np.array_equal(before, now)  # it did move in the view
        with pytest.raises(ValueError, match="empty"):
            shared.set_items([])
    finally:
        shared.close()
    with pytest.raises(RenderError, match="closed"):
        shared.set_items(render_items(scenes[0]))


def test_view_files_hold_no_cloud_and_read_back_the_renderer_s(scene, renderer, tmp_path):
    """A view file (format 2) stores no cloud; read_view back-projects the renderer's own points and ids, bit
    for bit, from the stored depth, mask and camera. A version-1 file's stored cloud is read as stored, and
    arrays that do not make a camera are a clear error naming the file."""
    from scenegen.view_files import VIEW_FORMAT_VERSION, write_view
    from scenegen.errors import ViewFileError

    assert VIEW_FORMAT_VERSION == 2
    cams = scene_cameras(scene, 3, rng=np.random.default_rng(5))
    cams.append(Camera(fx=520.0, fy=480.0, cx=230.3, cy=170.8, width=500, height=300, T_world_camera=cams[0].T_world_camera))
    for k, obs in enumerate(renderer.render_many(cams)):
        path = write_view(tmp_path, k, obs)
        with np.load(path) as z:
            assert "points_world" not in z.files and "point_ids" not in z.files and z["format_version"].reshape(-1)[0] == 2
        v = read_view(path)
        assert v["points_world"].dtype == np.float32 and v["point_ids"].dtype == np.int32
        assert len(obs.points_world) > 1000
        np.testing.assert_array_equal(v["points_world"], obs.points_world)  # equal values, not close ones
        np.testing.assert_array_equal(v["point_ids"], obs.point_ids)
    old = tmp_path / "v1.npz"
    stored = np.zeros((3, 3), dtype=np.float32) + 7
    np.savez(old, format_version=np.array(1), depth=obs.depth, mask=obs.mask, K=obs.camera.K,
             T_world_camera=obs.camera.T_world_camera, points_world=stored, point_ids=np.ones(3, dtype=np.int32))
    np.testing.assert_array_equal(read_view(old)["points_world"], stored)
    np.savez(old, format_version=np.array(1), depth=obs.depth, mask=obs.mask, K=obs.camera.K, T_world_camera=obs.camera.T_world_camera)
    with pytest.raises(ViewFileError, match=r"v1.npz: missing arrays \['point_ids', 'points_world'\]"):
        read_view(old)
    bad = tmp_path / "bad.npz"
    np.savez(bad, format_version=np.array(2), depth=obs.depth, mask=obs.mask[:-1], K=obs.camera.K, T_world_camera=obs.camera.T_world_camera)
    with pytest.raises(ViewFileError, match="bad.npz: inconsistent view arrays"):
        read_view(bad)
    np.savez(bad, format_version=np.array(2), depth=obs.depth, mask=obs.mask, K=np.zeros((3, 3)), T_world_camera=obs.camera.T_world_camera)
    with pytest.raises(ViewFileError, match="bad.npz: not a valid camera"):
        read_view(bad)


def test_cameras_are_free_and_look_at_the_table(scene):
    """Every camera centre is outside every object and keeps the clearance to every surface (checked with
    trimesh's own queries), above the table and looking down."""
    import trimesh

    clearance = 0.05
    cams = scene_cameras(scene, 20, rng=np.random.default_rng(3), clearance=clearance)
    centres = np.array([c.T_world_camera[:3, 3] for c in cams])
    for o in scene.objects:
        mesh = o.mesh_world
        assert not mesh.contains(centres).any()
        _, dist, _ = trimesh.proximity.closest_point(mesh, centres)
        assert (dist >= clearance - 1e-9).all(), (o.name, dist.min())
    for c in cams:
        assert c.T_world_camera[2, 3] > scene.surfaces[0].height  # above the table
        fwd = c.T_world_camera[:3, 2]
        assert fwd[2] < 0  # looking down


def test_bad_cameras_and_scenes():
    with pytest.raises(ValueError, match="fx must be a positive"):
        Camera(fx=0, fy=1, cx=1, cy=1, width=10, height=10)
    with pytest.raises(ValueError, match="size"):
        Camera(fx=1, fy=1, cx=1, cy=1, width=0, height=10)
    T = look_at([1, 0, 1], [0, 0, 0])
    T[:3, :3] *= 2
    with pytest.raises(ValueError, match="not a rigid"):
        realsense_d435(T)
    with pytest.raises(ValueError, match="empty"):
        Renderer([])


def test_missing_egl_device_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("EGL_DEVICE_ID", "99")
    box = demo_asset("box")
    with pytest.raises(RenderError, match="libegl1"):
        Renderer([RenderItem(box.mesh, np.eye(4), 1)])


def test_point_cloud_files_and_scene_record(scene, tmp_path):
    from render import write_point_cloud

    with Renderer(scene) as r:  # a scene-like record is accepted directly
        obs = r.render(scene_cameras(scene, 1, rng=np.random.default_rng(2))[0])
    for suffix in (".ply", ".pcd"):
        p = write_point_cloud(tmp_path / f"cloud{suffix}", obs.points_world, voxel_size=0.005, normals=True)
        back = o3d.io.read_point_cloud(str(p))
        assert 0 < len(back.points) < len(obs.points_world) and back.has_normals()
    with pytest.raises(ValueError, match=".xyz"):
        write_point_cloud(tmp_path / "cloud.xyz", obs.points_world)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cloud.pcd", "cloud.ply"]
    import os

    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "cloud.ply").stat().st_mode & 0o777 == 0o666 & ~umask  # the umask's mode, not 0600
