"""Shared fixtures: the real ACRONYM sample in ../shared/acronym (tests that need it skip, saying why)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

ACRONYM = Path(__file__).resolve().parents[2] / "shared" / "acronym"
MUG_H5 = ACRONYM / "grasps" / "Mug_10f6e09036350e92b3f21f1137c3c347_0.0002682457830986903.h5"
TABLE_OBJ = ACRONYM / "meshes" / "Table" / "99cf659ae2fe4b87b72437fd995483b.obj"
GRIPPER_STL = ACRONYM / "franka_gripper_collision_mesh.stl"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"the ACRONYM sample is not at {path} (expected ../shared/acronym beside the repository)")
    return path


@pytest.fixture(scope="session")
def mug_h5() -> Path:
    return _need(MUG_H5)


@pytest.fixture(scope="session")
def table_obj() -> Path:
    return _need(TABLE_OBJ)


@pytest.fixture(scope="session")
def gripper_stl() -> Path:
    return _need(GRIPPER_STL)


@pytest.fixture(scope="session")
def mug_asset(mug_h5):
    from scenegen import load_asset

    return load_asset(mug_h5)


@pytest.fixture(scope="session")
def table_asset(table_obj):
    from scenegen import load_asset

    return load_asset(table_obj, scale=0.025)


@pytest.fixture(scope="session")
def mug_table_scene(mug_asset, table_asset):
    from scenegen import make_scene

    logging.getLogger("scenegen").setLevel(logging.ERROR)
    return make_scene(table_asset, [mug_asset] * 6, rng=np.random.default_rng(3), seed=3)


@pytest.fixture
def two_body_mesh(tmp_path) -> Path:
    """``meshes/two.obj`` under the test's folder: a 5 x 4 x 6 cm box and a 1 cm cube 20 cm away, two bodies."""
    import trimesh

    a = trimesh.creation.box(extents=[0.05, 0.04, 0.06])
    b = trimesh.creation.box(extents=[0.01, 0.01, 0.01])
    b.apply_translation([0.2, 0, 0])
    (tmp_path / "meshes").mkdir()
    mesh = tmp_path / "meshes" / "two.obj"
    trimesh.util.concatenate([a, b]).export(mesh)
    return mesh
