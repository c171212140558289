"""The viser web viewer: scene meshes, batched grasp markers by label, point clouds and camera frustums.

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

from viewer.content import LABEL_COLORS, LABELS, ViewContent

__all__ = ["ViewerOptions", "Viewer", "export_html"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ViewerOptions:
    """Viewer settings.

    Attributes:
        host: address to bind (127.0.0.1 by default: only this machine can connect).
        port: TCP port (0: a free one).
        max_grasps: grasps drawn per group at first (the slider changes it).
        environment_map: viser's HDRI lighting (off for software WebGL, where it is slow).
        shadows: shadows of the default lights.
        gripper: the gripper whose marker draws each grasp (default: the Panda).
    """

    host: str = "127.0.0.1"
    port: int = 8080
    max_grasps: int = 200
    environment_map: bool = True
    shadows: bool = True
    gripper: object = None


def _wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(R).as_quat()  # x, y, z, w
    return q[..., [3, 0, 1, 2]]


@dataclass
class _State:
    objects: dict[str, bool] = field(default_factory=dict)
    labels: dict[str, bool] = field(default_factory=lambda: {k: True for k in LABELS})
    max_grasps: int = 200
    show_clouds: bool = True
    show_cameras: bool = True


class Viewer:
    """A viser server showing one :class:`ViewContent`.

    Args:
        content: what to show.
        options: host, port, rendering settings.
        server: an existing ``viser.ViserServer`` (for export), else one is started.
    """

    def __init__(self, content: ViewContent, options: ViewerOptions = ViewerOptions(), *, server=None) -> None:
        import viser

        from labels import panda

        self.content = content
        self.options = options
        if server is None:
            _check_port_free(options.host, options.port)
        self.server = server or viser.ViserServer(host=options.host, port=options.port, verbose=False)
        self.state = _State(objects={g.object_name: True for g in content.grasps}, max_grasps=options.max_grasps)
        self._marker = (options.gripper or panda()).marker_mesh(radius=0.0015, sections=5)
        self._grasp_nodes: dict[tuple[str, str], tuple[object, np.ndarray]] = {}
        self._lock = threading.Lock()
        self.last_click: dict | None = None
        s = self.server.scene
        s.set_up_direction("+z")
        s.configure_environment_map("city" if options.environment_map else None)
        s.configure_default_lights(enabled=True, cast_shadow=options.shadows)
        for m in content.meshes:
            s.add_mesh_simple(
                f"/objects/{m.name}",
                np.asarray(m.mesh.vertices, dtype=np.float32),
                np.asarray(m.mesh.faces, dtype=np.uint32),
                color=m.color,
                wxyz=_wxyz(m.T_world_object[:3, :3]),
                position=m.T_world_object[:3, 3],
                cast_shadow=options.shadows,
                receive_shadow=options.shadows,
            )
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
        self._frame_camera()
        self._build_gui()
        self.redraw()

    def _frame_camera(self) -> None:
        """Start the browser camera looking at the placed objects (or everything) from above and aside."""
        placed = self.content.meshes[1:] or self.content.meshes
        pts = np.concatenate([m.mesh.bounds @ m.T_world_object[:3, :3].T + m.T_world_object[:3, 3] for m in placed])
        centre = (pts.min(axis=0) + pts.max(axis=0)) / 2
        radius = max(float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))), 0.2)
        cam = self.server.initial_camera
        cam.look_at = tuple(centre)
        cam.position = tuple(centre + radius * np.array([1.0, -1.0, 1.0]))

    @property
    def url(self) -> str:
        """The address to open in a browser."""
        return f"http://{self.options.host}:{self.server.get_port()}"

    def _build_gui(self) -> None:
        g = self.server.gui
        g.add_markdown(f"**{self.content.title}**")
        self.info = g.add_markdown("Click a grasp to see its label and metrics.")
        if self.content.grasps:
            names = ["all"] + [grp.object_name for grp in self.content.grasps]
            self.object_dropdown = g.add_dropdown("object", options=names, initial_value="all")
            self.label_boxes = {k: g.add_checkbox(k, initial_value=True) for k in LABELS}
            most = max(len(grp.transforms) for grp in self.content.grasps)
            self.slider = g.add_slider("grasps", min=0, max=most, step=1, initial_value=min(self.state.max_grasps, most))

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

        if self.content.views:
            self.cloud_box = g.add_checkbox("point clouds", initial_value=True)
            self.camera_box = g.add_checkbox("cameras", initial_value=True)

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

    def redraw(self) -> None:
        """Replace the grasp marker nodes by the current filters: one batched node per (object, label)."""
        with self._lock:
            for handle, _ in self._grasp_nodes.values():
                handle.remove()
            self._grasp_nodes = {}
            V = np.asarray(self._marker.vertices, dtype=np.float32)
            F = np.asarray(self._marker.faces, dtype=np.uint32)
            for grp in self.content.grasps:
                if not self.state.objects.get(grp.object_name, True):
                    continue
                shown = np.arange(len(grp.transforms))[: self.state.max_grasps]
                for label in LABELS:
                    if not self.state.labels[label]:
                        continue
                    idx = shown[grp.labels[shown] == label]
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
    recording to the client's playback mode through a blob URL.
    """
    import base64
    import contextlib
    import dataclasses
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
            Viewer(content, dataclasses.replace(options, host="127.0.0.1", port=0), server=server)
            data = serializer.serialize()
        finally:
            server.stop()
    client = (importlib.resources.files("viser") / "client" / "build" / "index.html").read_text(encoding="utf-8")
    boot = (
        "<script>(function(){if(new URLSearchParams(location.search).get('playbackPath'))return;"
        f"var b=atob('{base64.b64encode(data).decode()}');var u=new Uint8Array(b.length);"
        "for(var i=0;i<b.length;i++)u[i]=b.charCodeAt(i);"
        "var url=URL.createObjectURL(new Blob([u],{type:'application/octet-stream'}));"
        "history.replaceState(null,'','?playbackPath='+encodeURIComponent(url));})();</script>"
    )
    html = client.replace("<head>", "<head>" + boot, 1)
    path = Path(path)
    with atomic_output(path) as tmp:
        tmp.write_text(html, encoding="utf-8")
    return path
