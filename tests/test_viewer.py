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
def table_mugs_path(tmp_path_factory):
    """The issue's scene: the ACRONYM Table with 6 ACRONYM Mugs and their FleX labels; without ../shared, the
    demo table with 6 demo mugs and sampled (unlabelled) grasps, so that the page is still tested."""
    from conftest import MUG_H5, TABLE_OBJ

    from scenegen import add_scene_grasps, load_asset, make_scene, save_scene
    from scenegen.app.pipeline import SceneRequest, build_scene

    if MUG_H5.exists() and TABLE_OBJ.exists():
        scene = make_scene(load_asset(TABLE_OBJ, scale=0.025), [load_asset(MUG_H5)] * 6, rng=np.random.default_rng(3), seed=3)
        add_scene_grasps(scene)
    else:
        scene = build_scene(SceneRequest(objects=("demo:mug",), num_objects=6, grasps_per_object=100, seed=3))
    return save_scene(tmp_path_factory.mktemp("table_mugs") / "table_mugs.h5", scene)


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
            page.get_by_text("failure", exact=True).last.click()  # the checkbox; the legend above names it too
            t0 = time.time()
            while v.label_boxes["failure"].value and time.time() - t0 < 10:
                time.sleep(0.2)
            if not v.label_boxes["failure"].value:
                break
        assert v.label_boxes["failure"].value is False  # the server saw the click
        # the box's value changes before its callback has replaced the grasp nodes: wait for the callback
        t0 = time.time()
        while any(label == "failure" for _, label in list(v._grasp_nodes)) and time.time() - t0 < 30:
            time.sleep(0.1)
        assert not any(label == "failure" for _, label in list(v._grasp_nodes))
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


def test_viewer_shows_the_largest_body_of_a_mesh_that_has_two(tmp_path, two_body_mesh):
    """A mesh of two bodies, bare or under a grasp file that records nothing about it, is shown by its largest
    body (with a warning), where the labelling commands refuse it unless told --keep-largest."""
    import h5py

    from scenegen.app.cli import main

    mesh = two_body_mesh
    out = tmp_path / "grasps" / "two.h5"
    assert main(["sample-grasps", str(mesh), "--keep-largest", "--grasps", "4", "--out", str(out)]) == 0
    with h5py.File(out, "a") as f:
        del f["object"].attrs["scenegen_keep_largest"]
    for path in (mesh, out):
        content = content_from_path(path)
        assert len(content.meshes) == 1 and np.allclose(np.sort(content.meshes[0].mesh.extents), [0.04, 0.05, 0.06]), path
    assert len(content.grasps[0].transforms) == 4


