import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import trimesh

from scenegen import Dataset, ObjectOptions, ScenegenError
from scenegen.app.dataset import DatasetSpec, file_sha256, generate_dataset
from scenegen.app.executors import DaskExecutor, LocalExecutor

SPEC = DatasetSpec(objects=("demo:mug", "demo:box", "demo:cylinder"), objects_per_scene=(2, 3), views=1, grasps_per_object=100, seed=5)


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted((root / "scenes").rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    ex = LocalExecutor(1)
    try:
        generate_dataset(out, SPEC, 3, executor=ex)
    finally:
        ex.close()
    return out


def test_same_bytes_for_any_workers_and_backend(reference, tmp_path):
    ex = LocalExecutor(2)
    try:
        generate_dataset(tmp_path / "two", SPEC, 3, executor=ex)
    finally:
        ex.close()
    assert _files(tmp_path / "two") == _files(reference)
    dask = DaskExecutor(2)
    try:
        assert "127.0.0.1" in dask.client.scheduler.address
        generate_dataset(tmp_path / "dask", SPEC, 3, executor=dask)
    finally:
        dask.close()
    assert _files(tmp_path / "dask") == _files(reference)


def test_manifest_matches_files_and_consumer_api(reference):
    manifest = json.loads((reference / "manifest.json").read_text())
    assert sorted(manifest["done"]) == sorted(p.name for p in (reference / "scenes").iterdir())
    for name, entry in manifest["done"].items():
        assert file_sha256(reference / "scenes" / name / "scene.h5") == entry["sha256"]
    ds = Dataset(reference)
    assert len(ds) == 3 and [s.path.name for s in ds] == ["000000", "000001", "000002"]
    s = ds[1]
    assert 2 <= len(s.scene.placed) <= 3
    v = s.view(0)
    assert v["depth"].shape == v["mask"].shape and v["points_world"].shape == (len(v["point_ids"]), 3)
    g = next(iter(s.grasps().values()))
    assert g["transforms"].shape[1:] == (4, 4) and g["success"].dtype == bool


def test_corrupt_scene_is_made_again(reference, tmp_path):
    import shutil

    out = tmp_path / "c"
    shutil.copytree(reference, out)
    victim = out / "scenes" / "000001" / "scene.h5"
    victim.write_bytes(victim.read_bytes()[:1000])
    ex = LocalExecutor(1)
    try:
        generate_dataset(out, SPEC, 3, executor=ex)
    finally:
        ex.close()
    assert _files(out) == _files(reference)


def test_failing_scene_is_recorded_and_the_run_goes_on(tmp_path):
    bad = tmp_path / "open.stl"
    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(bad)
    spec = DatasetSpec(objects=("demo:box", str(bad)), objects_per_scene=(1, 1), views=0, grasps_per_object=50, seed=1)
    ex = LocalExecutor(2)
    try:
        manifest = generate_dataset(tmp_path / "d", spec, 6, executor=ex)
    finally:
        ex.close()
    assert manifest.failed and manifest.done
    assert len(manifest.failed) + len(manifest.done) == 6
    assert all("open.stl" in e and "watertight" in e for e in manifest.failed.values())
    # the compacted manifest holds what the run returned, the journal is folded into it
    assert json.loads((tmp_path / "d" / "manifest.json").read_text())["failed"] == manifest.failed
    assert not (tmp_path / "d" / "journal.jsonl").exists()
    with pytest.raises(ValueError, match="other options"):
        generate_dataset(tmp_path / "d", SPEC, 1, executor=None)


def test_resume_after_a_killed_run(reference, tmp_path):
    out = tmp_path / "k"
    args = [sys.executable, "-m", "scenegen.app.cli", "make-dataset", "--out", str(out), "--scenes", "3", "--views", "1",
            "--grasps", "100", "--objects", "demo:mug", "demo:box", "demo:cylinder", "--num-objects", "2", "3",
            "--seed", "5", "--workers", "1"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.time()
    while time.time() - t0 < 120:
        j = out / "journal.jsonl"  # one line per finished scene
        if j.exists() and j.read_text().count("\n") >= 1:
            break
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its worker, mid-run
    proc.wait()
    with open(out / "journal.jsonl", "a") as f:
        f.write('{"scene": "000002", "do')  # as if killed while writing a line: ignored, the scene made again
    manifest = Dataset(out).manifest  # still valid: the snapshot plus the journal
    assert 1 <= len(manifest.done) <= 3
    r = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "ATTENTION" not in r.stderr, r.stderr  # the workers' renderers keep Mesa's GL thread off, quietly
    assert _files(out) == _files(reference)
    assert not (out / ".tmp").exists()


def test_contact_graspnet_export(tmp_path, mug_h5):
    from labels import panda
    from scenegen.app.cgn import export_contact_graspnet

    spec = DatasetSpec(objects=(str(mug_h5),), supports=("demo:cgn_table",), objects_per_scene=(3, 3), views=0, seed=2)
    ex = LocalExecutor(1)
    try:
        generate_dataset(tmp_path / "d", spec, 2, executor=ex)
    finally:
        ex.close()
    files = export_contact_graspnet(tmp_path / "d", tmp_path / "cgn")
    assert sorted(p.name for p in (tmp_path / "cgn" / "scene_contacts").iterdir()) == ["000000.npz", "000001.npz"]
    ds = Dataset(tmp_path / "d")
    for f, item in zip(files, ds):
        z = np.load(f)  # no pickle needed: no object arrays
        assert set(z.files) == {"obj_paths", "obj_scales", "obj_transforms", "grasp_transforms", "scene_contact_points", "obj_grasp_idcs"}
        k = len(item.scene.placed)
        assert z["obj_paths"].dtype.kind == "U" and z["obj_paths"].shape == (k,)
        assert z["obj_scales"].shape == (k,) and z["obj_transforms"].shape == (k, 4, 4)
        n = len(z["grasp_transforms"])
        assert n > 0 and z["grasp_transforms"].shape == (n, 4, 4) and z["scene_contact_points"].shape == (n, 2, 3)
        assert z["obj_grasp_idcs"].shape == (k,) and z["obj_grasp_idcs"][-1] == n
        # the loader's convention: load, scale, centre on the vertex mean, pose -> our world-frame object
        for rel, s, T, o in zip(z["obj_paths"], z["obj_scales"], z["obj_transforms"], item.scene.placed):
            m = trimesh.load(tmp_path / "cgn" / rel, force="mesh")
            m.apply_scale(s)
            m.apply_translation(-m.vertices.mean(axis=0))
            m.apply_transform(T)
            np.testing.assert_allclose(m.bounds, o.mesh_world.bounds, atol=1e-6)
        # contacts lie on the object surfaces, between the fingers
        start = 0
        g = panda()
        for end, o in zip(z["obj_grasp_idcs"], item.scene.placed):
            c = z["scene_contact_points"][start:end].reshape(-1, 3)
            if len(c):
                d = np.abs(trimesh.proximity.signed_distance(o.mesh_world, c))
                assert np.median(d) < 1e-4 and d.max() < 1e-3
                T = np.repeat(z["grasp_transforms"][start:end], 2, axis=0)
                local = np.einsum("nji,nj->ni", T[:, :3, :3], c - T[:, :3, 3])
                assert (np.abs(local[:, 0]) <= g.max_aperture / 2 + 1e-6).all()
                assert (np.abs(local[:, 2] - g.tcp_depth) < 1e-6).all() and (np.abs(local[:, 1]) < 1e-6).all()
            start = end


def test_stats_command(reference, tmp_path):
    r = subprocess.run([sys.executable, "-m", "scenegen.app.cli", "stats", str(reference), "--plot", str(tmp_path / "s.png"), "--json", str(tmp_path / "s.json")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    stats = json.loads((tmp_path / "s.json").read_text())
    ds = Dataset(reference)
    assert stats["scenes"] == 3
    assert stats["objects_per_scene"]["values"] == [float(len(s.scene.placed)) for s in ds]
    assert stats["object_mass_kg"]["count"] == sum(len(s.scene.placed) for s in ds)
    assert 0 <= stats["grasps_kept_after_culling"]["mean"] <= 1
    free = np.concatenate([o.grasps.collision_free for s in ds for o in s.scene.placed if o.grasps is not None])
    assert stats["scene_grasps"] == len(free) > 0
    assert stats["collision_free_fraction"] == pytest.approx(free.mean())
    assert stats["hand_models"] == {"panda/mesh": 3}
    assert f"collision-free {free.mean():.3f} of {len(free)} scene grasps (hand models: panda/mesh 3)" in r.stdout
    from PIL import Image

    assert Image.open(tmp_path / "s.png").size[0] > 500


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path):
    """While one make-dataset run holds the folder, a second one (another process) is refused with a clear
    error and writes nothing; once the first is done, the folder is free again."""
    import fcntl

    from scenegen.app.dataset import LOCK

    out = tmp_path / "d"
    out.mkdir()
    with open(out / LOCK, "a") as held:  # the first run's lock, held by this process
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        r = subprocess.run([sys.executable, "-m", "scenegen.app.cli", "make-dataset", "--out", str(out), "--scenes", "1", "--views", "0"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 2 and "another make-dataset run is writing into this folder" in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and not (out / "manifest.json").exists()
        fcntl.flock(held, fcntl.LOCK_UN)
    spec = DatasetSpec(objects=("demo:box",), objects_per_scene=(1, 1), views=0, grasps_per_object=20, seed=1)
    manifest = generate_dataset(out, spec, 1, executor=LocalExecutor(1))
    assert len(manifest.done) == 1


def test_files_honour_the_umask(tmp_path):
    """Written files get 0o666 & ~umask like any other program's, not the temporary file's 0600; a file that
    is replaced keeps its permissions."""
    from labels import atomic_output

    old = os.umask(0o022)
    try:
        with atomic_output(tmp_path / "a.txt") as tmp:
            tmp.write_text("x")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644
        os.chmod(tmp_path / "a.txt", 0o640)
        with atomic_output(tmp_path / "a.txt") as tmp:
            tmp.write_text("y")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o640 and (tmp_path / "a.txt").read_text() == "y"
        os.umask(0o077)
        with atomic_output(tmp_path / "b.txt") as tmp:
            tmp.write_text("x")
        assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def test_keep_largest_reaches_the_objects_phase(tmp_path):
    """make-dataset loads objects with the same options record as make-scene: a two-body mesh with
    keep_largest gets its grasps sampled once in the objects phase, and the scenes use those grasps."""
    from labels import read_grasp_file

    a = trimesh.creation.box(extents=[0.05, 0.04, 0.03])
    b = trimesh.creation.box(extents=[0.01, 0.01, 0.01])
    b.apply_translation([0.2, 0, 0])
    mesh = tmp_path / "two_bodies.stl"
    trimesh.util.concatenate([a, b]).export(mesh)
    spec = DatasetSpec(objects=(str(mesh),), supports=("demo:table",), objects_per_scene=(1, 1), views=0,
                       grasps_per_object=50, object_options=ObjectOptions(keep_largest=True))
    ex = LocalExecutor(1)
    try:
        generate_dataset(tmp_path / "ds", spec, 2, executor=ex)
    finally:
        ex.close()
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    entry = manifest["objects"][str(mesh)]
    assert entry["file"] and not manifest["failed"]
    grasps = read_grasp_file(tmp_path / "ds" / entry["file"]).grasps.transforms
    for s in Dataset(tmp_path / "ds"):
        (o,) = s.scene.placed
        np.testing.assert_allclose(o.grasps.transforms, o.T_world_object @ grasps, atol=1e-12)


def test_seed_plan_names_every_stream_and_old_datasets_are_not_resumed(tmp_path):
    """Each kind of draw has its own child stream of the scene seed (the support choice no longer shares
    the placement stream); make-scene's streams keep their indices; a version-1 dataset is not resumed."""
    from scenegen.app.seeds import STREAMS, scene_stream, scene_streams

    assert len(set(STREAMS.values())) == len(STREAMS)
    s = 12345
    draws = {name: g.random(4).tolist() for name, g in scene_streams(s).items()}
    assert len({tuple(v) for v in draws.values()}) == len(STREAMS)  # no two streams alike
    # the objects, placement and camera streams are the children make-scene always used
    for name, (k, n) in {"objects": (0, 2), "placement": (1, 2), "cameras": (3, 4)}.items():
        assert draws[name] == np.random.default_rng(np.random.SeedSequence(s).spawn(n)[k]).random(4).tolist()
        assert scene_stream(s, name).random(4).tolist() == draws[name]
    with pytest.raises(KeyError, match="no random stream 'colour'"):
        scene_stream(s, "colour")
    out = tmp_path / "old"
    out.mkdir()
    spec = DatasetSpec(objects=("demo:box",), objects_per_scene=(1, 1), views=0, grasps_per_object=20, seed=1)
    (out / "manifest.json").write_text(json.dumps({"format_version": 1, "spec": spec.to_json(), "done": {}, "failed": {}}))
    ex = LocalExecutor(1)
    try:
        with pytest.raises(ScenegenError, match="format version 1 .*use another --out"):
            generate_dataset(out, spec, 1, executor=ex)
    finally:
        ex.close()
    assert Dataset(out).manifest.format_version == 1  # still readable


def _children(pid: int) -> list[int]:
    """The pids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_workers_end_when_the_main_process_is_killed(tmp_path):
    out = tmp_path / "orphans"
    args = [sys.executable, "-m", "scenegen.app.cli", "make-dataset", "--out", str(out), "--scenes", "50", "--views", "0",
            "--grasps", "300", "--objects", "demo:mug", "demo:box", "--num-objects", "2", "3", "--workers", "2"]
    _kill_and_expect_no_orphans(args)


def _kill_and_expect_no_orphans(args: list[str]) -> None:
    """Start ``args``, wait for its 2 pool workers (a condition, not a fixed delay), SIGKILL the main process
    (no handler, no clean-up) and expect both workers gone within 30 s."""
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        workers: list[int] = []
        while time.time() - t0 < 120 and len(workers) < 2:
            workers = [c for c in _children(proc.pid) if "spawn_main" in open(f"/proc/{c}/cmdline").read().replace("\0", " ")]
            time.sleep(0.1)
        assert len(workers) == 2, f"{args[3]} never started its 2 workers"
        proc.kill()
        proc.wait()
        t0 = time.time()
        while time.time() - t0 < 30 and any(_alive(w) for w in workers):
            time.sleep(0.1)
        assert not any(_alive(w) for w in workers), f"{args[3]}'s workers outlived their run"
    finally:
        if proc.poll() is None:
            proc.kill()


def test_simulator_workers_end_when_label_grasps_is_killed(tmp_path):
    """The shake simulator's CPU worker pool has the same watchdog: SIGKILL of label-grasps ends its workers."""
    g = tmp_path / "box.h5"
    r = subprocess.run([sys.executable, "-m", "scenegen.app.cli", "sample-grasps", "demo:box", "--grasps", "600", "--out", str(g)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # 600 grasps, one run each: two batches of 512, two workers
    _kill_and_expect_no_orphans([sys.executable, "-m", "scenegen.app.cli", "label-grasps", str(g), "--workers", "2", "--chunk", "600",
                                 "--trials", "1"])


def test_a_refused_contact_graspnet_export_leaves_nothing(reference, tmp_path):
    r = subprocess.run([sys.executable, "-m", "scenegen.app.cli", "export", str(reference), "--format", "contact-graspnet",
                        "--out", str(tmp_path / "cgn")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "demo:cgn_table" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "cgn").exists()  # no meshes/, no .tmp/
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("a user's file")
    r = subprocess.run([sys.executable, "-m", "scenegen.app.cli", "export", str(reference), "--format", "contact-graspnet",
                        "--out", str(tmp_path / "mine")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and (tmp_path / "mine" / "keep.txt").exists() and not (tmp_path / "mine" / ".tmp").exists()


def _bug(item):
    raise TypeError(f"a bug on {item}")


def _bad_data(item):
    from scenegen.errors import MeshError

    raise MeshError(f"item {item}: a broken mesh")


def test_a_bug_in_a_worker_is_raised_not_recorded_as_a_failed_item():
    ex = LocalExecutor(1)
    try:
        out = list(ex.map_unordered(_bad_data, [1, 2]))
        assert sorted(e for _, _, e in out) == ["MeshError: item 1: a broken mesh", "MeshError: item 2: a broken mesh"]
        with pytest.raises(TypeError, match="a bug on"):
            list(ex.map_unordered(_bug, [1]))
    finally:
        ex.close()


def test_a_spec_holds_option_records_and_reads_older_manifests():
    """DatasetSpec's placement and object options are the records themselves; its JSON holds every field, and
    a manifest written with only some fields (earlier releases) reads back as the same spec."""
    from scenegen import PlacementOptions

    spec = DatasetSpec(objects=("demo:mug",), placement=PlacementOptions(gaussian_std=0.05), object_options=ObjectOptions(size=0.1))
    j = spec.to_json()
    assert j["placement"]["gaussian_std"] == 0.05 and j["placement"]["orientation"] == "stable" and j["object_options"]["size"] == 0.1
    assert DatasetSpec.from_json(j) == spec
    older = {**j, "placement": {"gaussian_std": 0.05}, "object_options": {"size": 0.1}}
    assert DatasetSpec.from_json(older) == spec
    with pytest.raises(ScenegenError, match="PlacementOptions"):
        DatasetSpec(objects=("demo:mug",), placement="gaussian")
    with pytest.warns(DeprecationWarning, match="ObjectOptions"):
        assert DatasetSpec(objects=("demo:mug",), object_options={"size": 0.1}).object_options == ObjectOptions(size=0.1)


def test_the_objects_phase_builds_what_placement_reads_once(tmp_path, monkeypatch):
    """Each object's stable poses and interior cells are built in the objects phase, into the disk cache, so the
    scene workers read them instead of each building them; a placement option that draws no stable pose
    builds none."""
    from scenegen import PlacementOptions
    from scenegen import interior
    from scenegen.app.dataset import _object_task

    monkeypatch.setattr(interior, "_MADE", {})  # nothing this process built before
    for source, orientation, poses in (("demo:bowl", "stable", 1), ("demo:bottle", "upright", 0)):
        cache = tmp_path / orientation
        monkeypatch.setenv("SCENEGEN_CACHE_DIR", str(cache))
        spec = DatasetSpec(objects=(source,), grasps_per_object=20, placement=PlacementOptions(orientation=orientation))
        (tmp_path / "out" / "objects").mkdir(parents=True, exist_ok=True)
        _object_task((str(tmp_path / "out"), spec.to_json(), source))
        assert len(list((cache / "stable_poses").glob("*.npz"))) == poses
        assert len(list((cache / "interior_cells").glob("*.npz"))) == 1
