import json
import os
import subprocess
import sys

import h5py
import numpy as np
import trimesh


def run(*args, cwd=None, env=None):
    return subprocess.run([sys.executable, "-m", "scenegen.app.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=300, env=env)


def test_make_scene_defaults_and_determinism(tmp_path):
    r = run("make-scene", "--grasps", "200", "--out", str(tmp_path / "a.h5"), "--export", str(tmp_path / "a.glb"))
    assert r.returncode == 0, r.stderr
    assert "5 objects placed" in r.stdout
    # culled in this process instead of the culling worker: the same file
    r2 = run("make-scene", "--grasps", "200", "--out", str(tmp_path / "b.h5"), env={**os.environ, "SCENEGEN_CULL_WORKER": "0"})
    assert r2.returncode == 0, r2.stderr
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()
    with h5py.File(tmp_path / "a.h5") as f:
        assert len(f["objects"]) == 6
        assert f["objects/mug_0/grasps/transforms"].shape == (200, 4, 4)
    assert len(trimesh.load(tmp_path / "a.glb").geometry) == 6


CULLED_BY_WORKER = """
import sys
import labels.cull_worker as w
import scenegen.app.cli as cli

answers = []
status = w.CullWorker.status


def recorded(self, *args, **kwargs):
    out = status(self, *args, **kwargs)
    answers.append(out is not None)  # True: the worker answered, the kernel did not run here
    return out


w.CullWorker.status = recorded
assert cli.main(["make-scene", "--grasps", "50", "--out", sys.argv[1]]) == 0
assert answers == [True], answers
assert "warp" not in sys.modules, "make-scene imported Warp itself"
"""


def test_make_scene_culls_in_its_worker(tmp_path):
    """make-scene hands its culling to the worker it forks, and the worker answers (a fall-back to culling
    in-process would write the same file, so this is checked on its own); with the objects' grasps in the cache,
    the command itself never imports Warp."""
    r = run("make-scene", "--grasps", "50", "--out", str(tmp_path / "warm.h5"))  # samples the grasps, or finds them cached
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-c", CULLED_BY_WORKER, str(tmp_path / "a.h5")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


def test_make_scene_acronym_objects(tmp_path, mug_h5, table_obj):
    r = run(
        "make-scene", "--support", str(table_obj), "--support-scale", "0.025", "--objects", str(mug_h5),
        "--num-objects", "3", "--seed", "2", "--out", str(tmp_path / "m.h5"),
    )
    assert r.returncode == 0, r.stderr
    assert "3 objects placed" in r.stdout and "6000 in the scene" in r.stdout


def test_make_scene_records_the_hand_model_and_boxes_stay_conservative(tmp_path, mug_h5, table_obj):
    """Scene files name the hand model that culled them; with --hand boxes, no grasp is free that the mesh
    model calls colliding, and some grasps the hand can make are lost."""
    from scenegen import load_scene

    free = {}
    for hand in ("mesh", "boxes"):
        out = tmp_path / f"{hand}.h5"
        r = run(
            "make-scene", "--support", str(table_obj), "--support-scale", "0.025", "--objects", str(mug_h5),
            "--num-objects", "4", "--seed", "3", "--hand", hand, "--out", str(out),
        )
        assert r.returncode == 0, r.stderr
        with h5py.File(out) as f:
            assert f.attrs["hand_model"] == f"panda/{hand}"
        scene = load_scene(out)
        assert scene.hand_model == f"panda/{hand}"
        free[hand] = np.concatenate([o.grasps.collision_free for o in scene.placed])
    assert len(free["mesh"]) == len(free["boxes"]) == 8000
    assert not (free["boxes"] & ~free["mesh"]).any()
    assert (free["mesh"] & ~free["boxes"]).sum() > 0.05 * free["mesh"].sum()
    r = run("make-scene", "--hand", "capsules", "--out", str(tmp_path / "x.h5"))
    assert r.returncode == 2 and "invalid choice: 'capsules'" in r.stderr


def _bad(args, tmp_path, expect):
    out = tmp_path / "never.h5"
    r = run(*args, "--out", str(out))
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    errors = [l for l in r.stderr.strip().splitlines() if l.startswith("scenegen: error")]
    assert len(errors) == 1 and expect in errors[0], r.stderr
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".never")]  # no temp left behind


