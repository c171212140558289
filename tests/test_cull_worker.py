"""The culling worker (labels/cull_worker.py): a forked process that culls as this one does, and falls back."""

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from labels import MeshCollider, collision_free_grasps, panda
from labels.cull_worker import ENV, CullWorker
from scenegen import add_scene_grasps, demo_asset, demo_table, make_scene


@pytest.fixture(scope="module")
def scene_and_grasps():
    """Demo objects on the demo table, and 600 random gripper poses around each placed one."""
    objs = [demo_asset(n) for n in ("mug", "bowl", "box", "cylinder")]
    scene = make_scene(demo_table(), objs, rng=np.random.default_rng(0), seed=0)
    rng = np.random.default_rng(1)
    grasps, owners = [], []
    for o in scene.placed:
        T = np.tile(np.eye(4), (600, 1, 1))
        T[:, :3, :3] = Rotation.random(600, random_state=rng.integers(2**31)).as_matrix()
        T[:, :3, 3] = o.T_world_object[:3, 3] + rng.normal(0, 0.08, (600, 3)) - 0.1 * T[:, :3, 2]
        grasps.append(T)
        owners.append(scene.objects.index(o))
    meshes = [o.asset.work_mesh for o in scene.objects]
    poses = np.array([o.T_world_object for o in scene.objects])
    return scene, meshes, poses, grasps, owners


@pytest.mark.parametrize("hand", ["mesh", "boxes"])
def test_the_worker_answers_as_culling_here(scene_and_grasps, hand):
    _, meshes, poses, grasps, owners = scene_and_grasps
    with CullWorker(hand) as worker:
        got = worker.collision_free(meshes, poses, grasps, owners)
    here = collision_free_grasps(panda(hand), MeshCollider(meshes, poses), grasps, owners)
    assert got is not None and len(got) == len(here)
    for a, b in zip(got, here):
        np.testing.assert_array_equal(a, b)
    free = np.concatenate(here)
    assert 0.05 < free.mean() < 0.95  # both answers occur


def test_scene_grasps_are_the_same_with_and_without_a_worker(scene_and_grasps, monkeypatch):
    scene, *_ = scene_and_grasps
    from labels import GraspSet

    rng = np.random.default_rng(2)
    for o in scene.placed:  # object-frame grasps for every placed object
        T = np.tile(np.eye(4), (300, 1, 1))
        T[:, :3, :3] = Rotation.random(300, random_state=rng.integers(2**31)).as_matrix()
        T[:, :3, 3] = rng.normal(0, 0.06, (300, 3))
        o.asset.grasps = GraspSet(T)
    try:
        add_scene_grasps(scene)
        here = [o.grasps.collision_free.copy() for o in scene.placed]
        with CullWorker("mesh") as worker:
            add_scene_grasps(scene, worker=worker)
        assert worker.hand_model == "panda/mesh"
        for o, h in zip(scene.placed, here):
            np.testing.assert_array_equal(o.grasps.collision_free, h)
        # a worker for another hand model is not used: the boxes hand culls here
        with CullWorker("boxes") as worker:
            add_scene_grasps(scene, worker=worker)
        for o, h in zip(scene.placed, here):
            np.testing.assert_array_equal(o.grasps.collision_free, h)
    finally:
        for o in scene.placed:
            o.asset.grasps = None


def test_a_dead_worker_or_none_leaves_culling_here(scene_and_grasps, monkeypatch):
    _, meshes, poses, grasps, owners = scene_and_grasps
    worker = CullWorker()
    worker._proc.kill()
    worker._proc.join()
    assert worker.collision_free(meshes, poses, grasps, owners) is None
    worker.close()
    assert worker.collision_free(meshes, poses, grasps, owners) is None  # closed: no answer, no error
    monkeypatch.setenv(ENV, "0")
    with CullWorker() as off:
        assert off._proc is None and off.collision_free(meshes, poses, grasps, owners) is None


def test_an_error_in_the_worker_is_raised_here(scene_and_grasps):
    """Bad input fails in the worker; the caller then culls itself and raises the error as it always did."""
    _, meshes, poses, grasps, owners = scene_and_grasps
    bad = [g.copy() for g in grasps]
    bad[0][3, 0, 3] = np.nan
    with CullWorker() as worker:
        assert worker.collision_free(meshes, poses, bad, owners) is None
        assert worker.collision_free(meshes, poses, grasps, owners) is not None  # it goes on serving
    with pytest.raises(ValueError, match="not finite"):
        collision_free_grasps(panda(), MeshCollider(meshes, poses), bad, owners)


def test_a_worker_closed_while_it_starts_ends_at_once():
    """A caller that fails early (bad input) does not wait for the worker's start-up."""
    worker = CullWorker()
    proc = worker._proc
    t0 = time.perf_counter()
    worker.close()
    assert time.perf_counter() - t0 < 1.5
    assert not proc.is_alive()
