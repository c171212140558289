import fcl
import numpy as np
import pytest
import trimesh

from labels import GraspSamplingError, MeshCollider, bvh_model, collision_free_grasps, panda, sample_antipodal
from scipy.spatial.transform import Rotation

from labels._box_mesh_kernels import OVERLAP, SEPARATED, UNDECIDED
from labels.antipodal import points_in_box
from scenegen import add_scene_grasps, demo_asset


def _independent_collisions(mesh, T_grasps):
    """trimesh's own collision manager with the gripper as a mesh of its boxes (a separate code path)."""
    g = panda()
    manager = trimesh.collision.CollisionManager()
    manager.add_object("object", mesh)
    boxes = []
    for lo, hi in g.collision_boxes():
        b = trimesh.creation.box(extents=hi - lo)
        b.apply_translation((lo + hi) / 2)
        boxes.append(b)
    hits = []
    for T in T_grasps:
        hits.append(any(manager.in_collision_single(b, transform=T) for b in boxes))
    return np.array(hits)


@pytest.mark.parametrize("name", ["box", "cylinder"])
def test_sampled_grasps_are_valid(name):
    mesh = demo_asset(name).mesh
    res = sample_antipodal(mesh, panda(), rng=np.random.default_rng(0), num=150)
    T = res.grasps.transforms
    assert T.shape == (150, 4, 4)
    assert not _independent_collisions(mesh, T).any()
    # object volume between the fingers, from a fresh, denser surface sample
    pts, _ = trimesh.sample.sample_surface(mesh, 20000, seed=1)
    assert (points_in_box(pts, panda().closing_box(), T) > 0).all()
    width = np.linalg.norm(res.contacts[:, 1] - res.contacts[:, 0], axis=1)
    assert (width < 0.08).all()
    # both contacts on the surface, centred between the fingers
    d = np.abs(trimesh.proximity.signed_distance(mesh, res.contacts.reshape(-1, 3)))
    assert d.max() < 1e-4
    centre = np.einsum("nij,nj->ni", np.linalg.inv(T)[:, :3, :3], res.contacts.mean(axis=1)) + np.linalg.inv(T)[:, :3, 3]
    np.testing.assert_allclose(centre, np.tile([0, 0, panda().tcp_depth], (150, 1)), atol=1e-9)
    # contacts spread over the surface: every side of the bounding box gets some
    c = res.contacts.reshape(-1, 3)
    lo, hi = mesh.bounds
    for axis in range(3):
        span = hi[axis] - lo[axis]
        assert (c[:, axis] < lo[axis] + 0.25 * span).any() and (c[:, axis] > hi[axis] - 0.25 * span).any()


def test_real_mug_grasps(mug_asset):
    res = sample_antipodal(mug_asset.mesh, panda(), rng=np.random.default_rng(1), num=100)
    assert not _independent_collisions(mug_asset.mesh, res.grasps.transforms).any()
    assert 0 < res.rejection_ratio < 1


def test_same_seed_same_grasps():
    mesh = demo_asset("mug").mesh
    a = sample_antipodal(mesh, panda(), rng=np.random.default_rng(5), num=50).grasps.transforms
    b = sample_antipodal(mesh, panda(), rng=np.random.default_rng(5), num=50).grasps.transforms
    np.testing.assert_array_equal(a, b)


def test_too_big_for_the_aperture():
    big = trimesh.creation.icosphere(subdivisions=3, radius=0.3)  # every chord in the cone is > 0.4 m
    with pytest.raises(GraspSamplingError, match="too big for the 0.080 m aperture"):
        sample_antipodal(big, panda(), rng=np.random.default_rng(0), num=10, max_candidates=2000)


def _reference(collider_meshes, poses, T_all, owners):
    """Per-grasp FCL: fresh box objects, every box against every other mesh, one grasp at a time."""
    hits = _fcl_triples(collider_meshes, poses, T_all, panda().collision_boxes())
    hits[np.arange(len(T_all)), owners] = False
    return ~hits.any(axis=1)


def test_scene_culling_equals_per_grasp_fcl(mug_table_scene):
    scene = mug_table_scene
    add_scene_grasps(scene)
    objs = scene.objects
    T_all = np.concatenate([o.grasps.transforms[::4] for o in scene.placed])
    owners = np.concatenate([[objs.index(o)] * len(o.grasps.transforms[::4]) for o in scene.placed])
    batched = np.concatenate([o.grasps.collision_free[::4] for o in scene.placed])
    ref = _reference([o.asset.mesh for o in objs], [o.T_world_object for o in objs], T_all, owners)
    np.testing.assert_array_equal(batched, ref)
    assert 0 < batched.mean() < 1  # some of each
    for o in scene.placed:
        np.testing.assert_array_equal(o.grasps.success, o.grasps.collision_free & (o.grasps.label == 1))
        assert o.grasps.source == "flex"


