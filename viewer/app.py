"""The viser web viewer: scene meshes, batched grasp markers by label, a legend, point clouds and camera
frustums; a scene picker for datasets.

Grasps are drawn as one batched mesh node per (object, label) group, never one node per grasp.
"""

from __future__ import annotations

from collections.abc import Callable

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viewer.content import DETAILED_SCENES, LABEL_COLORS, LABELS, GraspGroup, ViewCatalog, ViewContent

__all__ = ["ViewerOptions", "Viewer", "export_html", "export_pages", "spread_subset"]

log = logging.getLogger(__name__)

#: Labels drawn when a viewer opens: the collision-free grasps ("collided" is one click away).
DEFAULT_LABELS = ("success", "failure", "unknown")
#: The picker lists at most this many scenes of a dataset (``--scene`` opens any): those with details.
MAX_PICKER = DETAILED_SCENES


@dataclass(frozen=True)
class ViewerOptions:
    """Viewer settings.

    Attributes:
        host: address to bind (127.0.0.1 by default: only this machine can connect).
        port: TCP port (0: a free one).
        max_grasps: grasps drawn per object at first, spread over the object (the slider changes it).
        labels: the label groups drawn at first (the checkboxes change them); "collided" is off by default.
        environment_map: viser's HDRI lighting (off by default: software WebGL draws it slowly, and a page
            opened from a file cannot fetch it).
        shadows: shadows of the default lights (off by default, for the same reason).
        gripper: the gripper whose marker draws each grasp (default: the Panda).
        marker_radius: radius of the marker's tubes (m): thin, so that the object stays visible through them.
    """

    host: str = "127.0.0.1"
    port: int = 8080
    max_grasps: int = 12
    labels: tuple[str, ...] = DEFAULT_LABELS
    environment_map: bool = False
    shadows: bool = False
    gripper: object = None
    marker_radius: float = 0.0008


def _wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()  # x, y, z, w
    return q[..., [3, 0, 1, 2]]


