"""The culling worker (labels/cull_worker.py): a forked process that runs the hand's kernel as this one does, and
the fall-back to this process where it cannot."""

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from labels import GraspSet, MeshCollider, collision_free_grasps, panda
from labels.cull_worker import ENV, CullWorker
from scenegen import add_scene_grasps, demo_asset, demo_table, make_scene


def _random_poses(rng, n, centre, spread):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(2**31)).as_matrix()
    T[:, :3, 3] = centre + rng.normal(0, spread, (n, 3)) - 0.1 * T[:, :3, 2]
    return T


@pytest.fixture(scope="module")
def scene_and_grasps():
    """Demo objects on the demo table, and 600 random gripper poses around each placed one."""
    objs = [demo_asset(n) for n in ("mug", "bowl", "box", "cylinder")]
    scene = make_scene(demo_table(), objs, rng=np.random.default_rng(0), seed=0)
    rng = np.random.default_rng(1)
    grasps = [_random_poses(rng, 600, o.T_world_object[:3, 3], 0.08) for o in scene.placed]
    owners = [scene.objects.index(o) for o in scene.placed]
    meshes = [o.asset.work_mesh for o in scene.objects]
    poses = np.array([o.T_world_object for o in scene.objects])
    return scene, meshes, poses, grasps, owners


def test_the_worker_answers_as_culling_here(scene_and_grasps):
    _, meshes, poses, grasps, owners = scene_and_grasps
    with CullWorker() as worker:
        for hand in ("mesh", "boxes"):  # one worker serves either hand model: the hand's arrays come with the request
            here = collision_free_grasps(panda(hand), MeshCollider(meshes, poses), grasps, owners)
            remote = worker.collider(meshes, poses)
            answered = worker.answered
            got = collision_free_grasps(panda(hand), remote, grasps, owners)
            assert worker.answered == answered + 1  # the worker answered
            # the arrays went with the first request only; a second one reuses the worker's structs
            again = collision_free_grasps(panda(hand), remote, grasps[:1], owners[:1])
            assert worker.answered == answered + 2
            for a, b in zip(got, here):
                np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(again[0], here[0])
            free = np.concatenate(here)
            assert 0.05 < free.mean() < 0.95  # both answers occur


def test_scene_grasps_are_the_same_with_and_without_a_worker(scene_and_grasps):
    scene, *_ = scene_and_grasps
    rng = np.random.default_rng(2)
    for o in scene.placed:  # object-frame grasps for every placed object
        o.asset.grasps = GraspSet(_random_poses(rng, 300, np.zeros(3), 0.06))
    try:
        add_scene_grasps(scene)
        here = [o.grasps.collision_free.copy() for o in scene.placed]
        assert 0 < np.concatenate(here).mean() < 1
        with CullWorker() as worker:
            add_scene_grasps(scene, worker=worker)
            assert worker.answered == 1
        for o, h in zip(scene.placed, here):
            np.testing.assert_array_equal(o.grasps.collision_free, h)
    finally:
        for o in scene.placed:
            o.asset.grasps = None


def test_a_dead_closed_or_switched_off_worker_leaves_the_test_here(scene_and_grasps, monkeypatch):
    _, meshes, poses, grasps, owners = scene_and_grasps
    here = collision_free_grasps(panda(), MeshCollider(meshes, poses), grasps, owners)
    worker = CullWorker()
    worker._proc.kill()
    worker._proc.join()
    remote = worker.collider(meshes, poses)
    got = collision_free_grasps(panda(), remote, grasps, owners)
    assert worker.answered == 0 and worker._proc is None  # tested here; the lost worker is let go
    worker.close()
    monkeypatch.setenv(ENV, "0")
    with CullWorker() as off:
        assert off._proc is None
        got_off = collision_free_grasps(panda(), off.collider(meshes, poses), grasps, owners)
    for a, b, c in zip(got, got_off, here):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, c)


def test_bad_input_and_an_error_in_the_worker(scene_and_grasps):
    """Bad grasps raise here as they always did; a request the worker fails on runs here instead, with the same
    answers, and the worker goes on serving (the arrays it lost go again with the next request)."""
    _, meshes, poses, grasps, owners = scene_and_grasps
    bad = [g.copy() for g in grasps]
    bad[0][3, 0, 3] = np.nan
    here = collision_free_grasps(panda(), MeshCollider(meshes, poses), grasps, owners)
    with CullWorker() as worker:
        with pytest.raises(ValueError, match="not finite"):
            collision_free_grasps(panda(), worker.collider(meshes, poses), bad, owners)
        status = worker.status

        class Gridless:  # the worker gets a hand without its grid
            def __init__(self, hand):
                self.key = hand.key
                self.arrays = {k: v for k, v in hand.arrays.items() if k != "grid"}

        def broken(hand, *args, **kwargs):
            return status(Gridless(hand), *args, **kwargs)

        worker.status = broken
        got = collision_free_grasps(panda(), worker.collider(meshes, poses), grasps, owners)
        assert worker.answered == 0  # it failed: tested here
        del worker.status
        remote = worker.collider(meshes, poses)
        again = collision_free_grasps(panda(), remote, grasps, owners)
        assert worker.answered == 1
    for a, b, c in zip(got, again, here):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, c)