def test_cull_excludes_own_object_only():
    box = demo_asset("box").mesh
    collider = MeshCollider([box, box], [np.eye(4), trimesh.transformations.translation_matrix([5, 0, 0])])
    T = np.eye(4)[None]
    T[0, :3, 3] = [0, 0, -0.05]  # palm inside the first box
    assert collision_free_grasps(panda(), collider, [T, T], [0, 1])[0].tolist() == [True]
    assert collision_free_grasps(panda(), collider, [T, T], [0, 1])[1].tolist() == [False]


def _fcl_triples(meshes, poses, T_all, boxes):
    """(N, M) FCL answers, every box against every mesh, one grasp at a time."""
    objs = [fcl.CollisionObject(bvh_model(m), fcl.Transform(p[:3, :3], p[:3, 3])) for m, p in zip(meshes, poses)]
    out = np.zeros((len(T_all), len(meshes)), bool)
    for i, T in enumerate(T_all):
        for lo, hi in boxes:
            Tb = T @ trimesh.transformations.translation_matrix((lo + hi) / 2)
            box = fcl.CollisionObject(fcl.Box(*(hi - lo)), fcl.Transform(Tb[:3, :3], Tb[:3, 3]))
            for k, o in enumerate(objs):
                out[i, k] |= fcl.collide(box, o, fcl.CollisionRequest(), fcl.CollisionResult())
    return out


def test_collide_boxes_equals_fcl_on_random_poses(mug_asset):
    """Random gripper poses around a non-convex mug and a box: every (grasp, mesh) answer is FCL's."""
    rng = np.random.default_rng(3)
    meshes = [mug_asset.mesh, demo_asset("box").mesh]
    poses = [np.eye(4), trimesh.transformations.translation_matrix([0.12, 0.0, 0.0])]
    n = 400
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform([-0.15, -0.15, -0.15], [0.27, 0.15, 0.2], size=(n, 3))
    boxes = panda().collision_boxes()
    collider = MeshCollider(meshes, poses)
    got = collider.collide_boxes(boxes, T)
    ref = _fcl_triples(meshes, poses, T, boxes)
    np.testing.assert_array_equal(got, ref)
    assert 0.1 < got.mean() < 0.9
    np.testing.assert_array_equal(collider.in_collision(boxes, T), ref.any(axis=1))


def test_touching_faces_go_to_fcl():
    """A finger face flush with a box face (distance 0) is left to FCL, and the answer matches FCL's."""
    box = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    boxes = panda().collision_boxes()
    lo, hi = boxes[1]  # a finger
    T = np.tile(np.eye(4), (3, 1, 1))
    for i, gap in enumerate([0.0, 1e-3, -1e-3]):
        T[i, :3, 3] = [0.02 - lo[0] + gap, 0.0, -(lo[2] + hi[2]) / 2]  # finger's inner face at x = 0.02 + gap
    collider = MeshCollider([box], [np.eye(4)])
    got = collider.collide_boxes(boxes[1:2], T)[:, 0]
    status = collider._warp.status(boxes[1:2], T, np.full(3, -1), False)[:, 0, 0]
    assert status.tolist() == [UNDECIDED, SEPARATED, OVERLAP]
    ref = _fcl_triples([box], [np.eye(4)], T, boxes[1:2])[:, 0]
    np.testing.assert_array_equal(got, ref)
    assert got[1] == False and got[2] == True  # noqa: E712


def test_non_finite_poses_are_refused():
    box = demo_asset("box").mesh
    T = np.tile(np.eye(4), (3, 1, 1))
    T[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match="1 gripper poses are not finite .first: index 2"):
        MeshCollider([box], [np.eye(4)]).in_collision(panda().collision_boxes(), T)
    with pytest.raises(ValueError, match=r"mesh poses \[0\] are not finite"):
        MeshCollider([box], [T[2]])


def test_a_mesh_without_faces_touches_nothing():
    box = demo_asset("box").mesh
    T = np.eye(4)[None]
    got = MeshCollider([trimesh.Trimesh(), box], [np.eye(4), np.eye(4)]).collide_boxes(panda().collision_boxes(), T)
    assert got.tolist() == [[False, True]]
    assert not MeshCollider([trimesh.Trimesh()], [np.eye(4)]).in_collision(panda().collision_boxes(), T).any()
