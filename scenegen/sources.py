"""Object sources: the one resolver of ``demo:NAME``, mesh files, ACRONYM ``.h5`` files and folders, loading
each with an :class:`scenegen.assets.ObjectOptions` record."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from labels import read_grasp_file
from scenegen.assets import DEFAULT_DENSITY, DEFAULT_FRICTION, PLAUSIBLE_SIZE, ObjectAsset, ObjectOptions, choose_scale, load_mesh
from scenegen.demo import demo_asset, demo_mesh
from scenegen.errors import MeshError, UsageError

__all__ = ["load_asset", "expand_sources", "relative_mesh_file"]

log = logging.getLogger(__name__)


def load_asset(
    path: str | os.PathLike[str],
    options: ObjectOptions | None = None,
    *,
    rng: np.random.Generator | None = None,
    name: str | None = None,
    **fields,
) -> ObjectAsset:
    """Load an object from any source: ``demo:NAME``, a mesh file or an ACRONYM grasp file.

    The one resolver of sources (every command and reader loads objects through it). An ``.h5`` grasp file
    brings its grasps and its scale; its ``object/file`` is resolved under
    ``mesh_root`` (default: the folder above the grasp file's folder, the dataset's layout).
    ``demo:<name>`` loads a built-in demo asset.

    Args:
        options: how the object is loaded (default :class:`ObjectOptions`'s defaults).
        rng: the size draw of ``options.random_size`` (required then).
        name: the asset's name (default: the file name up to its first ``_``).
        **fields: :class:`ObjectOptions` fields that override ``options`` (``load_asset(p, scale=0.025)``).

    Density and friction are a grasp file's own, else :data:`DEFAULT_DENSITY` and :data:`DEFAULT_FRICTION`
    (``dataclasses.replace(asset, density=...)`` for others).

    Raises:
        MeshError, labels.GraspFileError, ValueError: bad files or options, naming the file.
    """
    o = ObjectOptions.given(options, **fields)
    scale, size, random_size, repair, keep_largest = o.scale, o.size, o.random_size, o.repair, o.keep_largest
    density, friction = DEFAULT_DENSITY, DEFAULT_FRICTION
    text = str(path)
    if text.startswith("demo:"):
        return demo_asset(text[5:], o, rng=rng)
    path = Path(path)
    grasps = None
    mesh_file = None
    file_scale = None
    if path.suffix.lower() == ".h5":
        gf = read_grasp_file(path)
        if gf.object.file.startswith("demo:"):
            mesh = demo_mesh(gf.object.file[5:])
        else:
            root = Path(o.mesh_root) if o.mesh_root is not None else path.resolve().parent.parent
            # the options the grasp file's object was made with, so the same object is rebuilt
            keep_largest, repair = keep_largest or gf.object.keep_largest, repair or gf.object.repair
            mesh = load_mesh(gf.object.mesh_path(root), keep_largest=keep_largest, repair=repair)
        grasps = gf.grasps
        mesh_file = gf.object.file
        file_scale = gf.object.scale
        density, friction = gf.object.density, gf.object.friction
    else:
        mesh = load_mesh(path, keep_largest=keep_largest, repair=repair)
    if file_scale is not None and scale is None and size is None and not random_size:
        if not (np.isfinite(file_scale) and file_scale > 0):
            raise MeshError(f"{path}: object/scale is {file_scale!r}; a grasp file's scale must be a positive number")
        factor = choose_scale(mesh, scale=file_scale, where=f"{path}: object/scale")
    else:
        factor = choose_scale(mesh, scale=scale, size=size, random_size=random_size, rng=rng, where=str(path))
        if grasps is not None and file_scale is not None:
            # grasps were made for the file's scale: keep them only at that scale
            if not np.isclose(factor, file_scale):
                log.warning("%s: rescaled away from the grasp file's scale; its grasps are dropped", path)
                grasps = None
    if scale is None and size is None and not random_size and file_scale is None:
        # no scale given: the file's own units are taken as metres; refuse what cannot be a table-top object
        # or a table in metres (a model in millimetres reads as 1000 times too large)
        extent = float(np.max(mesh.extents))
        if not PLAUSIBLE_SIZE[0] <= extent <= PLAUSIBLE_SIZE[1]:
            raise MeshError(
                f"{path}: its longest side is {extent:g} in the file's units, outside {PLAUSIBLE_SIZE[0] * 1000:g} mm - "
                f"{PLAUSIBLE_SIZE[1]:g} m if they were metres (a model in millimetres?); give a size or a scale "
                "(--object-size METRES or --object-scale F; --support-scale F for a support)"
            )
    mesh.apply_scale(factor)
    return ObjectAsset(
        name=name or path.stem.split("_")[0],
        mesh=mesh,
        source=str(path),
        scale=float(factor),
        density=float(density),
        friction=float(friction),
        grasps=grasps,
        mesh_file=mesh_file,
        keep_largest=bool(keep_largest),
        repair=bool(repair),
    )


def expand_sources(items: list[str] | None, default: tuple[str, ...], suffixes: tuple[str, ...]) -> tuple[str, ...]:
    """Object or support sources as the commands take them: folders expanded into their files with these
    ``suffixes`` (sorted, recursively); files and ``demo:NAME`` kept; nothing given: ``default``.

    Raises:
        UsageError: a folder without such files, or a path that does not exist.
    """
    if not items:
        return default
    out = []
    for it in items:
        p = Path(it)
        if it.startswith("demo:"):
            out.append(it)
        elif p.is_dir():
            found = sorted(str(f) for f in p.rglob("*") if f.suffix.lower() in suffixes and f.is_file())
            if not found:
                raise UsageError(f"{p}: no {' or '.join(suffixes)} files in this folder")
            out.extend(found)
        elif p.is_file():
            out.append(str(p))
        else:
            from labels.pathcheck import not_a_file

            raise UsageError((not_a_file(p) or f"{p}: cannot be read").replace(": no such file", ": no such file or folder"))
    return tuple(out)


def relative_mesh_file(mesh: str | os.PathLike[str], root: str | os.PathLike[str]) -> str:
    """``mesh`` relative to ``root`` (POSIX separators), for ``object/file``; ``demo:`` names pass through."""
    text = str(mesh)
    if text.startswith("demo:"):
        return text
    m, r = Path(mesh).resolve(), Path(root).resolve()
    if not m.is_relative_to(r):
        raise UsageError(f"{mesh}: not under the mesh root {r} (give --mesh-root)")
    return m.relative_to(r).as_posix()
