"""Rendered views of scenes: cameras around a scene, rendering, and the per-view files.

Instance ids in masks and point clouds: 0 is background; scene object k (in ``Scene.objects`` order,
support first) has id ``k + 1``, so the support is id 1.

Files per view ``view_NNN`` (see ``docs/formats.md``): ``.npz`` with the arrays, ``_depth.png`` (16-bit
millimetres) and ``_mask.png`` (ids as colours, for people to look at).
"""

from __future__ import annotations

import io
import logging
import os
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from labels import atomic_output
from scenegen.errors import UsageError, ViewFileError
from scenegen.scene import Scene

__all__ = ["SUPPORT_ID", "instance_ids", "render_items", "scene_cameras", "render_views", "write_view", "read_view"]

log = logging.getLogger(__name__)

SUPPORT_ID = 1
VIEW_FORMAT_VERSION = 1


def instance_ids(scene: Scene) -> dict[str, int]:
    """Object name -> instance id (support 1, then the placed objects in order)."""
    return {o.name: k + 1 for k, o in enumerate(scene.objects)}


def render_items(scene: Scene):
    """The scene as :class:`render.RenderItem` s, coloured per object."""
    from render import RenderItem

    palette = _palette(len(scene.objects) + 1)
    return [
        RenderItem(o.asset.mesh, o.T_world_object, k + 1, tuple(palette[k + 1] / 255.0))
        for k, o in enumerate(scene.objects)
    ]


def _palette(n: int) -> np.ndarray:
    """``(n, 3)`` uint8 distinct colours; entry 0 (background) black."""
    rng = np.random.default_rng(12345)  # a fixed palette, not a random choice of the pipeline
    colors = rng.integers(64, 256, size=(max(n, 1), 3)).astype(np.uint8)
    colors[0] = 0
    return colors


def _free_space(scene: Scene, clearance: float) -> Callable[[np.ndarray], np.ndarray]:
    from labels.raycast import RayCaster

    caster = RayCaster([o.mesh_world for o in scene.objects])

    def is_free(points: np.ndarray) -> np.ndarray:
        return ~caster.inside(points) & (caster.distance(points) > clearance)

    return is_free


def scene_cameras(
    scene: Scene,
    count: int,
    *,
    rng: np.random.Generator,
    camera=None,
    clearance: float = 0.05,
    **band,
):
    """``count`` cameras on a spherical band looking at the support surface's centre, none inside geometry.

    Args:
        camera: intrinsics (default :func:`render.realsense_d435`).
        clearance: a camera centre keeps this distance to every surface (m).
        **band: ``distance``, ``elevation``, ``azimuth`` ranges and ``target_jitter`` for
            :func:`render.sample_cameras`.
    """
    from render import realsense_d435, sample_cameras

    if scene.surfaces:
        s = scene.surfaces[0]
        c = s.polygon.centroid
        target = np.array([c.x, c.y, s.height])
    else:
        target = scene.support.mesh_world.bounds.mean(axis=0)
    return sample_cameras(camera or realsense_d435(), target, count, rng=rng, is_free=_free_space(scene, clearance), **band)


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An ``.npz`` (as ``np.load`` reads it) with fixed zip timestamps, so equal arrays give equal bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            data = io.BytesIO()
            np.lib.format.write_array(data, np.ascontiguousarray(arr), allow_pickle=False)
            z.writestr(info, data.getvalue(), compresslevel=1)
    return buf.getvalue()


def _png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    if image.dtype == np.uint16:
        Image.fromarray(image).save(buf, format="PNG")
    else:
        Image.fromarray(image.astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def write_view(out_dir: str | os.PathLike[str], index: int, obs, *, palette: np.ndarray | None = None) -> Path:
    """Write one view's files atomically; returns the ``.npz`` path."""
    out = Path(out_dir)
    stem = f"view_{index:03d}"
    arrays = {
        "format_version": np.array(VIEW_FORMAT_VERSION, dtype=np.int32),
        "depth": obs.depth.astype(np.float32),
        "mask": obs.mask.astype(np.int32),
        "K": obs.camera.K,
        "T_world_camera": obs.camera.T_world_camera,
        "z_range": np.array([obs.camera.z_near, obs.camera.z_far]),
        "points_world": obs.points_world.astype(np.float32),
        "point_ids": obs.point_ids.astype(np.int32),
    }
    if obs.rgb is not None:
        arrays["rgb"] = obs.rgb
    palette = _palette(int(obs.mask.max()) + 1) if palette is None else palette
    depth_mm = np.clip(np.round(obs.depth * 1000.0), 0, 65535).astype(np.uint16)
    files = {
        out / f"{stem}.npz": _npz_bytes(arrays),
        out / f"{stem}_depth.png": _png_bytes(depth_mm),
        out / f"{stem}_mask.png": _png_bytes(palette[np.clip(obs.mask, 0, len(palette) - 1)]),
    }
    for path, data in files.items():
        with atomic_output(path) as tmp:
            tmp.write_bytes(data)
    return out / f"{stem}.npz"


def read_view(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a view ``.npz``: depth, mask, K, T_world_camera, z_range, points_world, point_ids (and rgb)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise ViewFileError(f"{path}: not a readable view file ({e})") from None
    missing = {"depth", "mask", "K", "T_world_camera", "points_world", "point_ids"} - set(data)
    if missing:
        raise ViewFileError(f"{path}: missing arrays {sorted(missing)}")
    version = int(np.asarray(data["format_version"]).reshape(-1)[0]) if "format_version" in data else 0
    if version > VIEW_FORMAT_VERSION:
        raise ViewFileError(f"{path}: view format version {version} is newer than this reader ({VIEW_FORMAT_VERSION})")
    return data


def render_views(
    scene: Scene,
    out_dir: str | os.PathLike[str],
    count: int,
    *,
    rng: np.random.Generator,
    rgb: bool = False,
    clouds: bool = False,
    progress: Callable[[int], None] | None = None,
    **camera_options,
) -> list[Path]:
    """Sample ``count`` cameras, render them with one renderer, write each view's files.

    Args:
        clouds: also write each view's world-frame cloud as ``view_NNN.ply`` (open3d).

    Returns:
        The written ``.npz`` paths.
    """
    from render import Renderer, write_point_cloud

    if count < 1:
        raise UsageError(f"views must be >= 1, got {count}")
    cameras = scene_cameras(scene, count, rng=rng, **camera_options)
    palette = _palette(len(scene.objects) + 1)
    paths = []
    with Renderer(render_items(scene), width=cameras[0].width, height=cameras[0].height) as renderer:
        for k, cam in enumerate(cameras):
            obs = renderer.render(cam, rgb=rgb)
            paths.append(write_view(out_dir, k, obs, palette=palette))
            if clouds:
                write_point_cloud(Path(out_dir) / f"view_{k:03d}.ply", obs.points_world)
            if progress:
                progress(k + 1)
    return paths
