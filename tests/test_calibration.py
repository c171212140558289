"""Label calibration: grasp features measured on real meshes, the model file, and calibrated labels that
agree with FleX on objects never fitted on (the FleX calibration set in ../shared/flex)."""

from __future__ import annotations

import json
from dataclasses import asdict
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from labels import panda, read_grasp_file
from labels.features import FEATURE_NAMES, grasp_features
from sim import ShakeConfig

FLEX = Path(__file__).resolve().parents[2] / "shared" / "flex"


def run(*args):
    return subprocess.run([sys.executable, "-m", "scenegen.app.cli", *args], capture_output=True, text=True, timeout=600)


def _col(x, name):
    return x[:, FEATURE_NAMES.index(name)]


def _box_features(width, offset=0.0):
    """A box ``width`` wide along the closing axis, centred between the fingers (moved by ``offset``)."""
    g = panda()
    box = trimesh.creation.box(extents=[width, 0.05, 0.088])
    T = np.eye(4)
    T[:3, 3] = [-offset, 0.0, -g.tcp_depth]  # gripper frame origin so that the box centre is at the TCP
    m = box.copy()
    m.density = 150.0
    return grasp_features(box, T[None], g, mass=m.mass, com=m.center_mass, inertia=m.moment_inertia)


def test_features_measure_gaps_normals_and_width_on_a_box():
    x = _box_features(0.04)
    assert _col(x, "near_gap")[0] == pytest.approx(0.02, abs=1e-5)
    assert _col(x, "far_gap")[0] == pytest.approx(0.02, abs=1e-5)
    assert _col(x, "width")[0] == pytest.approx(0.04, abs=1e-5)
    assert _col(x, "near_normal_x")[0] == pytest.approx(1.0, abs=1e-5)
    assert _col(x, "normal_opposition")[0] == pytest.approx(1.0, abs=1e-5)
    assert _col(x, "near_hit_fraction")[0] == 1.0 and _col(x, "near_patch1")[0] == 1.0  # a flat face fills the pad
    x = _box_features(0.04, offset=0.01)  # moved 1 cm towards one finger
    assert _col(x, "near_gap")[0] == pytest.approx(0.01, abs=1e-5)
    assert _col(x, "gap_asymmetry")[0] == pytest.approx(0.02, abs=1e-5)
    assert _col(x, "com_x")[0] == pytest.approx(0.0, abs=1e-5)  # still midway between the contacts


def test_features_of_a_sphere_see_one_point_contact():
    g = panda()
    s = trimesh.creation.icosphere(subdivisions=5, radius=0.03)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, -g.tcp_depth]
    x = grasp_features(s, T[None], g, mass=1.0, com=np.zeros(3), inertia=np.eye(3) * 1e-4)
    assert _col(x, "near_gap")[0] == pytest.approx(0.01, abs=5e-4)
    assert _col(x, "near_patch1")[0] < 0.2  # a curved surface touches the pad in a small patch
    assert _col(x, "near_patch3")[0] > _col(x, "near_patch1")[0]


def _flex_files():
    if not (FLEX / "grasps").is_dir():
        pytest.skip(f"the FleX calibration set is not at {FLEX} (expected ../shared/flex beside the repository)")
    return sorted((FLEX / "grasps").glob("*.h5"))


def test_calibrated_labels_beat_the_majority_on_objects_never_fitted(tmp_path):
    from scenegen.app.calibrate import apply_calibration, calibrate, category_of, split_half
    from scenegen.sources import load_asset
    from sim.calibration import CalibrationModel

    files = _flex_files()
    fit = [str(f) for f in files if split_half(f) == "fit"]
    check = [f for f in files if split_half(f) == "check"]
    model, ref = calibrate(fit, out=tmp_path / "m.json", mesh_root=str(FLEX), num=250)
    assert len(ref.files) == len(fit) and not ref.skipped
    loaded = CalibrationModel.load(tmp_path / "m.json")
    ok, ref_labels, cats = [], [], []
    for f in check:
        asset = load_asset(f, mesh_root=FLEX)
        gf = read_grasp_file(f)
        idx = np.arange(0, len(gf.grasps), 8)
        q = apply_calibration(loaded, asset, gf.grasps.transforms[idx])
        assert set(np.unique(q["object_in_gripper"])) <= {0, 1}
        assert ((q["success_probability"] >= 0) & (q["success_probability"] <= 1)).all()
        ok.append(q["object_in_gripper"] > 0)
        ref_labels.append(np.asarray(gf.grasps.qualities["flex"]["object_in_gripper"])[idx] > 0)
        cats += [category_of(f)] * len(idx)
    ok, ref_labels, cats = np.concatenate(ok), np.concatenate(ref_labels), np.array(cats)
    acc = (ok == ref_labels).mean()
    majority = max(ref_labels.mean(), 1 - ref_labels.mean())
    assert acc > majority + 0.08, (acc, majority)
    for c in np.unique(cats):  # every category above its own majority baseline
        m = cats == c
        assert (ok[m] == ref_labels[m]).mean() > max(ref_labels[m].mean(), 1 - ref_labels[m].mean()), c


