"""Viewer: server-side cost of adding grasp markers (batched vs one node per grasp) and time to first
render in headless Chromium (software WebGL) for 2,000 and 20,000 markers.

    python benchmarks/bench_viewer.py
"""

from __future__ import annotations

import io
import time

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
        browser.close()


if __name__ == "__main__":
    main()
