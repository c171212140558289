import fcl
import numpy as np
import pytest
import trimesh

from labels import GraspSamplingError, MeshCollider, bvh_model, collision_free_grasps, panda, sample_antipodal
from scipy.spatial.transform import Rotation

from labels._hand_kernels import OVERLAP, SEPARATED, UNDECIDED
from labels.antipodal import points_in_box
from scenegen import add_scene_grasps, demo_asset


def _independent_collisions(mesh, T_grasps, gripper=None):
    """trimesh's own collision manager (FCL mesh-vs-mesh) with the gripper's collision pieces as meshes."""
    g = gripper or panda()
    manager = trimesh.collision.CollisionManager()
    manager.add_object("object", mesh)
    pieces = g.collision_pieces()
    hits = []
    for T in T_grasps:
        hits.append(any(manager.in_collision_single(b, transform=T) for b in pieces))
    return np.array(hits)


def _fcl_hand(meshes, poses, T_all, gripper):
    """(N, M) per-grasp FCL answers for a gripper's collision model: each piece as a BVH of its surface
    (mesh model, FCL mesh-vs-mesh) or as an FCL box (box model), against each mesh, one grasp at a time."""
    objs = [fcl.CollisionObject(bvh_model(m), fcl.Transform(p[:3, :3], p[:3, 3])) for m, p in zip(meshes, poses)]
    pieces = gripper.collision_pieces()
    if gripper.collision == "boxes":
        shapes = [(fcl.Box(*p.extents), p.bounds.mean(axis=0)) for p in pieces]
    else:
        shapes = [(bvh_model(p), np.zeros(3)) for p in pieces]
    out = np.zeros((len(T_all), len(meshes)), bool)
    for i, T in enumerate(T_all):
        for geom, centre in shapes:
            piece = fcl.CollisionObject(geom, fcl.Transform(T[:3, :3], T[:3, :3] @ centre + T[:3, 3]))
            for k, o in enumerate(objs):
                out[i, k] |= fcl.collide(piece, o, fcl.CollisionRequest(), fcl.CollisionResult())
    return out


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


def _reference(collider_meshes, poses, T_all, owners, gripper=None):
    """Per-grasp FCL mesh-vs-mesh: the hand's pieces against every other mesh, one grasp at a time."""
    hits = _fcl_hand(collider_meshes, poses, T_all, gripper or panda())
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
    np.testing.assert_array_equal(collider.in_collision(panda("boxes"), T), _fcl_hand(meshes, poses, T, panda("boxes")).any(axis=1))


def _thin_concave_flat(mug):
    """A 1 mm plate, the real (concave) mug, a flat 4 mm disc and a tall thin rod, spread along x."""
    plate = trimesh.creation.box(extents=[0.12, 0.09, 0.001])
    disc = trimesh.creation.cylinder(radius=0.05, height=0.004, sections=48)
    rod = trimesh.creation.cylinder(radius=0.003, height=0.2, sections=12)
    meshes = [plate, mug, disc, rod]
    poses = [trimesh.transformations.translation_matrix([x, 0.0, 0.0]) for x in (0.0, 0.3, 0.6, 0.9)]
    return meshes, poses


def _poses_near(meshes, poses, rng, n):
    """Random gripper poses whose fingertips sit close to a random surface point of a random mesh."""
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    which = rng.integers(len(meshes), size=n)
    for i, k in enumerate(which):
        p, _ = trimesh.sample.sample_surface(meshes[k], 1, seed=int(rng.integers(1 << 31)))
        target = poses[k][:3, :3] @ p[0] + poses[k][:3, 3] + rng.normal(0, 0.01, 3)
        T[i, :3, 3] = target - T[i, :3, :3] @ [0.0, 0.0, rng.uniform(0.03, 0.12)]
    return T


def test_mesh_hand_equals_fcl_mesh_vs_mesh_on_thin_concave_flat(mug_asset):
    """The hand's convex pieces near a thin plate, a concave mug, a flat disc and a rod: FCL mesh-vs-mesh's
    answer for every (grasp, mesh), and the box model stays conservative."""
    rng = np.random.default_rng(7)
    meshes, poses = _thin_concave_flat(mug_asset.mesh)
    T = _poses_near(meshes, poses, rng, 1500)
    collider = MeshCollider(meshes, poses)
    got = collider.collide(panda(), T)
    ref = _fcl_hand(meshes, poses, T, panda())
    np.testing.assert_array_equal(got, ref)
    assert 0.2 < got.any(axis=1).mean() < 0.95
    for k in range(len(meshes)):
        assert got[:, k].any() and not got[:, k].all()
    np.testing.assert_array_equal(collider.in_collision(panda(), T), ref.any(axis=1))
    boxes = collider.collide(panda("boxes"), T)
    assert not (got & ~boxes).any()  # boxes enclose the pieces: never free where the mesh collides
    assert (boxes & ~got).any()  # and reject some grasps the hand can make