def test_bad_inputs(tmp_path):
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    open_box = tmp_path / "open.stl"
    box = trimesh.creation.box()
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(open_box)
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    ball = tmp_path / "ball.stl"
    trimesh.creation.icosphere(radius=0.3).export(ball)
    _bad(["make-scene", "--objects", str(tmp_path / "missing.obj")], tmp_path, "missing.obj: no such file")
    _bad(["make-scene", "--objects", str(nan)], tmp_path, "nan.obj: the mesh has NaN")
    _bad(["make-scene", "--objects", str(open_box)], tmp_path, "open.stl: the mesh is not watertight")
    _bad(["make-scene", "--objects", str(empty)], tmp_path, "empty.obj")
    _bad(["make-scene", "--support", str(ball)], tmp_path, "ball.stl: no horizontal surface")
    _bad(["make-scene", "--objects", "demo:box", "--gaussian-std", "100"], tmp_path, "none of 1 objects could be placed")


def test_bad_option_values(tmp_path):
    for args in (["--object-size", "-1"], ["--gaussian-std", "0"], ["--num-objects", "x"], ["--placement", "grid"]):
        r = run("make-scene", *args, "--out", str(tmp_path / "x.h5"))
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert not (tmp_path / "x.h5").exists()
    # a size or a scale whose object could not stand on a table (a 1000 km mug; a 1 micrometre one)
    for args, words in ((["--object-size", "1e6"], "size 1e+06 m makes its longest side"), (["--object-scale", "1e-5"], "outside 1 mm - 10 m")):
        r = run("make-scene", *args, "--out", str(tmp_path / "x.h5"))
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not (tmp_path / "x.h5").exists()


def test_sample_grasps_command(tmp_path):
    out = tmp_path / "grasps" / "box.h5"
    r = run("sample-grasps", "demo:box", "--grasps", "100", "--out", str(out))
    assert r.returncode == 0, r.stderr
    from labels import read_grasp_file

    gf = read_grasp_file(out)
    assert len(gf.grasps) == 100 and gf.grasps.success_of() is None
    assert gf.object.file == "demo:box" and gf.object.density == 150.0


def test_sample_and_label_grasps(tmp_path):
    out = tmp_path / "grasps" / "cube.h5"
    r = run("sample-grasps", "demo:cylinder", "--grasps", "12", "--out", str(out), "--label")
    assert r.returncode == 0, r.stderr
    from labels import read_grasp_file

    gf = read_grasp_file(out)
    warp = gf.grasps.qualities["warp"]
    assert "flex" not in gf.grasps.qualities
    assert set(np.unique(warp["object_in_gripper"])) <= {0, 1}
    assert warp["object_in_gripper"].sum() >= 1  # some grasps of the cylinder hold: a labeller of all zeros fails
    assert np.isfinite(warp["object_motion_during_closing_linear"]).all()
    r = run("label-grasps", str(out))
    assert r.returncode == 0 and "already labelled" in r.stdout


def test_label_grasps_bad_file(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"nope")
    r = run("label-grasps", str(bad))
    assert r.returncode == 2 and "bad.h5: not a readable HDF5" in r.stderr and "Traceback" not in r.stderr


def test_label_grasps_reports_agreement_with_flex(tmp_path, mug_h5):
    """On real ACRONYM grasps that carry FleX labels, label-grasps says how ours agree with them."""
    import dataclasses

    from labels import read_grasp_file, write_grasp_file
    from sim import agreement

    gf = read_grasp_file(mug_h5)
    small = dataclasses.replace(gf, grasps=gf.grasps.subset(np.arange(0, 2000, 100)))  # 20 grasps
    path = tmp_path / "grasps" / "mug20.h5"
    write_grasp_file(path, small)
    r = run("label-grasps", str(path), "--mesh-root", str(mug_h5.parents[1]), "--workers", "1", "--trials", "3")
    assert r.returncode == 0, r.stderr
    assert "Warp CUDA warning" not in r.stderr  # Warp's native no-driver notice goes to the log, not the terminal
    q = read_grasp_file(path).grasps.qualities
    a = agreement(q["warp"]["object_in_gripper"], q["flex"]["object_in_gripper"])
    assert a.n == 20
    # real labels, not a constant: both classes, and most of FleX's successes found
    assert 0 < q["warp"]["object_in_gripper"].sum() < 20 and a.recall >= 0.6 and a.accuracy >= 0.6
    assert f"against 'flex' (success = positive) on {a.summary()}" in r.stdout
    # with --trials 3 each grasp runs 3 times; the stored label is the vote (held in at least 2 of 3)
    w = q["warp"]
    assert "over 3 runs" in r.stdout
    np.testing.assert_array_equal(w["object_in_gripper"], np.round(w["success_fraction"] * 3) >= 2)