def spread_subset(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` of ``points (M, D)`` spread over them: greedy farthest-point order from the point
    nearest their mean (deterministic). All of them, in order, if ``n >= M``.

    Written by hand (a dozen numpy lines): open3d's ``farthest_point_down_sample`` does the same on 3D clouds,
    but importing open3d would add seconds to the viewer's start.
    """
    m = len(points)
    if n >= m:
        return np.arange(m)
    if n <= 0:
        return np.zeros(0, dtype=np.int64)
    chosen = np.empty(n, dtype=np.int64)
    chosen[0] = int(np.argmin(((points - points.mean(axis=0)) ** 2).sum(axis=1)))
    d = ((points - points[chosen[0]]) ** 2).sum(axis=1)
    for k in range(1, n):
        chosen[k] = int(np.argmax(d))
        d = np.minimum(d, ((points - points[chosen[k]]) ** 2).sum(axis=1))
    return np.sort(chosen)


def _grasp_points(T: np.ndarray) -> np.ndarray:
    """``(N, 6)``: each grasp's centre between the fingertips and its approach axis (scaled by 5 cm), for
    spreading the markers over positions and directions."""
    return np.concatenate([T[:, :3, 3] + 0.1034 * T[:, :3, 2], 0.05 * T[:, :3, 2]], axis=1)


@dataclass
class _State:
    objects: dict[str, bool] = field(default_factory=dict)
    labels: dict[str, bool] = field(default_factory=lambda: {k: k in DEFAULT_LABELS for k in LABELS})
    max_grasps: int = 12
    show_clouds: bool = True
    show_cameras: bool = True


def frame_camera(content: ViewContent, fov: float, *, fill: float = 0.85, aspect: float = 4 / 3) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and look-at point (world, m) that frame the objects on the support (all meshes when
    there is no support), seen from above and aside: the nearest camera on that line from which every vertex
    lies within ``fill`` of the half-height and half-width of a view of vertical field of view ``fov`` (rad)
    and width / height ``aspect`` or wider."""
    placed = [m for m in content.meshes if not m.is_support] or content.meshes
    pts = np.concatenate([np.asarray(m.mesh.vertices) @ m.T_world_object[:3, :3].T + m.T_world_object[:3, 3] for m in placed])
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
    back = np.array([1.0, -1.0, 1.1]) / np.linalg.norm([1.0, -1.0, 1.1])  # from the objects towards the camera
    right = np.cross(back, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, back)
    rel = pts - centre
    t = np.tan(fov / 2) * fill
    # a vertex at depth (distance - rel.back) in front of the camera is in view if |rel.up| <= t * depth
    need = rel @ back + np.maximum(np.abs(rel @ up) / t, np.abs(rel @ right) / (t * aspect))
    distance = max(float(need.max()), 0.1)
    return centre + distance * back, centre


class Viewer:
    """A viser server showing one :class:`ViewContent`, or a dataset's scenes with a picker.

    Args:
        source: what to show: one :class:`ViewContent`, or a :class:`ViewCatalog` (a dataset: a scene picker).
        options: host, port, rendering settings.
        server: an existing ``viser.ViserServer`` (for export), else one is started.
        start: the catalog entry shown first.
    """

    def __init__(self, source: ViewContent | ViewCatalog, options: ViewerOptions = ViewerOptions(), *, server=None, start: int = 0) -> None:
        import viser

        from labels import panda

        self.catalog = source if isinstance(source, ViewCatalog) else None
        self.options = options
        if server is None:
            _check_port_free(options.host, options.port)
        self.server = server or viser.ViserServer(host=options.host, port=options.port, verbose=False)
        self._marker = (options.gripper or panda()).marker_mesh(radius=options.marker_radius, sections=5)
        self._lock = threading.RLock()
        self._grasp_nodes: dict[tuple[str, str], tuple[object, np.ndarray]] = {}
        self._scene_nodes: list = []
        self._scene_gui: list = []
        self.last_click: dict | None = None
        self.counts: dict[str, tuple[int, int]] = {}
        s = self.server.scene
        s.set_up_direction("+z")
        s.configure_environment_map("city" if options.environment_map else None)
        s.configure_default_lights(enabled=True, cast_shadow=options.shadows)
        # a sky/ground fill, so that the sides away from the default lights keep their colour (no black faces)
        s.add_light_hemisphere("/lights/fill", sky_color=(255, 255, 255), ground_color=(110, 105, 100), intensity=1.6)
        g = self.server.gui
        self.legend = g.add_html("", order=0)
        self.title = g.add_markdown("", order=1)
        self.picker = None
        if self.catalog is not None and len(self.catalog.entries) > 1:
            entries = self.catalog.entries
            if len(entries) > MAX_PICKER:
                log.info("%s: the picker lists the first %d of %d scenes (--scene opens any)", self.catalog.title, MAX_PICKER, len(entries))
            listed = sorted(set(range(min(len(entries), MAX_PICKER))) | {start})
            self._captions = {entries[k].caption: k for k in listed}
            self.picker = g.add_dropdown("scene", options=list(self._captions), initial_value=entries[start].caption, order=2)

            @self.picker.on_update
            def _(_) -> None:
                self.show(self._captions[self.picker.value])

        self.info = g.add_markdown("Click a grasp to see its label and metrics.", order=100)
        if self.catalog is not None:
            self.show(start)
        else:
            self._show_content(source)

    # ----- one scene -----

    def show(self, k: int) -> None:
        """Show catalog entry ``k`` (the picker calls this)."""
        self._show_content(self.catalog.load(k), entry=self.catalog.entries[k])

    def _show_content(self, content: ViewContent, entry=None) -> None:
        with self._lock:
            for h in self._scene_nodes + self._scene_gui:
                h.remove()
            for h, _ in self._grasp_nodes.values():
                h.remove()
            self._scene_nodes, self._scene_gui, self._grasp_nodes = [], [], {}
            self.content = content
            self.entry = entry
            labels = {k: k in self.options.labels for k in LABELS}
            self.state = _State(objects={grp.object_name: True for grp in content.grasps}, labels=labels, max_grasps=self.options.max_grasps)
            self._add_meshes(content)
            self._aim_camera(content)
            self._build_scene_gui(content)
            self.title.content = f"**{content.title}**"
            self.info.content = "Click a grasp to see its label and metrics."
            self.redraw()

    def _add_meshes(self, content: ViewContent) -> None:
        s = self.server.scene
        for m in content.meshes:
            self._scene_nodes.append(s.add_mesh_simple(
                f"/objects/{m.name}",
                np.asarray(m.mesh.vertices, dtype=np.float32),
                np.asarray(m.mesh.faces, dtype=np.uint32),
                color=m.color,
                wxyz=_wxyz(m.T_world_object[:3, :3]),
                position=m.T_world_object[:3, 3],
                side="double",
                cast_shadow=self.options.shadows,
                receive_shadow=self.options.shadows,
            ))
        self._clouds, self._frustums = [], []
        for v in content.views:
            pts = v.points_world[:: max(1, len(v.points_world) // 20000)]
            self._clouds.append(s.add_point_cloud(f"/views/{v.name}/cloud", pts, (0, 170, 170), point_size=0.002))
            fov = 2 * np.arctan(v.height / (2 * v.K[1, 1]))
            d = v.depth
            img = (255 * (1 - np.clip(d / max(float(d.max()), 1e-6), 0, 1)) * (d > 0)).astype(np.uint8)
            T = v.T_world_camera  # viser frustums use OpenCV camera axes too
            self._frustums.append(
                s.add_camera_frustum(
                    f"/views/{v.name}/camera", fov=float(fov), aspect=v.width / v.height, scale=0.08,
                    image=np.repeat(img[:, :, None], 3, axis=2), wxyz=_wxyz(T[:3, :3]), position=T[:3, 3],
                )
            )
        self._scene_nodes += self._clouds + self._frustums

    def _aim_camera(self, content: ViewContent) -> None:
        """The initial camera (and every connected browser's) on the objects on the support."""
        cam = self.server.initial_camera
        self.camera_position, self.camera_look_at = frame_camera(content, float(cam.fov))
        cam.look_at = tuple(self.camera_look_at)
        cam.position = tuple(self.camera_position)
        for client in self.server.get_clients().values():
            client.camera.look_at = tuple(self.camera_look_at)
            client.camera.position = tuple(self.camera_position)

    @property
    def url(self) -> str:
        """The address to open in a browser."""
        return f"http://{self.options.host}:{self.server.get_port()}"

    def _build_scene_gui(self, content: ViewContent) -> None:
        g = self.server.gui
        if content.grasps:
            names = ["all"] + [grp.object_name for grp in content.grasps]
            self.object_dropdown = g.add_dropdown("object", options=names, initial_value="all", order=10)
            self.label_boxes = {k: g.add_checkbox(k, initial_value=self.state.labels[k], order=11 + i) for i, k in enumerate(LABELS)}
            most = max(len(grp.transforms) for grp in content.grasps)
            self.slider = g.add_slider("grasps per object", min=0, max=most, step=1, initial_value=min(self.state.max_grasps, most), order=20)
            self._scene_gui += [self.object_dropdown, *self.label_boxes.values(), self.slider]

            @self.object_dropdown.on_update
            def _(_) -> None:
                sel = self.object_dropdown.value
                self.state.objects = {k: sel in ("all", k) for k in self.state.objects}
                self.redraw()

            for k, box in self.label_boxes.items():
                box.on_update(lambda _, k=k, box=box: self._set_label(k, box.value))

            @self.slider.on_update
            def _(_) -> None:
                self.state.max_grasps = int(self.slider.value)
                self.redraw()

        if content.views:
            self.cloud_box = g.add_checkbox("point clouds", initial_value=True, order=30)
            self.camera_box = g.add_checkbox("cameras", initial_value=True, order=31)
            self._scene_gui += [self.cloud_box, self.camera_box]

            @self.cloud_box.on_update
            def _(_) -> None:
                for h in self._clouds:
                    h.visible = self.cloud_box.value

            @self.camera_box.on_update
            def _(_) -> None:
                for h in self._frustums:
                    h.visible = self.camera_box.value

    def _set_label(self, label: str, value: bool) -> None:
        self.state.labels[label] = bool(value)
        self.redraw()

    def shown(self, grp: GraspGroup) -> np.ndarray:
        """Indices of ``grp``'s grasps drawn now: of those whose label is ticked, ``max_grasps`` spread over the
        object (:func:`spread_subset`)."""
        if not self.state.objects.get(grp.object_name, True):
            return np.zeros(0, dtype=np.int64)
        ticked = np.flatnonzero(np.isin(grp.labels, [k for k, on in self.state.labels.items() if on]))
        return ticked[spread_subset(_grasp_points(grp.transforms[ticked]), self.state.max_grasps)]

    def redraw(self) -> None:
        """Replace the grasp marker nodes by the current filters (one batched node per (object, label)) and
        update the legend."""
        with self._lock:
            for handle, _ in self._grasp_nodes.values():
                handle.remove()
            self._grasp_nodes = {}
            V = np.asarray(self._marker.vertices, dtype=np.float32)
            F = np.asarray(self._marker.faces, dtype=np.uint32)
            counts = {k: [0, 0] for k in LABELS}
            for grp in self.content.grasps:
                shown = self.shown(grp)
                for label in LABELS:
                    counts[label][1] += int((grp.labels == label).sum())
                    idx = shown[grp.labels[shown] == label]
                    counts[label][0] += len(idx)
                    if len(idx) == 0:
                        continue
                    T = grp.transforms[idx]
                    h = self.server.scene.add_batched_meshes_simple(
                        f"/grasps/{grp.object_name}/{label}", V, F,
                        batched_wxyzs=_wxyz(T[:, :3, :3]).astype(np.float32),
                        batched_positions=T[:, :3, 3].astype(np.float32),
                        batched_colors=LABEL_COLORS[label], cast_shadow=False, receive_shadow=False, lod="off",
                    )
                    h.on_click(lambda ev, grp=grp, idx=idx, T=T: self._clicked(ev, grp, idx, T))
                    self._grasp_nodes[(grp.object_name, label)] = (h, idx)
            self.counts = {k: (v[0], v[1]) for k, v in counts.items()}
            self.legend.content = self.legend_html()

    def legend_html(self) -> str:
        """The legend: a swatch per label present, its name, and how many of its grasps are drawn of all."""
        rows = []
        for label in LABELS:
            shown, total = self.counts.get(label, (0, 0))
            if total == 0:
                continue
            r, g, b = LABEL_COLORS[label]
            rows.append(
                f'<div style="display:flex;align-items:center;gap:6px;margin:2px 0">'
                f'<span style="display:inline-block;width:14px;height:14px;border-radius:3px;background:rgb({r},{g},{b})"></span>'
                f"<span><b>{label}</b> {shown} shown of {total}</span></div>"
            )
        if not rows:
            rows.append("<div>no grasps</div>")
        return '<div class="scenegen-legend" style="font:13px/1.35 sans-serif;padding:2px 0">' + "".join(rows) + "</div>"

    def _clicked(self, event, grp, idx: np.ndarray, T: np.ndarray) -> None:
        """The grasp nearest to the click ray (marker centre between the fingertips) is reported."""
        o, d = np.asarray(event.ray_origin), np.asarray(event.ray_direction)
        d = d / np.linalg.norm(d)
        centres = T[:, :3, 3] + T[:, :3, 2] * 0.09
        rel = centres - o
        dist = np.linalg.norm(rel - (rel @ d)[:, None] * d, axis=1)
        k = int(np.argmin(dist))
        i = int(idx[k])
        metrics = {name: float(np.asarray(v)[i]) for name, v in grp.metrics.items()}
        self.last_click = {"object": grp.object_name, "index": i, "label": str(grp.labels[i]), "metrics": metrics}
        lines = [f"**{grp.object_name}** grasp {i}: {grp.labels[i]}"] + [f"- {n}: {v:.4g}" for n, v in metrics.items()]
        self.info.content = "\n".join(lines)

    def serve_forever(self, *, on_ready: Callable[[], None] | None = None) -> None:
        """Block until Ctrl-C, then stop the server.

        Args:
            on_ready: called first, inside the Ctrl-C handling (e.g. to print the address), so that an
                interrupt that follows it always stops the server cleanly.
        """
        try:
            if on_ready is not None:
                on_ready()
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            self.server.stop()


def _check_port_free(host: str, port: int) -> None:
    """Raise :class:`viewer.ViewerError` if ``host:port`` cannot be bound (viser would silently take the
    next port instead); port 0 (any free port) always passes."""
    import socket

    from viewer.content import ViewerError

    if port == 0:
        return
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as e:
            raise ViewerError(f"cannot serve on {host}:{port}: {e.strerror or e} (give another --port)") from None


def export_html(content: ViewContent, path: str | Path, *, options: ViewerOptions = ViewerOptions()) -> Path:
    """Write a self-contained HTML page of the view that opens with no server (file:// included).

    The page is viser's single-file client with the scene recording embedded; a small script hands the
    recording to the client's playback mode through a blob URL, with the viewer's framing as the initial
    camera, and the legend is drawn over the page (the recording holds the scene, not the control panel).
    """
    import base64
    import contextlib
    import dataclasses
    import html as html_lib
    import importlib.resources
    import io

    import viser

    from labels import atomic_output

    # a private server on a free port only records the scene: its banner (viser prints one whatever
    # `verbose` says) would name a port nobody can use, so it goes nowhere
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            serializer = server.get_scene_serializer()
            v = Viewer(content, dataclasses.replace(options, host="127.0.0.1", port=0), server=server)
            data = serializer.serialize()
        finally:
            server.stop()
    client = (importlib.resources.files("viser") / "client" / "build" / "index.html").read_text(encoding="utf-8")
    vec = lambda x: ",".join(f"{float(c):.5f}" for c in x)  # noqa: E731
    camera = f"&initialCameraPosition={vec(v.camera_position)}&initialCameraLookAt={vec(v.camera_look_at)}&initialCameraUp=0,0,1"
    boot = (
        "<script>(function(){if(new URLSearchParams(location.search).get('playbackPath'))return;"
        f"var b=atob('{base64.b64encode(data).decode()}');var u=new Uint8Array(b.length);"
        "for(var i=0;i<b.length;i++)u[i]=b.charCodeAt(i);"
        "var url=URL.createObjectURL(new Blob([u],{type:'application/octet-stream'}));"
        f"history.replaceState(null,'','?playbackPath='+encodeURIComponent(url)+'{camera}');}})();</script>"
    )
    legend = (
        '<div id="scenegen-legend" style="position:fixed;left:12px;bottom:12px;z-index:10000;background:rgba(255,255,255,0.92);'
        'border:1px solid #ccc;border-radius:6px;padding:6px 10px;pointer-events:none">'
        f'<div style="font:bold 13px sans-serif;margin-bottom:2px">{html_lib.escape(content.title)}</div>{v.legend_html()}</div>'
    )
    page = client.replace("<head>", "<head>" + boot, 1).replace("</body>", legend + "</body>", 1)
    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return path


def export_pages(catalog: ViewCatalog, folder: str | Path, *, options: ViewerOptions = ViewerOptions(), progress=None) -> list[Path]:
    """One page per catalog entry (:func:`export_html`), ``folder/<entry name>.html``; the folder is made.

    Args:
        progress: called with each page's path once it is written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k, e in enumerate(catalog.entries):
        out.append(export_html(catalog.load(k), folder / f"{Path(e.name).stem}.html", options=options))
        if progress is not None:
            progress(out[-1])
    return out
