"""Viewer: server-side cost of adding grasp markers (batched vs one node per grasp) and time to first
render in headless Chromium (software WebGL) for 2,000 and 20,000 markers; then, with ../shared, the time until
every Mug of the ACRONYM Table + 6 Mugs scene shows on the default page (served and exported), against the old
defaults (200 markers per object and label, "collided" included, environment map, shadows) as the reference.

    python benchmarks/bench_viewer.py
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np
import trimesh

from labels import panda
from viewer import GraspGroup, MeshItem, ViewContent, Viewer, ViewerOptions
from viewer.app import _wxyz

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def content(n: int, rng: np.random.Generator) -> ViewContent:
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    T = np.tile(np.eye(4), (n, 1, 1))
    from scipy.spatial.transform import Rotation

    T[:, :3, :3] = Rotation.random(n, random_state=1).as_matrix()
    T[:, :3, 3] = -0.1 * T[:, :3, 2] + rng.normal(0, 0.01, (n, 3))
    labels = np.where(rng.random(n) < 0.6, "success", "failure").astype(object)
    return ViewContent("bench", [MeshItem("box", box, np.eye(4), (150, 150, 160))], [GraspGroup("box", T, labels)])


def first_render(v: Viewer, browser) -> float:
    from PIL import Image

    page = browser.new_page(viewport={"width": 640, "height": 480})
    t0 = time.perf_counter()
    page.goto(v.url)
    while time.perf_counter() - t0 < 120:
        img = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)[:, :300]
        if ((img[..., 1] > 120) & (img[..., 1] > 2 * img[..., 0])).sum() > 30:
            break
        time.sleep(0.25)
    dt = time.perf_counter() - t0
    page.close()
    return dt


def every_object_shown(png: bytes, colors: list) -> bool:
    """Whether each object colour covers 150 pixels or more of the 1280 x 800 page (hue within 8 degrees)."""
    import colorsys

    from PIL import Image

    hsv = np.asarray(Image.open(io.BytesIO(png)).convert("RGB").convert("HSV")).astype(int)
    for c in colors:
        h = colorsys.rgb_to_hsv(*(x / 255 for x in c))[0] * 255
        d = np.abs(hsv[..., 0] - h)
        if ((np.minimum(d, 255 - d) <= 6) & (hsv[..., 1] > 100) & (hsv[..., 2] > 50)).sum() < 150:
            return False
    return True


def time_to_show(browser, url: str, colors: list, limit: float = 60.0) -> float:
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    t0 = time.perf_counter()
    page.goto(url)
    try:
        while time.perf_counter() - t0 < limit:
            if every_object_shown(page.screenshot(timeout=limit * 1000), colors):
                return time.perf_counter() - t0
            time.sleep(0.25)
    except Exception:  # playwright's screenshot timeout: the page is still drawing
        pass
    finally:
        page.close()
    return float("inf")


def table_mugs_pages(browser) -> None:
    import tempfile

    from _common import MUG_H5, TABLE_OBJ
    from scenegen import add_scene_grasps, load_asset, make_scene, save_scene
    from viewer import LABELS, content_from_path, export_html

    if not MUG_H5.exists():
        print("(the ACRONYM sample is not in ../shared: the Table + 6 Mugs page is not timed)")
        return
    scene = make_scene(load_asset(TABLE_OBJ, scale=0.025), [load_asset(MUG_H5)] * 6, rng=np.random.default_rng(3), seed=3)
    add_scene_grasps(scene)
    with tempfile.TemporaryDirectory() as d:
        c = content_from_path(save_scene(Path(d) / "mugs.h5", scene))
        colors = [m.color for m in c.meshes if not m.is_support]
        old = ViewerOptions(port=0, max_grasps=200, labels=LABELS, environment_map=True, shadows=True, marker_radius=0.0015)
        print("\nACRONYM Table + 6 Mugs: seconds until every Mug shows (1280 x 800, software WebGL)")
        for name, options in (("defaults", ViewerOptions(port=0)), ("old defaults (reference)", old)):
            v = Viewer(c, options)
            served = time_to_show(browser, v.url, colors)
            v.server.stop()
            page = export_html(c, Path(d) / "p.html", options=options)
            exported = time_to_show(browser, page.as_uri(), colors)
            print(f"  {name:<26} served {served:6.1f} s   exported {exported:6.1f} s")


def main() -> None:
    from playwright.sync_api import sync_playwright

    rng = np.random.default_rng(0)
    marker = panda().marker_mesh(radius=0.0015, sections=5)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=FLAGS, headless=True)
        for n in (2000, 20000):
            c = content(n, rng)
            t0 = time.perf_counter()
            v = Viewer(c, ViewerOptions(port=0, max_grasps=n, environment_map=False, shadows=False))
            t_add = time.perf_counter() - t0
            t_first = first_render(v, browser)
            print(f"{n:>6} markers: viewer built (batched, {len(v._grasp_nodes)} nodes) in {t_add:.3f} s; first render in the browser {t_first:.1f} s")
            if n == 2000:
                T = c.grasps[0].transforms
                t0 = time.perf_counter()
                for i in range(n):
                    v.server.scene.add_mesh_simple(f"/naive/{i}", marker.vertices, marker.faces, wxyz=_wxyz(T[i, :3, :3]), position=T[i, :3, 3])
                t_naive = time.perf_counter() - t0
                print(f"        naive reference, one node per grasp: {t_naive:.3f} s to add ({t_naive / max(t_add, 1e-9):.0f}x the batched build)")
            v.server.stop()
        table_mugs_pages(browser)
        browser.close()


if __name__ == "__main__":
    main()