def test_label_grasps_keeps_third_party_datasets_and_takes_a_folder(tmp_path, mug_h5):
    """Copies of ACRONYM in the wild add datasets of their own (other shapes, nested groups, attributes):
    the reader leaves them out without refusing the file, and label-grasps over a folder labels every file,
    keeps those datasets byte for byte, reports a bad file and goes on with the rest."""
    import dataclasses

    import h5py

    from labels import read_grasp_file, write_grasp_file

    gf = read_grasp_file(mug_h5)
    folder = tmp_path / "grasps"
    extra = np.arange(24, dtype=np.float32).reshape(8, 3)
    for name, start in (("a.h5", 0), ("b.h5", 1000)):
        sub = dataclasses.replace(gf, grasps=gf.grasps.subset(np.arange(start, start + 8)))
        path = write_grasp_file(folder / name, sub)
        with h5py.File(path, "a") as f:
            f["grasps/qualities/flex/contact_points"] = extra  # (N, 3): not one number per grasp
            f["grasps/qualities/flex/nested/depth"] = np.ones(5)  # a group inside a source
            f["grasps/qualities/other"] = np.zeros(2)  # a dataset where sources are groups
            f["annotations/text"] = "third party"
            f.attrs["origin"] = "somewhere"
    (folder / "c.h5").write_bytes(b"not hdf5")
    read = read_grasp_file(folder / "a.h5")  # not refused
    assert set(read.grasps.qualities["flex"]) == set(gf.grasps.qualities["flex"])
    r = run("label-grasps", str(folder), "--mesh-root", str(mug_h5.parents[1]), "--workers", "1", "--trials", "1")
    assert r.returncode == 2 and "c.h5: not a readable HDF5" in r.stderr and "Traceback" not in r.stderr
    for name in ("a.h5", "b.h5"):
        assert f"labelled 8 grasps of {folder / name}" in r.stdout and "against 'flex'" in r.stdout
        with h5py.File(folder / name) as f:
            np.testing.assert_array_equal(f["grasps/qualities/flex/contact_points"][()], extra)
            assert f["grasps/qualities/flex/nested/depth"].shape == (5,)
            assert f["annotations/text"][()] == b"third party" and f.attrs["origin"] == "somewhere"
            labels = f["grasps/qualities/warp/object_in_gripper"][()]
        assert set(np.unique(labels)) <= {0, 1}
    r = run("label-grasps", str(folder / "a.h5"), str(folder / "b.h5"), "--mesh-root", str(mug_h5.parents[1]))
    assert r.returncode == 0 and r.stdout.count("already labelled") == 2


