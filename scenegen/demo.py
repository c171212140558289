"""Built-in demo assets, made in code (no downloads): mug, bowl, bottle, box, cylinder and a table.

Every demo mesh is one watertight body, built with trimesh primitives and manifold3d booleans, in metres,
its base on z = 0.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh

from scenegen.assets import ObjectAsset, ObjectOptions, check_mesh, choose_scale
from scenegen.errors import MeshError

__all__ = ["DEMO_OBJECTS", "demo_mesh", "demo_asset", "demo_table"]

DEMO_OBJECTS = ("mug", "bowl", "bottle", "box", "cylinder")


def _union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.union(list(meshes), engine="manifold")


def _difference(a: trimesh.Trimesh, b: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.difference([a, b], engine="manifold")


def _cylinder(radius: float, z0: float, z1: float, sections: int = 48) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=[[0, 0, z0], [0, 0, z1]], sections=sections)


def _mug() -> trimesh.Trimesh:
    body = _cylinder(0.04, 0.0, 0.095)
    handle = trimesh.creation.torus(major_radius=0.028, minor_radius=0.007, major_sections=32, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.04, 0, 0.05])
    cavity = _cylinder(0.035, 0.006, 0.2)
    return _difference(_union(body, handle), cavity)


def _bowl() -> trimesh.Trimesh:
    outer = trimesh.creation.icosphere(subdivisions=4, radius=0.075)
    inner = trimesh.creation.icosphere(subdivisions=4, radius=0.069)
    shell = _difference(outer, inner)
    lower = trimesh.creation.box(extents=[0.2, 0.2, 0.2])
    lower.apply_translation([0, 0, -0.1 + 0.02])
    bowl = trimesh.boolean.intersection([shell, lower], engine="manifold")
    foot = _cylinder(0.035, -0.078, -0.068)
    bowl = _union(bowl, foot)
    bowl.apply_translation([0, 0, 0.078])
    return bowl


def _bottle() -> trimesh.Trimesh:
    # profile (radius, z) of a solid bottle, revolved about z
    profile = np.array(
        [[0.0, 0.0], [0.032, 0.0], [0.034, 0.004], [0.034, 0.15], [0.03, 0.175], [0.013, 0.2], [0.013, 0.23], [0.0, 0.23]]
    )
    return trimesh.creation.revolve(profile, sections=48)


def _box() -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.12])
    box.apply_translation([0, 0, 0.06])
    return box


def _table() -> trimesh.Trimesh:
    top = trimesh.creation.box(extents=[0.9, 0.7, 0.03])
    top.apply_translation([0, 0, 0.735])
    legs = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            leg = trimesh.creation.box(extents=[0.04, 0.04, 0.73])
            leg.apply_translation([sx * 0.4, sy * 0.3, 0.365])
            legs.append(leg)
    return _union(top, *legs)


def _cgn_table() -> trimesh.Trimesh:
    # Contact-GraspNet's training loader assumes this table: a 1.0 x 1.2 x 0.6 m box centred at the origin
    return trimesh.creation.box(extents=[1.0, 1.2, 0.6])


_BUILDERS = {
    "mug": _mug,
    "bowl": _bowl,
    "bottle": _bottle,
    "box": _box,
    "cylinder": lambda: _cylinder(0.03, 0.0, 0.12),
    "table": _table,
    "cgn_table": _cgn_table,
}


@functools.cache
def _cached_mesh(name: str) -> trimesh.Trimesh:
    mesh = _BUILDERS[name]()
    return check_mesh(mesh, where=f"demo:{name}")


def demo_mesh(name: str) -> trimesh.Trimesh:
    """A copy of the demo mesh ``name`` (one of :data:`DEMO_OBJECTS` or ``"table"``), metres."""
    if name not in _BUILDERS:
        raise MeshError(f"demo:{name}: no such demo asset (have {', '.join(_BUILDERS)})")
    return _cached_mesh(name).copy()


def demo_asset(
    name: str,
    options: ObjectOptions | None = None,
    *,
    rng: np.random.Generator | None = None,
    **fields,
) -> ObjectAsset:
    """The demo asset ``name`` as an :class:`ObjectAsset` (source ``demo:<name>``), scaled by ``options``
    (its scale fields; ``**fields`` override them, e.g. ``demo_asset("box", size=0.1)``); ``rng`` draws a
    random size."""
    o = ObjectOptions.given(options, **fields)
    mesh = demo_mesh(name)
    factor = choose_scale(mesh, scale=o.scale, size=o.size, random_size=o.random_size, rng=rng, where=f"demo:{name}")
    mesh.apply_scale(factor)
    return ObjectAsset(name=name, mesh=mesh, source=f"demo:{name}", scale=factor)


def demo_table() -> ObjectAsset:
    """The demo table: a 0.9 x 0.7 m top at 0.75 m on four legs."""
    return demo_asset("table")