def test_model_file_round_trips_and_refuses_damage(tmp_path):
    from sim.calibration import CalibrationError, CalibrationModel, fit_calibration

    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, len(FEATURE_NAMES)))
    y = x[:, 0] + 0.3 * rng.normal(size=2000) > 0
    m = fit_calibration(x, y, hand="panda/mesh", reference={"source": "test"}, rounds=50)
    m.save(tmp_path / "m.json")
    back = CalibrationModel.load(tmp_path / "m.json")
    assert np.array_equal(back.predict(x[:100]), m.predict(x[:100]))
    assert ((m.predict(x) > 0.5) == y).mean() > 0.85  # it learnt the rule
    d = json.loads((tmp_path / "m.json").read_text())
    assert d["format"] == "scenegen-calibration" and d["format_version"] == 1 and d["features"] == list(FEATURE_NAMES)
    bad = tmp_path / "bad.json"
    for text, words in [
        ("not json", "not JSON"),
        (json.dumps({**d, "format_version": 99}), "format version 99"),
        (json.dumps({**d, "features_version": 0}), "fit it again"),
        (json.dumps({**d, "booster": "garbage"}), "damaged"),
        # fitted on the outcomes of the simulator before its contact normals changed (no contact_normal recorded)
        (json.dumps({**d, "sim_inputs": ["success_fraction"], "sim_config": {"trials": 3, "squeeze": "motor", "grip_force": 1.0}}),
         "contact_normal='hand'.*fit it again"),
        (json.dumps({**d, "sim_inputs": ["success_fraction"],
                     "sim_config": {"contact_normal": "object", "squeeze": "until_grip", "grip_force": None}}), "squeeze='until_grip'"),
        # fitted on the outcomes of the simulator before its friction creep (none recorded)
        (json.dumps({**d, "sim_inputs": ["success_fraction"],
                     "sim_config": {"contact_normal": "object", "squeeze": "motor", "grip_force": 1.0}}), "friction_creep_time=None"),
        # fitted on the outcomes of the protocol before 2026-12-21 (fast closing, brisk shake, 0.3 s of creep)
        (json.dumps({**d, "sim_inputs": ["success_fraction"], "sim_config": {**asdict(ShakeConfig()), "close_speed": 0.2,
                     "friction_creep_time": 0.3, "trials": 3}}), r"close_speed=0\.2 \(now 0\.03\), friction_creep_time=0\.3"),
    ]:
        bad.write_text(text)
        with pytest.raises(CalibrationError, match=words) as e:
            CalibrationModel.load(bad)
        assert "bad.json" in str(e.value)
    with pytest.raises(CalibrationError, match="every reference label"):
        fit_calibration(x, np.ones(len(x)), hand="panda/mesh", reference={})


def test_calibrate_and_label_grasps_commands(tmp_path):
    """The commands end to end without ../shared: a reference made by the simulator itself (source warp)."""
    ref = tmp_path / "grasps" / "Cylinder_ref_1.h5"
    assert run("sample-grasps", "demo:cylinder", "--grasps", "150", "--out", str(ref), "--label").returncode == 0
    model = tmp_path / "cal.json"
    r = run("calibrate", str(ref), "--source", "warp", "--out", str(model))
    assert r.returncode == 0, r.stderr
    assert "fitted" in r.stdout and model.exists()
    target = tmp_path / "grasps" / "box.h5"
    assert run("sample-grasps", "demo:box", "--grasps", "16", "--out", str(target)).returncode == 0
    r = run("label-grasps", str(target), "--calibration", str(model), "--trials", "1")
    assert r.returncode == 0, r.stderr
    q = read_grasp_file(target).grasps.qualities
    assert set(q) >= {"warp", "calibrated"}
    cal = q["calibrated"]
    assert cal["object_in_gripper"].shape == (16,) and cal["success_probability"].dtype == np.float64
    assert np.array_equal(cal["object_in_gripper"], (cal["success_probability"] >= 0.5).astype(np.int64))
    assert "calibrated:" in r.stdout
    # an already labelled file still gets calibrated labels (no --relabel needed)
    plain = tmp_path / "grasps" / "box2.h5"
    assert run("sample-grasps", "demo:box", "--grasps", "16", "--out", str(plain), "--label").returncode == 0
    r = run("label-grasps", str(plain), "--calibration", str(model))
    assert r.returncode == 0 and "already labelled" in r.stdout, r.stderr
    assert "calibrated" in read_grasp_file(plain).grasps.qualities
    # bad model files: one line, exit 2, the file named
    junk = tmp_path / "junk.json"
    junk.write_text("{}")
    r = run("label-grasps", str(target), "--calibration", str(junk))
    assert r.returncode == 2 and "junk.json" in r.stderr and "Traceback" not in r.stderr
    r = run("calibrate", str(target), "--source", "flex", "--out", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "no reference labels" in r.stderr and not (tmp_path / "x.json").exists()
