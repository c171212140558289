"""Meshes from the wild, built procedurally: each with its expected outcome through every command, in bounded time.

Each case is a file a user might bring (an open-topped export, a textured OBJ with seams, an inside-out box, a model
in millimetres, a flat sheet, a thin curved shell, a 327,680-face sphere, two bodies in one file) and the options
it needs. A case that loads goes through sample-grasps, label-grasps and make-scene, and three of them also
through make-scene's rendered view, render, view --export and make-dataset; a case that cannot gives exit 2 with its reason from both sample-grasps and make-scene.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

TIME_BOUND = 120  # seconds, per command


def run(*args):
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "scenegen.app.cli", *args], capture_output=True, text=True, timeout=2 * TIME_BOUND)
    return r, time.perf_counter() - t0


def _open_cylinder() -> trimesh.Trimesh:
    cyl = trimesh.creation.cylinder(radius=0.035, height=0.1, sections=48)
    return trimesh.Trimesh(cyl.vertices, cyl.faces[cyl.face_normals[:, 2] < 0.5], process=True)


def _seams(path: Path) -> None:
    box = trimesh.creation.box(extents=[0.05, 0.04, 0.07])
    tri = box.triangles
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in tri.reshape(-1, 3)]
    lines += [f"vt {u:.3f} {v:.3f}" for u, v in np.random.default_rng(0).random((len(tri) * 3, 2))]
    lines += [" ".join(["f"] + [f"{3 * i + k + 1}/{3 * i + k + 1}" for k in range(3)]) for i in range(len(tri))]
    path.write_text("\n".join(lines) + "\n")


def _inside_out() -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=[0.05, 0.04, 0.06])
    box.invert()
    return box


def _curved_shell() -> trimesh.Trimesh:
    """A closed spherical cap 3 mm thick (a bowl without a foot): its centre of mass lies in the air under the
    shell, inside its convex hull but outside the body."""
    import manifold3d as m3

    outer = m3.Manifold.sphere(0.06, 96)
    inner = m3.Manifold.sphere(0.057, 96)
    cap = (outer - inner).trim_by_plane([0.0, 0.0, -1.0], -0.02)  # keep z <= -0.02: the lower cap
    mesh = cap.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


def _two_bodies() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=[0.05, 0.04, 0.06])
    b = trimesh.creation.box(extents=[0.01, 0.01, 0.01])
    b.apply_translation([0.2, 0, 0])
    return trimesh.util.concatenate([a, b])


#: name -> (how to make it, options, None if it loads or the error it must give)
CASES = {
    "open_cylinder.stl": (_open_cylinder, [], "not watertight (use --repair)"),
    "open_cylinder_repaired.stl": (_open_cylinder, ["--repair"], None),
    "seams.obj": (_seams, [], None),
    "inside_out.stl": (_inside_out, [], None),
    "box_mm.stl": (lambda: trimesh.creation.box(extents=[80.0, 60.0, 40.0]), [], "its longest side is 80"),
    "box_mm_sized.stl": (lambda: trimesh.creation.box(extents=[80.0, 60.0, 40.0]), ["--object-size", "0.08"], None),
    "plane.stl": (lambda: trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]]),
                  ["--repair"], "a surface rather than an object"),
    "curved_shell.stl": (_curved_shell, [], None),
    "sphere_327k.stl": (lambda: trimesh.creation.icosphere(subdivisions=7, radius=0.04), [], None),
    "two_bodies.stl": (_two_bodies, [], "2 connected components"),
    "two_bodies_largest.stl": (_two_bodies, ["--keep-largest"], None),
}


#: The cases that also go through render, view --export and make-dataset (the others: sample-grasps,
#: label-grasps and make-scene, the commands that build the object).
EVERY_COMMAND = ("open_cylinder_repaired.stl", "seams.obj", "sphere_327k.stl")


def _write(tmp_path: Path, name: str) -> Path:
    make, _, _ = CASES[name]
    (tmp_path / "meshes").mkdir(exist_ok=True)
    path = tmp_path / "meshes" / name
    if make is _seams:
        _seams(path)
    else:
        make().export(path)
    return path


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_command_on_a_mesh_from_the_wild(tmp_path, name):
    _, options, error = CASES[name]
    mesh = _write(tmp_path, name)
    grasps = tmp_path / "grasps" / (mesh.stem + ".h5")
    scene = tmp_path / "scene.h5"
    r, t = run("sample-grasps", str(mesh), *options, "--grasps", "20", "--out", str(grasps))
    assert t < TIME_BOUND
    if error is not None:
        assert r.returncode == 2 and error in r.stderr and "Traceback" not in r.stderr, r.stderr
        r, t = run("make-scene", "--objects", str(mesh), *options, "--grasps", "20", "--out", str(scene))
        assert r.returncode == 2 and error in r.stderr and "Traceback" not in r.stderr and t < TIME_BOUND, r.stderr
        assert not grasps.exists() and not scene.exists()
        return
    assert r.returncode == 0, r.stderr
    commands = [
        ["label-grasps", str(grasps), "--trials", "1", "--workers", "1"],  # rebuilds the object from the file
        ["make-scene", "--objects", str(mesh), *options, "--grasps", "20", "--out", str(scene)],
    ]
    every = name in EVERY_COMMAND
    if every:
        commands[1][-2:-2] = ["--views", "1"]
        commands += [
            ["render", str(scene), "--views", "1", "--out", str(tmp_path / "views")],
            ["view", str(grasps), "--export", str(tmp_path / "page.html")],
            ["make-dataset", "--out", str(tmp_path / "ds"), "--scenes", "1", "--views", "0", "--grasps", "20",
             "--objects", str(mesh), *options, "--workers", "1"],
        ]
    for args in commands:
        r, t = run(*args)
        assert r.returncode == 0 and "Traceback" not in r.stderr, (args, r.stderr)
        assert t < TIME_BOUND, (args, t)
    if every:
        assert (tmp_path / "page.html").stat().st_size > 0 and any((tmp_path / "views").iterdir())
        assert '"failed": {}' in (tmp_path / "ds" / "manifest.json").read_text()
