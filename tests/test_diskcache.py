"""The on-disk cache of derived arrays: hits, rebuilds of damaged files, off switch, and the real users
(the hand pieces' tables, stable poses) giving the same answers from a cold and a warm cache."""

from __future__ import annotations

import numpy as np

from labels.diskcache import cached_arrays


def test_a_second_call_reads_the_cache_and_damage_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(tmp_path))
    calls = []

    def build():
        calls.append(1)
        return {"a": np.arange(5.0), "b": np.eye(3, dtype=np.int16)}

    first = cached_arrays("test", 1, [np.ones(3), 0.5], build)
    second = cached_arrays("test", 1, [np.ones(3), 0.5], build)
    assert len(calls) == 1 and all(np.array_equal(first[k], second[k]) and first[k].dtype == second[k].dtype for k in first)
    cached_arrays("test", 1, [np.ones(3), 0.25], build)  # other inputs: another entry
    cached_arrays("test", 2, [np.ones(3), 0.5], build)  # another version: another entry
    assert len(calls) == 3
    for f in (tmp_path / "test").iterdir():
        f.write_bytes(b"damaged")
    again = cached_arrays("test", 1, [np.ones(3), 0.5], build)
    assert len(calls) == 4 and np.array_equal(again["a"], first["a"])


def test_kept_entries_are_read_once_read_only_and_the_oldest_go_first(tmp_path, monkeypatch):
    from labels import diskcache

    monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(diskcache, "_kept", {})
    monkeypatch.setattr(diskcache, "KEEP_BYTES", 3 * 8000)
    reads = []
    real_read = diskcache.read_arrays
    monkeypatch.setattr(diskcache, "read_arrays", lambda path: reads.append(path) or real_read(path))
    build = lambda k: (lambda: {"a": np.full(1000, float(k))})  # noqa: E731  8000 bytes each
    first = cached_arrays("test", 1, [0.0], build(0), keep=True)  # built (the read finds no file)
    assert cached_arrays("test", 1, [0.0], build(0), keep=True) is first and len(reads) == 1  # kept: not read again
    assert not first["a"].flags.writeable
    assert cached_arrays("test", 1, [0.0], build(0))["a"].flags.writeable and len(reads) == 2  # without keep: the file
    for k in (1, 2, 3):  # a fourth entry of 8000 bytes is beyond the budget: the oldest, k = 0, goes
        cached_arrays("test", 1, [float(k)], build(k), keep=True)
    assert len(diskcache._kept) == 3 and cached_arrays("test", 1, [3.0], build(3), keep=True)["a"][0] == 3.0
    n = len(reads)
    again = cached_arrays("test", 1, [0.0], build(0), keep=True)
    assert len(reads) == n + 1 and again is not first and np.array_equal(again["a"], first["a"])  # read from its file


def test_off_and_an_unwritable_folder_only_cost_the_rebuild(tmp_path, monkeypatch):
    monkeypatch.setenv("SCENEGEN_CACHE_DIR", "off")
    n = []
    for _ in range(2):
        cached_arrays("test", 1, [1.0], lambda: n.append(1) or {"x": np.zeros(1)})
    assert len(n) == 2 and not any(tmp_path.iterdir())
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(blocker))  # writing under a file fails
    assert cached_arrays("test", 1, [1.0], lambda: {"x": np.ones(2)})["x"].tolist() == [1.0, 1.0]


def test_hand_tables_and_stable_poses_are_the_same_cold_and_warm(tmp_path, monkeypatch):
    from labels import panda
    from labels.collide import _face_planes, _piece_tables
    from scenegen import demo_asset

    monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(tmp_path))
    piece = panda().collision_pieces()[0]
    planes = _face_planes(piece)
    cold = _piece_tables(piece, planes, piece.bounds[0], piece.bounds[1])
    warm = _piece_tables(piece, planes, piece.bounds[0], piece.bounds[1])
    assert cold.keys() == warm.keys() and all(np.array_equal(cold[k], warm[k]) for k in cold)
    assert (cold["grid"] == -1).any() and (cold["grid"] >= 0).any()  # inside and outside cells
    T1, p1 = demo_asset("mug").stable_poses
    T2, p2 = demo_asset("mug").stable_poses  # a new asset: from the cache
    assert np.array_equal(T1, T2) and np.array_equal(p1, p2) and abs(p1.sum() - 1) < 1e-9
    assert len(list((tmp_path / "stable_poses").iterdir())) == 1


def test_sampled_object_grasps_are_sampled_once_and_read_back_the_same(tmp_path, monkeypatch):
    from labels import panda
    from scenegen import demo_asset
    from scenegen.app import pipeline

    monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(tmp_path))
    real, calls = pipeline.sample_object_grasps, []
    monkeypatch.setattr(pipeline, "sample_object_grasps", lambda *a, **k: calls.append(k["num"]) or real(*a, **k))
    asset, gripper = demo_asset("box"), panda()
    seed = np.random.SeedSequence([3, 7])
    cold = pipeline.cached_object_grasps(asset, num=60, seed=seed, gripper=gripper)
    warm = pipeline.cached_object_grasps(demo_asset("box"), num=60, seed=np.random.SeedSequence([3, 7]), gripper=gripper)
    direct = real(asset, num=60, rng=np.random.default_rng(np.random.SeedSequence([3, 7])), gripper=gripper)
    assert calls == [60] and len(cold) == 60
    assert np.array_equal(cold.transforms, warm.transforms) and np.array_equal(cold.transforms, direct.transforms)
    # anything the grasps depend on is part of the key: the count, the seed, the hand model, the mesh
    pipeline.cached_object_grasps(asset, num=61, seed=seed, gripper=gripper)
    other = pipeline.cached_object_grasps(asset, num=60, seed=np.random.SeedSequence([4, 7]), gripper=gripper)
    pipeline.cached_object_grasps(asset, num=60, seed=seed, gripper=panda("boxes"))
    pipeline.cached_object_grasps(demo_asset("box", scale=0.5), num=60, seed=seed, gripper=gripper)
    assert calls == [60, 61, 60, 60, 60] and not np.array_equal(other.transforms, cold.transforms)


def test_triangle_trees_and_body_widths_come_back_from_the_cache_unchanged(tmp_path, monkeypatch):
    from labels import collide
    from scenegen import demo_asset

    monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(tmp_path))
    mesh = demo_asset("mug").mesh
    direct = collide.triangle_tree(mesh)
    cold, warm = collide._cached_triangle_tree(mesh), collide._cached_triangle_tree(mesh.copy())
    for a, b, c in zip(direct, cold, warm):
        assert a.dtype == c.dtype and np.array_equal(a, b) and np.array_equal(a, c)
    moved = mesh.copy().apply_translation([0.01, 0, 0])
    collide._cached_triangle_tree(moved)
    assert len(list((tmp_path / "triangle_trees").iterdir())) == 2  # new content, new entry
    collide._BODY_WIDTHS.clear()
    width = collide._cached_body_width(mesh)
    collide._BODY_WIDTHS.clear()  # the next one comes from the disk
    assert collide._cached_body_width(mesh.copy()) == width == collide._body_width(mesh) > 0
    assert len(list((tmp_path / "body_widths").iterdir())) == 1
