"""The viewer in a real browser: headless Debian Chromium driven by Playwright."""

import shutil
import time
from pathlib import Path

import numpy as np
import pytest

import playwright.sync_api as playwright  # required (the test extra): a broken install fails, not skips
import viser  # noqa: F401

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).exists():  # setup.sh installs it: its absence is a broken install
    raise RuntimeError("Debian's chromium is not installed (apt-get install chromium; setup.sh does it)")

from viewer import LABEL_COLORS, Viewer, ViewerOptions, content_from_path, export_html  # noqa: E402

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
OPTIONS = ViewerOptions(port=0, max_grasps=150, environment_map=False, shadows=False)


def _count(png: bytes, label: str) -> int:
    """Pixels of the 3D view (GUI panel and axes gizmo cropped off) close in hue to a label colour."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)[:, :440]
    img = img[:-80] if img.shape[0] > 80 else img
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    if label == "success":
        return int(((g > 120) & (g > 2 * r) & (g > 2 * b)).sum())
    if label == "failure":
        return int(((r > 120) & (r > 2.5 * g) & (r > 2.5 * b)).sum())
    raise ValueError(label)


def _wait_for(page, predicate, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        shot = page.screenshot()
        if predicate(shot):
            return shot
        time.sleep(1.0)
    return page.screenshot()


@pytest.fixture(scope="module")
def scene_path(tmp_path_factory, mug_table_scene):
    from scenegen import add_scene_grasps, save_scene

    add_scene_grasps(mug_table_scene)
    return save_scene(tmp_path_factory.mktemp("view") / "mugs.h5", mug_table_scene)


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
        yield b
        b.close()


def test_viewer_shows_grasps_and_filters_by_label(scene_path, browser):
    content = content_from_path(scene_path)
    assert {"success", "failure", "collided"} <= set(np.concatenate([g.labels for g in content.grasps]))
    v = Viewer(content, OPTIONS)
    try:
        assert v.url.startswith("http://127.0.0.1:")
        # one batched node per (object, label) group, not one per grasp
        assert len(v._grasp_nodes) <= len(content.grasps) * 4
        page = browser.new_page(viewport={"width": 800, "height": 600})
        page.goto(v.url)
        shot = _wait_for(page, lambda s: _count(s, "success") > 30 and _count(s, "failure") > 30)
        from PIL import Image
        import io

        arr = np.asarray(Image.open(io.BytesIO(shot)).convert("L"))
        assert arr.std() > 10  # not blank
        assert _count(shot, "success") > 30 and _count(shot, "failure") > 30, (_count(shot, "success"), _count(shot, "failure"))
        # click the checkbox's label; a click that lands before the panel has settled is lost, so click
        # again (only while the server still sees the box ticked, so a click is never undone)
        for _ in range(3):
            page.get_by_text("failure", exact=True).click()
            t0 = time.time()
            while v.label_boxes["failure"].value and time.time() - t0 < 10:
                time.sleep(0.2)
            if not v.label_boxes["failure"].value:
                break
        assert v.label_boxes["failure"].value is False  # the server saw the click
        assert not any(label == "failure" for _, label in v._grasp_nodes)
        # wait for the whole expected picture: a frame caught while the client redraws shows neither label
        shot = _wait_for(page, lambda s: _count(s, "failure") < 5 and _count(s, "success") > 30, timeout=30)
        assert _count(shot, "failure") < 5 and _count(shot, "success") > 30
        page.close()
    finally:
        v.server.stop()


def test_html_export_opens_from_file(scene_path, browser, tmp_path):
    page_path = export_html(content_from_path(scene_path), tmp_path / "scene.html", options=OPTIONS)
    assert page_path.stat().st_size > 100_000
    page = browser.new_page(viewport={"width": 800, "height": 600})
    page.goto(page_path.as_uri())
    shot = _wait_for(page, lambda s: _count(s, "success") > 30)
    assert _count(shot, "success") > 30
    page.close()


def test_viewer_opens_the_real_acronym_grasp_file(mug_h5):
    content = content_from_path(mug_h5)
    labels = content.grasps[0].labels
    assert (labels == "success").sum() == 1290 and (labels == "failure").sum() == 710
    assert LABEL_COLORS["success"] != LABEL_COLORS["failure"]


def test_view_command_serves_and_stops_on_ctrl_c(scene_path):
    import signal
    import socket
    import subprocess
    import sys
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "scenegen.cli", "view", str(scene_path), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = ""
        t0 = time.time()
        while "viewer of" not in line and time.time() - t0 < 60:
            line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}" in line
        html = urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=10).read()
        assert b"<html" in html.lower()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=30)
        assert rc == 0, (rc, proc.stdout.read())
    finally:
        if proc.poll() is None:
            proc.kill()


def test_clicking_a_grasp_reports_it(scene_path):
    from types import SimpleNamespace

    content = content_from_path(scene_path)
    v = Viewer(content, OPTIONS)
    try:
        (obj, label), (handle, idx) = next(iter(v._grasp_nodes.items()))
        grp = next(g for g in content.grasps if g.object_name == obj)
        k = len(idx) // 2
        T = grp.transforms[idx]
        centre = T[k, :3, 3] + 0.09 * T[k, :3, 2]
        origin = centre + np.array([0.0, 0.0, 1.0])
        v._clicked(SimpleNamespace(ray_origin=tuple(origin), ray_direction=(0.0, 0.0, -1.0)), grp, idx, T)
        assert v.last_click["index"] == int(idx[k]) and v.last_click["label"] == label
        assert set(v.last_click["metrics"]) == {"label", "collision_free"}
        assert f"grasp {int(idx[k])}" in v.info.content
    finally:
        v.server.stop()
