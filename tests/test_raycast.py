"""The ray caster (Embree through embreex) against trimesh's float64 ray-triangle test and exact geometry."""

import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_triangle import RayMeshIntersector

from labels.raycast import RayCaster
from scenegen import demo_asset


def _rays(mesh, n, rng):
    o = mesh.centroid + rng.normal(size=(n, 3)) * mesh.extents.max()
    aim = rng.uniform(*mesh.bounds, size=(n, 3))  # towards points of the bounding box
    d = aim - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_first_hits_and_normals_match_trimesh_float64_rays():
    rng = np.random.default_rng(0)
    mesh = demo_asset("mug").mesh
    o, d = _rays(mesh, 3000, rng)
    t, normals = RayCaster(mesh).cast_normals(o, d)
    faces, rays, locs = RayMeshIntersector(mesh).intersects_id(o, d, multiple_hits=False, return_locations=True)
    ref_t = np.full(len(o), np.inf)
    ref_t[rays] = np.einsum("ij,ij->i", locs - o[rays], d[rays])
    ref_n = np.zeros((len(o), 3))
    ref_n[rays] = mesh.face_normals[faces]
    hit = np.isfinite(ref_t)
    assert 0.2 < hit.mean() < 0.9
    # a grazing ray may hit in one float precision and miss in the other: at most a handful
    assert (np.isfinite(t) != hit).sum() <= 3
    both = hit & np.isfinite(t)
    assert np.abs(t[both] - ref_t[both]).max() < 1e-5 * mesh.extents.max()
    same_face = np.abs(normals[both] - ref_n[both]).max(axis=1) < 1e-9
    assert same_face.mean() > 0.995
    assert np.allclose(np.linalg.norm(normals[np.isfinite(t)], axis=1), 1.0)
    assert (normals[~np.isfinite(t)] == 0).all()


def test_geometry_ids_inside_and_distance_on_two_boxes():
    a = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    b = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    b.apply_translation([0.3, 0, 0])
    rc = RayCaster([a, b])
    t, gid = rc.cast(np.array([[-0.2, 0.01, 0.02], [0.5, 0.01, 0.02]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]]))
    assert np.allclose(t, [0.15, 0.15], atol=1e-6) and gid.tolist() == [0, 1]
    rng = np.random.default_rng(1)
    p = rng.uniform([-0.1, -0.1, -0.1], [0.4, 0.1, 0.1], size=(4000, 3))
    q_a, q_b = np.abs(p), np.abs(p - [0.3, 0, 0])
    inside = (q_a < 0.05).all(axis=1) | (q_b < 0.05).all(axis=1)
    margin = np.minimum(np.abs(q_a - 0.05).min(axis=1), np.abs(q_b - 0.05).min(axis=1)) > 1e-5
    assert inside.sum() > 100
    assert (rc.inside(p)[margin] == inside[margin]).all()
    # distance from outside points: the box's exact point-to-box distance, the nearer box
    out = p[~inside][:60]

    def box_distance(q):
        return np.linalg.norm(np.maximum(q - 0.05, 0), axis=1)

    exact = np.minimum(box_distance(np.abs(out)), box_distance(np.abs(out - [0.3, 0, 0])))
    assert np.allclose(rc.distance(out), exact, atol=1e-7)


def test_distances_from_meshes_given_in_their_own_frames(mug_asset):
    """With ``frames`` (each mesh in its own frame and its pose), distances are those to the placed meshes, and
    the own-frame mesh's BVH is the one shared across casters (built once per mesh content)."""
    from scipy.spatial.transform import Rotation

    from labels.collide import _BVHS

    mesh = mug_asset.mesh
    poses = []
    for k, (angle, shift) in enumerate([(0.4, [0.3, 0.0, 0.1]), (2.1, [-0.2, 0.25, 0.0])]):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(angle * np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])).as_matrix()
        T[:3, 3] = shift
        poses.append(T)
    placed = [mesh.copy().apply_transform(T) for T in poses]
    p = np.random.default_rng(2).uniform([-0.4, -0.2, -0.2], [0.5, 0.45, 0.3], size=(40, 3))
    d_framed = RayCaster(placed, frames=[(mesh, T) for T in poses]).distance(p)

    def key(m):
        return (hash(m), len(m.vertices), len(m.faces))

    assert key(mesh) in _BVHS and not any(key(m) in _BVHS for m in placed)  # the asset's BVH, none of the copies'
    d_world = RayCaster(placed).distance(p)
    assert d_world.min() < 0.05 < d_world.max()  # some points near a mug, some far
    np.testing.assert_allclose(d_framed, d_world, atol=1e-9)
    with pytest.raises(ValueError, match="2 frames for 1 meshes"):
        RayCaster(placed[:1], frames=[(mesh, T) for T in poses])
