"""Rendering: ACRONYM Table + 10 Mugs at 640x480, depth + instance mask + world-frame cloud per frame,
against a naive reference in the same run (a new pyrender OffscreenRenderer per frame, a depth pass of the
whole scene plus one depth pass per object for the mask, as older tools do). ``mesa_glthread=false`` in the
environment measures without Mesa's GL thread (``render.renderer.GLTHREAD_ENV``).

    python benchmarks/bench_render.py
"""

from __future__ import annotations

import logging
import os
import time

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np

from _common import MUG_H5, TABLE_OBJ, need_acronym
from render import Renderer, backproject
from scenegen import PlacementOptions, load_asset, make_scene
from scenegen.app.views import render_items, scene_cameras


#: passes over the 30 cameras, each way
PASSES = 7


def naive_frame(scene, camera):
    import pyrender

    r = pyrender.OffscreenRenderer(camera.width, camera.height)
    cam = pyrender.IntrinsicsCamera(camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5, camera.z_near, camera.z_far)

    def depth_of(objects):
        s = pyrender.Scene()
        for o in objects:
            pm = pyrender.Mesh.from_trimesh(o.asset.mesh, smooth=False)
            pm._bounds = o.asset.mesh.bounds
            s.add(pm, pose=o.T_world_object)
        s.add(cam, pose=camera.T_world_camera_gl)
        return r.render(s, flags=pyrender.RenderFlags.DEPTH_ONLY)

    depth = depth_of(scene.objects)
    mask = np.zeros(depth.shape, np.int32)
    for k, o in enumerate(scene.objects):
        d = depth_of([o])
        mask[(d > 0) & (np.abs(d - depth) < 1e-3)] = k + 1
    points, _ = backproject(depth.astype(np.float32), camera)
    r.delete()
    return depth, mask, points


def main() -> None:
    need_acronym()
    logging.disable(logging.WARNING)
    table = load_asset(TABLE_OBJ, scale=0.025)
    mug = load_asset(MUG_H5)
    scene = make_scene(table, [mug] * 10, rng=np.random.default_rng(0), options=PlacementOptions(placement="uniform", orientation="upright", max_attempts=300))
    cams = scene_cameras(scene, 30, rng=np.random.default_rng(1), distance=(0.5, 0.9))
    with Renderer(render_items(scene)) as renderer:
        renderer.render(cams[0])  # warm-up: shader compilation
        ones, fasts = [], []
        for _ in range(PASSES):  # alternated passes, the median of each: a busy machine's pauses fall in few
            t0 = time.perf_counter()
            for c in cams:
                obs = renderer.render(c)
                obs.points_world  # the cloud is computed on first access: every frame's, as before
            ones.append((time.perf_counter() - t0) / len(cams))
            t0 = time.perf_counter()
            for obs in renderer.render_many(cams):
                obs.points_world
            fasts.append((time.perf_counter() - t0) / len(cams))
        one, fast = float(np.median(ones)), float(np.median(fasts))
        gl_thread = "on" if renderer.gl_thread else f"off (mesa_glthread={os.environ.get('mesa_glthread')})"
    t0 = time.perf_counter()
    for c in cams[:5]:
        naive_frame(scene, c)
    slow = (time.perf_counter() - t0) / 5
    print(f"rendering: ACRONYM Table + {len(scene.placed)} Mugs, 640x480, depth + mask + world cloud per frame; "
          f"median of {PASSES} passes over {len(cams)} cameras; Mesa's GL thread: {gl_thread}")
    print(f"scenegen render_many: {1 / fast:6.1f} frames/s  ({fast * 1000:.1f} ms/frame, one renderer, one pass, the next "
          f"view drawn while the last is back-projected; {len(obs.points_world)} points last frame)")
    print(f"scenegen render():    {1 / one:6.1f} frames/s  ({one * 1000:.1f} ms/frame, one view at a time)")
    print(f"naive:                {1 / slow:6.1f} frames/s  ({slow * 1000:.1f} ms/frame, new renderer, 1 + {len(scene.objects)} passes)")
    print(f"ratio: {slow / fast:.1f}x")


if __name__ == "__main__":
    main()