def test_label_grasps_rebuilds_an_object_made_with_keep_largest(tmp_path, two_body_mesh):
    """A grasp file made with --keep-largest records it, so label-grasps rebuilds the same object instead of
    refusing the mesh; a file that records nothing takes the flag."""
    from labels import read_grasp_file

    mesh = two_body_mesh
    out = tmp_path / "grasps" / "two.h5"
    assert run("sample-grasps", str(mesh), "--grasps", "6", "--out", str(out)).returncode == 2  # two bodies
    r = run("sample-grasps", str(mesh), "--keep-largest", "--grasps", "6", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert read_grasp_file(out).object.keep_largest
    r = run("label-grasps", str(out), "--trials", "1", "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert (read_grasp_file(out).grasps.qualities["warp"]["object_in_gripper"] >= 0).all()

    # a third party's file records nothing: refused, naming the flag, which label-grasps and calibrate take
    with h5py.File(out, "a") as f:
        del f["object"].attrs["scenegen_keep_largest"]
        f.create_dataset("grasps/qualities/flex/object_in_gripper", data=np.array([1, 0, 1, 0, 1, 0]))
    r = run("label-grasps", str(out), "--relabel", "--workers", "1")
    assert r.returncode != 0 and "2 connected components" in r.stderr and "--keep-largest" in r.stderr, r.stderr
    r = run("label-grasps", str(out), "--relabel", "--workers", "1", "--keep-largest")
    assert r.returncode == 0, r.stderr
    model = tmp_path / "model.json"
    r = run("calibrate", str(out), "--out", str(model))
    assert r.returncode != 0 and "--keep-largest" in r.stderr and not model.exists(), r.stderr
    r = run("calibrate", str(out), "--out", str(model), "--keep-largest")
    assert r.returncode == 0 and model.exists(), r.stderr


def test_a_table_with_separate_legs_takes_keep_largest(tmp_path):
    """A support mesh of several bodies (a top and four legs) is refused, naming --keep-largest, which then
    keeps its top (the largest body) for the support as for the objects."""
    top = trimesh.creation.box(extents=[1.0, 0.8, 0.04])
    top.apply_translation([0, 0, 0.75])
    legs = [trimesh.creation.box(extents=[0.05, 0.05, 0.73]) for _ in range(4)]
    for leg, (x, y) in zip(legs, [(0.4, 0.3), (-0.4, 0.3), (0.4, -0.3), (-0.4, -0.3)]):
        leg.apply_translation([x, y, 0.365])
    table = tmp_path / "table.obj"
    trimesh.util.concatenate([top, *legs]).export(table)
    out = tmp_path / "scene.h5"
    r = run("make-scene", "--support", str(table), "--no-grasps", "--num-objects", "2", "--out", str(out))
    assert r.returncode != 0 and "5 connected components" in r.stderr and "--keep-largest" in r.stderr, r.stderr
    r = run("make-scene", "--support", str(table), "--no-grasps", "--num-objects", "2", "--keep-largest", "--out", str(out))
    assert r.returncode == 0 and "2 objects placed" in r.stdout, r.stderr
    with h5py.File(out) as f:  # the objects stand on the top (z = 0.77 m)
        lowest = []
        for g in f["objects"].values():
            if not g.attrs["is_support"]:
                T = g["T_world_object"][()]
                lowest.append(float((g["vertices"][()] @ T[:3, :3].T + T[:3, 3])[:, 2].min()))
    assert len(lowest) == 2 and all(abs(z - 0.77) < 2e-3 for z in lowest), lowest


def test_counts_and_seeds_are_bounded(tmp_path):
    """Counts that would run for ever and seeds the files cannot hold are refused up front, with the range."""
    out = str(tmp_path / "x.h5")
    for args, message in (
        (["--num-objects", "1000000000"], "--num-objects: expected a whole number from 0 to 1000"),
        (["--views", "10000"], "--views: expected a whole number from 0 to 1000"),
        (["--seed", "1" * 30], "--seed: expected a whole number from 0 to 9223372036854775807"),
        (["--seed", "-1"], "--seed: expected a whole number from 0 to"),
    ):
        r = run("make-scene", *args, "--out", out)
        assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not (tmp_path / "x.h5").exists()
    r = run("make-scene", "--seed", str(2**63 - 1), "--grasps", "50", "--out", out)  # the largest seed works
    assert r.returncode == 0, r.stderr
    with h5py.File(out) as f:
        assert int(f.attrs["seed"]) == 2**63 - 1
    assert "at most 1000" in run("make-scene", "--help").stdout


def test_errors_one_line_or_traceback_with_v_anywhere_and_bugs_are_not_swallowed(tmp_path):
    """Bad input: one line, exit 2; -v before or after the subcommand adds the traceback. A bug (an
    error that is not the packages' own) is not turned into a one-line message."""
    for args in (["make-scene", "--support", "nothing.obj"], ["-v", "make-scene", "--support", "nothing.obj"],
                 ["make-scene", "-v", "--support", "nothing.obj"]):
        r = run(*args, "--out", str(tmp_path / "x.h5"))
        assert r.returncode == 2
        assert r.stderr.strip().splitlines()[-1] == "scenegen: error: nothing.obj: no such file"
        assert ("Traceback" in r.stderr) == ("-v" in args)
    code = (
        "import sys, scenegen.app.cli as c\n"
        "def bug(args):\n    raise KeyError('a bug')\n"
        "c._make_scene = bug\n"
        "sys.exit(c.main(['make-scene']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "KeyError: 'a bug'" in r.stderr and "Traceback" in r.stderr


def test_one_vocabulary_and_old_names_still_work(tmp_path):
    """--grasps is the grasp count in every command (sample-grasps' old --num still works); make-scene
    --label labels sampled grasps; make-dataset takes --support and --num-objects like make-scene."""
    from labels import read_grasp_file
    from scenegen import Dataset, load_scene

    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    assert run("sample-grasps", "demo:box", "--grasps", "7", "--out", str(a)).returncode == 0
    assert run("sample-grasps", "demo:box", "--num", "7", "--out", str(b)).returncode == 0
    assert a.read_bytes() == b.read_bytes() and len(read_grasp_file(a).grasps) == 7
    r = run("make-scene", "--objects", "demo:cylinder", "--grasps", "10", "--label", "--out", str(tmp_path / "s.h5"))
    assert r.returncode == 0, r.stderr
    (o,) = load_scene(tmp_path / "s.h5").placed
    assert o.grasps.source == "warp" and (o.grasps.label >= 0).all() and o.grasps.label.sum() > 0
    ds = tmp_path / "ds"
    r = run("make-dataset", "--out", str(ds), "--scenes", "1", "--views", "0", "--workers", "1", "--grasps", "20",
            "--objects", "demo:box", "--support", "demo:table", "--num-objects", "2")
    assert r.returncode == 0, r.stderr
    assert len(Dataset(ds)[0].scene.placed) == 2
    r = run("stats", str(ds))
    assert r.returncode == 0 and "no labelled grasps (make the dataset with --label)" in r.stdout
    r = run("make-dataset", "--out", str(tmp_path / "ds2"), "--scenes", "1", "--num-objects", "3", "2")
    assert r.returncode == 2 and "--num-objects takes N or MIN MAX with MIN <= MAX, got 3 2" in r.stderr


def test_view_refuses_a_taken_port_and_export_prints_no_banner(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = run("view", str(tmp_path / "none.h5"), "--port", str(port))
        assert r.returncode == 2 and "no such file" in r.stderr
        scene = tmp_path / "s.h5"
        assert run("make-scene", "--no-grasps", "--objects", "demo:box", "--out", str(scene)).returncode == 0
        r = run("view", str(scene), "--port", str(port))
        assert r.returncode == 2 and f"cannot serve on 127.0.0.1:{port}" in r.stderr and "--port" in r.stderr
    r = run("view", str(scene), "--export", str(tmp_path / "v.html"))
    assert r.returncode == 0 and r.stdout.strip() == f"wrote {tmp_path / 'v.html'}" and "viser" not in r.stdout + r.stderr


def test_export_says_when_nothing_is_labelled(tmp_path):
    ds = tmp_path / "ds"
    r = run("make-dataset", "--out", str(ds), "--scenes", "1", "--views", "0", "--workers", "1", "--grasps", "20",
            "--objects", "demo:box", "--support", "demo:cgn_table", "--num-objects", "1")
    assert r.returncode == 0, r.stderr
    r = run("export", str(ds), "--format", "contact-graspnet", "--out", str(tmp_path / "cgn"))
    assert r.returncode == 0, r.stderr
    assert "wrote 1 scenes with 0 successful collision-free grasps" in r.stdout
    assert "no grasp of" in r.stderr and "is a labelled success" in r.stderr and "--label" in r.stderr


def test_an_output_that_is_an_input_is_refused(tmp_path):
    box = tmp_path / "box.obj"
    trimesh.creation.box(extents=[0.05, 0.05, 0.05]).export(box)
    before = box.read_bytes()
    r = run("sample-grasps", str(box), "--out", str(box))
    assert r.returncode == 2 and "is one of the inputs" in r.stderr and "Traceback" not in r.stderr
    assert box.read_bytes() == before  # the input mesh is untouched
    r = run("make-scene", "--objects", str(box), "--export", str(box), "--out", str(tmp_path / "s.h5"))
    assert r.returncode == 2 and "--export" in r.stderr and box.read_bytes() == before
    assert not (tmp_path / "s.h5").exists()


def test_a_bad_device_is_refused_before_any_work(tmp_path):
    out = tmp_path / "g.h5"
    r = run("sample-grasps", "demo:box", "--grasps", "10", "--out", str(out), "--label", "--device", "tpu")
    assert r.returncode == 2 and "--device tpu" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()  # nothing sampled, nothing written
    assert run("sample-grasps", "demo:box", "--grasps", "10", "--out", str(out)).returncode == 0
    r = run("label-grasps", str(out), "--device", "cuda:7")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--device cuda:7" in r.stderr
    assert "grasp files failed" not in r.stderr


def test_folders_links_and_missing_files_are_told_apart(tmp_path):
    (tmp_path / "x.obj").mkdir()  # a folder named like a mesh
    (tmp_path / "empty").mkdir()
    (tmp_path / "loop1").symlink_to(tmp_path / "loop2")
    (tmp_path / "loop2").symlink_to(tmp_path / "loop1")
    cases = [
        (["sample-grasps", str(tmp_path / "x.obj"), "--out", str(tmp_path / "o.h5")], "is a folder, not a file"),
        (["sample-grasps", str(tmp_path / "loop1"), "--out", str(tmp_path / "o.h5")], "symbolic link that leads nowhere"),
        (["sample-grasps", str(tmp_path / "nothing.obj"), "--out", str(tmp_path / "o.h5")], "no such file"),
        (["label-grasps", str(tmp_path / "empty")], "no .h5 files in this folder"),
        (["view", str(tmp_path / "empty"), "--export", str(tmp_path / "p.html")], "a folder that is neither a dataset"),
    ]
    for args, words in cases:
        r = run(*args)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert r.stderr.count("\n") == 1, r.stderr  # one line
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "p.html").exists()


def test_a_zero_scale_grasp_file_and_a_binary_manifest_are_one_line_errors(tmp_path, mug_h5):
    import shutil

    bad = tmp_path / "grasps" / "Mug_zero_0.h5"
    bad.parent.mkdir()
    shutil.copy(mug_h5, bad)
    with h5py.File(bad, "r+") as f:
        del f["object/scale"]
        f["object/scale"] = 0.0
    root = str(mug_h5.parents[1])
    for args in (["make-scene", "--objects", str(bad), "--mesh-root", root, "--out", str(tmp_path / "s.h5")],
                 ["label-grasps", str(bad), "--mesh-root", root]):
        r = run(*args)
        assert r.returncode == 2 and "object/scale is 0.0" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "manifest.json").write_bytes(bytes(range(256)) * 2)
    for args in (["stats", str(ds)], ["export", str(ds), "--format", "contact-graspnet", "--out", str(tmp_path / "cgn")]):
        r = run(*args)
        assert r.returncode == 2 and "not UTF-8 text" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_outputs_that_cannot_be_written_are_refused_before_any_work(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    cases = [
        (["make-scene", "--views", "1", "--views-out", str(afile), "--out", str(tmp_path / "s.h5")], "is a file, not a folder"),
        (["make-scene", "--out", str(tmp_path / "s.h5"), "--export", str(afile / "s.glb")], "is a file, not a folder"),
        (["sample-grasps", "demo:box", "--out", str(tmp_path)], "is a folder, not a file"),
        (["render", str(tmp_path / "s.h5"), "--out", str(afile)], "is a file, not a folder"),
    ]
    import os

    if os.geteuid() != 0:  # root writes into a read-only folder anyway
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        cases.append((["make-scene", "--out", str(tmp_path / "s.h5"), "--export", str(ro / "s.glb")], "is not writable"))
    for args, words in cases:
        r = run(*args)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert not (tmp_path / "s.h5").exists(), args  # nothing left behind


def test_a_dataset_whose_every_scene_fails_is_an_error_and_leaves_nothing(tmp_path):
    garbage = tmp_path / "garbage.obj"
    garbage.write_bytes(bytes(range(256)))
    out = tmp_path / "ds"
    r = run("make-dataset", "--out", str(out), "--scenes", "2", "--views", "0", "--support", str(garbage), "--workers", "1")
    assert r.returncode == 2 and "every one of the 2 scenes failed" in r.stderr and "garbage.obj" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()  # no manifest, no lock


def test_a_dataset_with_some_failed_scenes_exits_1_and_says_where_they_are_listed(tmp_path):
    bad = tmp_path / "open.stl"
    box = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(bad)
    out = tmp_path / "ds"
    r = run("make-dataset", "--out", str(out), "--scenes", "6", "--views", "0", "--grasps", "20", "--workers", "1",
            "--objects", "demo:box", str(bad), "--num-objects", "1", "--seed", "1")
    manifest = json.loads((out / "manifest.json").read_text())
    n = len(manifest["failed"])
    assert 0 < n < 6 and len(manifest["done"]) == 6 - n
    assert r.returncode == 1, r.stderr
    assert f"{n} of 6 scenes failed" in r.stderr and str(out / "manifest.json") in r.stderr and "Traceback" not in r.stderr


def test_a_mesh_of_astronomical_size_is_one_line_without_warnings(tmp_path):
    huge = tmp_path / "huge.obj"
    trimesh.creation.box(extents=[1e30] * 3).export(huge)
    r = run("make-scene", "--objects", str(huge), "--out", str(tmp_path / "s.h5"))
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr  # no RuntimeWarning lines before it
    assert str(huge) in r.stderr and "vertex coordinates reach" in r.stderr and "connected components" not in r.stderr
    assert not (tmp_path / "s.h5").exists()