def test_an_offered_hand_is_read_there_and_a_damaged_file_is_sent_for(scene_and_grasps, monkeypatch, tmp_path):
    """make-scene offers the worker the hand's disk cache file before it places the objects: the worker reads it,
    and the request that culls sends no hand arrays. Where the offered file is damaged, the worker asks for the
    arrays and gets them with the same request. Either way the answers are those culled here."""
    from labels import collide

    monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(collide, "_HANDS", {})  # hands made under another cache folder are not reused
    _, meshes, poses, grasps, owners = scene_and_grasps
    here = collision_free_grasps(panda(), MeshCollider(meshes, poses), grasps, owners)  # fills the cache
    hand = collide.gripper_hand(panda())
    assert hand.cache_file is not None and hand.cache_file.startswith(str(tmp_path))
    for damaged in (False, True):
        with CullWorker() as worker:
            sent = []
            send = worker._conn.send
            monkeypatch.setattr(worker._conn, "send", lambda msg: (sent.append(msg), send(msg))[1])
            if damaged:
                monkeypatch.setattr(collide._Hand, "cache_file", property(lambda self: str(tmp_path / "not_a_cache.npz")))
                (tmp_path / "not_a_cache.npz").write_bytes(b"damaged")
            worker.offer_hand(panda())
            assert sent[0][0] == "hand"
            got = collision_free_grasps(panda(), worker.collider(meshes, poses), grasps, owners)
            assert worker.answered == 1  # the worker answered
            requests = [m for m in sent if m[0] == "status"]
            assert requests[0][2] is None  # no arrays with the first request
            assert len(requests) == (2 if damaged else 1) and (requests[-1][2] is not None) == damaged
        for a, c in zip(got, here):
            np.testing.assert_array_equal(a, c)


def test_a_worker_closed_while_it_starts_ends_at_once():
    """A caller that fails early (bad input) does not wait for the worker's start-up."""
    worker = CullWorker()
    proc = worker._proc
    t0 = time.perf_counter()
    worker.close()
    assert not proc.is_alive()  # close() waits until it has ended
    assert time.perf_counter() - t0 < 3.0  # 0.05 s for it to end, then stopped: not its whole start-up


def test_a_released_worker_exits_by_itself_and_later_tests_run_here(scene_and_grasps):
    """make-scene releases its worker before writing: the worker ends without being waited for, a later request
    runs in the calling process with the same answers, and close() afterwards finds the worker gone."""
    _, meshes, poses, grasps, owners = scene_and_grasps
    here = collision_free_grasps(panda(), MeshCollider(meshes, poses), grasps, owners)
    worker = CullWorker()
    proc = worker._proc
    first = collision_free_grasps(panda(), worker.collider(meshes, poses), grasps, owners)
    assert worker.answered == 1
    worker.release()
    assert worker._proc is proc  # not waited for: close() joins it later
    proc.join(timeout=10.0)
    assert not proc.is_alive() and proc.exitcode == 0  # it ended by itself, not stopped
    after = collision_free_grasps(panda(), worker.collider(meshes, poses), grasps, owners)
    assert worker.answered == 1  # the second request ran here
    worker.close()
    assert worker._proc is None
    worker.release()  # both idempotent
    for a, b, c in zip(first, after, here):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, c)


NO_TRIMESH_IN_THE_WORKER = """
import sys

sys.modules["trimesh"] = None  # importing trimesh or FCL fails while the worker is forked
sys.modules["fcl"] = None
from labels.cull_worker import CullWorker

worker = CullWorker()
del sys.modules["trimesh"], sys.modules["fcl"]
import numpy as np
from labels import MeshCollider, collision_free_grasps, panda
from scenegen import demo_asset, demo_table, make_scene

scene = make_scene(demo_table(), [demo_asset("mug"), demo_asset("box")], rng=np.random.default_rng(0), seed=0)
meshes = [o.asset.work_mesh for o in scene.objects]
poses = np.array([o.T_world_object for o in scene.objects])
o = scene.placed[0]
T = np.tile(np.eye(4), (200, 1, 1))
T[:, :3, 3] = o.T_world_object[:3, 3] + np.random.default_rng(1).normal(0, 0.05, (200, 3))
owner = [scene.objects.index(o)]
got = collision_free_grasps(panda(), worker.collider(meshes, poses), [T], owner)
assert worker.answered == 1, "the worker needed trimesh or FCL"
np.testing.assert_array_equal(got[0], collision_free_grasps(panda(), MeshCollider(meshes, poses), [T], owner)[0])
worker.close()
"""


def test_the_worker_needs_neither_trimesh_nor_fcl():
    """make-scene forks its worker before importing trimesh: the worker must run the kernel on NumPy and Warp
    alone (a worker that imported trimesh would fail here, and the test would run in the caller)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", NO_TRIMESH_IN_THE_WORKER], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