def test_mesh_hand_parallel_and_flush_faces_go_to_fcl():
    """Palm bottom parallel to a table top, a finger pad flush with a box face: FCL decides, same answer."""
    table = trimesh.creation.box(extents=[1.0, 1.0, 0.02])
    box = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    g = panda()
    pad_x = float(g.collision_pieces()[1].bounds[0, 0])  # inner face of the +x finger
    T = np.tile(np.eye(4), (6, 1, 1))
    for i, gap in enumerate([0.0, 1e-3, -1e-3]):
        T[i, :3, 3] = [0.02 - pad_x + gap, 0.0, -0.1]  # the +x finger's pad at x = 0.02 + gap, beside the box
    # the palm upside down (approach +z), its flat flange end on the table top (z = 0.01) plus a gap
    palm_lo = float(g.collision_pieces()[0].bounds[0, 2])
    for i, gap in enumerate([0.0, 1e-3, -1e-3]):
        T[3 + i, :3, 3] = [2.0, 0.0, 0.01 - palm_lo + gap]
    meshes, poses = [box, table], [np.eye(4), trimesh.transformations.translation_matrix([2.0, 0.0, 0.0])]
    collider = MeshCollider(meshes, poses)
    got = collider.collide(g, T)
    np.testing.assert_array_equal(got, _fcl_hand(meshes, poses, T, g))
    assert got[:, 0].tolist()[1:3] == [False, True] and got[:, 1].tolist()[4:6] == [False, True]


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
    status = collider._status(collider._box_hand(boxes[1:2]), T, np.full(3, -1), False)[:, 0, 0]
    assert status.tolist() == [UNDECIDED, SEPARATED, OVERLAP]
    ref = _fcl_triples([box], [np.eye(4)], T, boxes[1:2])[:, 0]
    np.testing.assert_array_equal(got, ref)
    assert got[1] == False and got[2] == True  # noqa: E712


def test_non_finite_poses_are_refused():
    box = demo_asset("box").mesh
    T = np.tile(np.eye(4), (3, 1, 1))
    T[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match="1 gripper poses are not finite .first: index 2"):
        MeshCollider([box], [np.eye(4)]).in_collision(panda(), T)
    with pytest.raises(ValueError, match=r"mesh poses \[0\] are not finite"):
        MeshCollider([box], [T[2]])


def test_a_mesh_without_faces_touches_nothing():
    box = demo_asset("box").mesh
    T = np.eye(4)[None]
    got = MeshCollider([trimesh.Trimesh(), box], [np.eye(4), np.eye(4)]).collide_boxes(panda().collision_boxes(), T)
    assert got.tolist() == [[False, True]]
    assert not MeshCollider([trimesh.Trimesh()], [np.eye(4)]).in_collision(panda(), T).any()
    assert MeshCollider([trimesh.Trimesh(), box], [np.eye(4), np.eye(4)]).collide(panda(), T).tolist() == [[False, True]]


def test_a_body_wholly_inside_the_hand_touches_nothing_but_a_thick_one_does():
    """FCL's mesh-vs-mesh semantics: a small ball wholly inside the hand body touches no surface; a ball
    too thick to fit, with its centre in the same place, crosses it (the shortcut for bodies that cannot
    fit inside a piece is sound)."""
    g = panda()
    palm = g.collision_pieces()[0]
    centre = palm.bounds.mean(axis=0)
    small = trimesh.creation.icosphere(subdivisions=2, radius=0.01)
    thick = trimesh.creation.icosphere(subdivisions=3, radius=0.045)  # 9 cm across: cannot fit in the 6 cm body
    poses = [trimesh.transformations.translation_matrix(centre + [0.5 * k, 0, 0]) for k in range(2)]
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, 0, 3] = 0.5
    collider = MeshCollider([small, thick], poses)
    got = collider.collide(g, T)
    ref = _fcl_hand([small, thick], poses, T, g)
    np.testing.assert_array_equal(got, ref)
    assert got[0].tolist() == [False, False] and got[1].tolist() == [False, True]
    assert collider.collide(panda("boxes"), T)[0, 0]  # solid boxes: the small ball is in the box


def test_a_convex_pieces_grid_is_what_its_cells_corners_say():
    """The inside/outside grid of a convex hand piece (one matrix product over the cells' centres) agrees, cell
    by cell, with evaluating every plane at the cell's 8 corners: -1 where all corners lie deeper than EPS
    inside, else the plane the corners lie farthest beyond (by more than EPS), else -2."""
    from labels.collide import EPS, _cell_grid, _face_planes

    rng = np.random.default_rng(4)
    piece = trimesh.convex.convex_hull(rng.normal(size=(40, 3)) * [0.02, 0.01, 0.015])  # a tilted-faced body
    planes = _face_planes(piece)
    lo, hi = piece.bounds
    origin, cell, grid, sdf = _cell_grid(planes, lo, hi)
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in grid.shape], indexing="ij"), axis=-1).reshape(-1, 3)
    corners = origin + cell * (idx[:, None, :] + np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)]))
    values = corners @ planes[:, :3].T - planes[:, 3]  # (cells, 8, planes)
    want = np.full(len(idx), -2)
    least = values.min(axis=1)
    beyond = least.max(axis=1) > EPS
    want[beyond] = least.argmax(axis=1)[beyond]
    want[(values.max(axis=1) < -EPS).all(axis=1)] = -1
    assert (want == -1).sum() > 100 and (want >= 0).sum() > 100 and (want == -2).sum() > 100  # all three kinds
    np.testing.assert_array_equal(grid.reshape(-1), want)
    centres = origin + cell * (idx + 0.5)
    np.testing.assert_allclose(sdf.reshape(-1), (centres @ planes[:, :3].T - planes[:, 3]).max(axis=1), atol=1e-12)
