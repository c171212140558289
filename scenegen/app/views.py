"""Rendered views of scenes: cameras around a scene and rendering them into view files.

The application side of views; the file format (and instance ids) is :mod:`scenegen.view_files`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from scenegen.errors import UsageError
from scenegen.scene import Scene
from scenegen.view_files import SUPPORT_ID, VIEW_FORMAT_VERSION, mask_palette, instance_ids, read_view, write_view

__all__ = ["render_items", "scene_cameras", "render_views"]

log = logging.getLogger(__name__)

def render_items(scene: Scene):
    """The scene as :class:`render.RenderItem` s, coloured per object."""
    from render import RenderItem

    palette = mask_palette(len(scene.objects) + 1)
    return [
        RenderItem(o.asset.mesh, o.T_world_object, k + 1, tuple(palette[k + 1] / 255.0))
        for k, o in enumerate(scene.objects)
    ]


def _free_space(scene: Scene, clearance: float) -> Callable[[np.ndarray], np.ndarray]:
    from labels.raycast import RayCaster

    # distances against each asset's own mesh at its pose: its FCL BVH is built once, not once per scene
    caster = RayCaster([o.mesh_world for o in scene.objects], frames=[(o.asset.mesh, o.T_world_object) for o in scene.objects])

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


def render_views(
    scene: Scene,
    out_dir: str | os.PathLike[str],
    count: int,
    *,
    rng: np.random.Generator,
    rgb: bool = False,
    clouds: bool = False,
    progress: Callable[[int], None] | None = None,
    renderer=None,
    **camera_options,
) -> list[Path]:
    """Sample ``count`` cameras, render them with one renderer, write each view's files.

    Args:
        clouds: also write each view's world-frame cloud as ``view_NNN.ply`` (open3d).
        renderer: a :class:`render.Renderer` to render with (its items are set to the scene's and it stays
            open), so that a process rendering many scenes keeps one GL context and its uploaded meshes; the
            files are the same as with a new renderer. None: a renderer for this call only.

    Returns:
        The written ``.npz`` paths.
    """
    from render import Renderer, write_point_cloud

    if count < 1:
        raise UsageError(f"views must be >= 1, got {count}")
    cameras = scene_cameras(scene, count, rng=rng, **camera_options)
    palette = mask_palette(len(scene.objects) + 1)
    paths = []
    own = None
    if renderer is None:
        renderer = own = Renderer(render_items(scene), width=cameras[0].width, height=cameras[0].height)
    else:
        renderer.set_items(render_items(scene))
    try:
        for k, obs in enumerate(renderer.render_many(cameras, rgb=rgb)):
            paths.append(write_view(out_dir, k, obs, palette=palette))
            if clouds:
                write_point_cloud(Path(out_dir) / f"view_{k:03d}.ply", obs.points_world)
            if progress:
                progress(k + 1)
    finally:
        if own is not None:
            own.close()
    return paths