def test_view_command_serves_and_stops_on_ctrl_c(scene_path):
    import signal
    import socket
    import subprocess
    import sys
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # faulthandler: a hang shows the child's stacks (SIGABRT below). SIGINT back to its default in the child, as
    # in a terminal: a test run started in the background of a script inherits SIGINT ignored, and Python then
    # never raises KeyboardInterrupt (the view hung so in a busy 5x run: its main thread still in its sleep loop)
    proc = subprocess.Popen([sys.executable, "-X", "faulthandler", "-m", "scenegen.app.cli", "view", str(scene_path), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = ""
        t0 = time.time()
        while "viewer of" not in line and time.time() - t0 < 60:
            line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}" in line
        html = urllib.request.urlopen(f"http://127.0.0.1:{port}", timeout=10).read()
        assert b"<html" in html.lower()
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            pytest.fail(f"view did not stop 30 s after Ctrl-C; its threads:\n{proc.communicate(timeout=30)[0][-8000:]}")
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


# ----- the page as a person sees it (issue: defaults a person reads) -----

SCREENSHOTS = Path(__import__("os").environ.get("SCENEGEN_SCREENSHOTS", Path(__file__).resolve().parents[1] / "out" / "test-screenshots"))
#: Share of the 3D view (panel, legend and notices cropped off) the scene must cover.
MIN_FILL = 0.30
#: Pixels of an object's own hue for it to count as visible (of a 1280 x 800 page).
MIN_OBJECT_PIXELS = 150


def _hsv(png: bytes) -> tuple[np.ndarray, np.ndarray]:
    import io

    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    return np.asarray(img).astype(int), np.asarray(img.convert("HSV")).astype(int)


def _object_pixels(hsv: np.ndarray, region: np.ndarray, color: tuple[int, int, int]) -> int:
    """Pixels in ``region`` within 8 degrees of ``color``'s hue, saturated and not dark."""
    import colorsys

    h, s, _ = colorsys.rgb_to_hsv(*(c / 255 for c in color))
    dh = np.abs(hsv[..., 0] - h * 255)
    dh = np.minimum(dh, 255 - dh)
    return int((region & (dh <= 8 * 255 / 360) & (hsv[..., 1] >= 0.6 * s * 255) & (hsv[..., 2] > 50)).sum())


def _page_figures(png: bytes, colors: list, *, panel: bool) -> dict:
    rgb, hsv = _hsv(png)
    H, W = rgb.shape[:2]
    region = np.ones((H, W), dtype=bool)
    region[:200, :330] = False  # the browser's "software WebGL" notice
    if panel:
        region[:, W - 345:] = False  # the control panel (served viewer)
    else:
        region[H - 130:, :300] = False  # the legend (exported page)
    region[H - 70:, :70] = False  # the axes gizmo
    filled = (rgb.min(axis=2) < 235) & region
    return {"fill": float(filled.sum() / region.sum()), "objects": [_object_pixels(hsv, region, c) for c in colors]}


def _look(page, url: str, colors: list, *, panel: bool, name: str) -> tuple[float, dict, str]:
    """Open ``url``; wait (at most 60 s) until every object is visible; the seconds that took, the figures
    and the page's text. The last screenshot is saved under SCREENSHOTS for a person to look at."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    page.goto(url)
    while True:
        shot = page.screenshot()
        fig = _page_figures(shot, colors, panel=panel)
        elapsed = time.perf_counter() - t0
        if (fig["fill"] >= MIN_FILL and min(fig["objects"]) >= MIN_OBJECT_PIXELS) or elapsed > 60:
            break
        time.sleep(0.25)
    (SCREENSHOTS / f"{name}.png").write_bytes(shot)
    return elapsed, fig, page.inner_text("body")


def _placed_colors(content) -> list:
    return [m.color for m in content.meshes if not m.is_support]


def test_served_page_a_person_reads(table_mugs_path, browser):
    from viewer import OBJECT_COLORS

    content = content_from_path(table_mugs_path)
    colors = _placed_colors(content)
    assert len(colors) == 6 and len(set(colors)) == 6 and set(colors) <= set(OBJECT_COLORS)
    v = Viewer(content, ViewerOptions(port=0))
    try:
        # defaults: collision-free grasps only, a few per object spread over it, a legend with counts
        assert v.label_boxes["collided"].value is False and not any(label == "collided" for _, label in v._grasp_nodes)
        for grp in content.grasps:
            shown = v.shown(grp)
            free = np.flatnonzero(grp.labels != "collided")
            assert len(shown) == min(12, len(free)) and (grp.labels[shown] != "collided").all()
            if len(free) > 12:  # spread, not the first N: the markers reach past the first 12 free grasps
                assert shown.max() > free[11]
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        elapsed, fig, text = _look(page, v.url, colors, panel=True, name="served_table_mugs")
        page.close()
    finally:
        v.server.stop()
    assert fig["fill"] >= MIN_FILL, fig
    assert min(fig["objects"]) >= MIN_OBJECT_PIXELS, fig  # each placed Mug is seen, by its colour
    # how fast it draws is bench_viewer.py's figure (a timed assertion flakes on busy cores); here it must draw
    assert elapsed < 60, f"the page took {elapsed:.1f} s to show every object"
    total = sum(t for _, t in v.counts.values() if t)
    assert "shown of" in text and "collided 0 shown of" in " ".join(text.split()), text
    assert total == sum(len(g.labels) for g in content.grasps)


def test_exported_page_a_person_reads(table_mugs_path, browser, tmp_path):
    content = content_from_path(table_mugs_path)
    colors = _placed_colors(content)
    page_path = export_html(content, tmp_path / "table_mugs.html")
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    elapsed, fig, text = _look(page, page_path.as_uri(), colors, panel=False, name="exported_table_mugs")
    page.close()
    assert fig["fill"] >= MIN_FILL, fig
    assert min(fig["objects"]) >= MIN_OBJECT_PIXELS, fig
    assert elapsed < 60, f"the page took {elapsed:.1f} s to show every object"
    assert "shown of" in text and content.title in text


def test_spread_subset_spreads_and_is_deterministic():
    from viewer.app import spread_subset

    rng = np.random.default_rng(0)
    # two clusters, the first holding 95 % of the points: the first N would all come from it
    pts = np.concatenate([rng.normal(0, 0.01, (190, 3)), rng.normal(1, 0.01, (10, 3))])
    idx = spread_subset(pts, 6)
    assert len(idx) == 6 and len(set(idx)) == 6
    assert (idx >= 190).any() and (idx < 190).any()
    assert (spread_subset(pts, 6) == idx).all()
    assert (spread_subset(pts, 500) == np.arange(200)).all() and len(spread_subset(pts, 0)) == 0


# ----- datasets in the viewer -----


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    from scenegen.app.dataset import DatasetSpec, generate_dataset
    from scenegen.app.executors import LocalExecutor

    out = tmp_path_factory.mktemp("ds")
    spec = DatasetSpec(objects=("demo:mug", "demo:box"), objects_per_scene=(2, 3), views=1, grasps_per_object=60, seed=7)
    ex = LocalExecutor(1)
    try:
        generate_dataset(out, spec, 3, executor=ex)
    finally:
        ex.close()
    return out


def test_dataset_opens_with_a_scene_picker_and_views(dataset_dir):
    from scenegen import Dataset
    from scenegen.app.dataset import scene_seed
    from viewer import ViewerError, catalog_from_path

    cat = catalog_from_path(dataset_dir)
    ds = Dataset(dataset_dir)
    assert [e.name for e in cat.entries] == ds.names == ["000000", "000001", "000002"]
    for k, e in enumerate(cat.entries):
        assert e.seed == scene_seed(7, k) and e.objects == len(ds[k].scene.placed) and e.labelled == 0.0
        assert f"seed {e.seed}" in e.caption and f"{e.objects} objects" in e.caption
    assert cat.index("2") == 2 and cat.index("000001") == 1
    with pytest.raises(ViewerError, match="no scene '7'"):
        cat.index("7")
    # a scene folder alone, too
    assert [e.name for e in catalog_from_path(dataset_dir / "scenes" / "000001").entries] == ["000001"]
    v = Viewer(cat, OPTIONS, start=1)
    try:
        assert v.picker is not None and v.picker.value == cat.entries[1].caption
        assert v.entry.name == "000001" and len(v._clouds) == 1 and len(v._frustums) == 1  # the scene's one view
        before = {o.name for o in ds[1].scene.objects}
        assert {m.name for m in v.content.meshes} == before
        v.picker.value = cat.entries[2].caption  # what a click in the picker does
        assert v.entry.name == "000002" and {m.name for m in v.content.meshes} == {o.name for o in ds[2].scene.objects}
        names = [n for n in v.server.scene._handle_from_node_name if n.startswith("/objects/")]
        assert sorted(names) == sorted(f"/objects/{o.name}" for o in ds[2].scene.objects)  # the old scene's nodes are gone
    finally:
        v.server.stop()


def test_view_command_exports_a_dataset(dataset_dir, tmp_path):
    import subprocess
    import sys

    run = lambda *a: subprocess.run([sys.executable, "-m", "scenegen.app.cli", "view", *map(str, a)], capture_output=True, text=True)  # noqa: E731
    r = run(dataset_dir, "--export", tmp_path / "pages")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "pages").iterdir()) == ["000000.html", "000001.html", "000002.html"]
    r = run(dataset_dir, "--scene", "1", "--export", tmp_path / "one.html")
    assert r.returncode == 0, r.stderr
    assert "000001" in (tmp_path / "one.html").read_text(encoding="utf-8")[-3000:]  # the legend names the scene
    r = run(dataset_dir, "--scene", "9", "--export", tmp_path / "none.html")
    assert r.returncode == 2 and "no scene '9'" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "none.html").exists()
    r = run(tmp_path / "pages", "--export", tmp_path / "x.html")  # a folder that is no dataset
    assert r.returncode == 2 and "neither a dataset" in r.stderr, r.stderr
