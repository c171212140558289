"""Offscreen rendering with pyrender on EGL: metric depth and instance masks from one pass.

One :class:`Renderer` holds one GL context and one pyrender scene for a set of posed meshes and renders
any number of cameras with it. The pass uses pyrender's segmentation mode (flat per-instance colours)
and reads depth from the same pass. pyrender renders into a 4x multisampled framebuffer, whose resolve
blends colours and picks depth samples off the pixel centre at silhouettes; :class:`_SingleSampleRenderer`
allocates the same framebuffer with one sample and a 32-bit float depth buffer instead, so ids are exact
and depth is the pixel-centre depth.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np
import trimesh

from render.camera import Camera
from render.pointcloud import backproject

__all__ = ["RenderItem", "Observation", "Renderer", "RenderError", "encode_ids", "decode_ids"]

log = logging.getLogger(__name__)


class RenderError(RuntimeError):
    """Offscreen rendering is unavailable or failed."""


@dataclass(frozen=True)
class RenderItem:
    """A mesh to render.

    Attributes:
        mesh: in its own frame (m).
        T_world_object: ``(4, 4)`` its pose.
        instance_id: its id in masks (>= 1; 0 is background).
        color: ``(3,)`` RGB in [0, 1] for the optional colour image.
    """

    mesh: trimesh.Trimesh
    T_world_object: np.ndarray
    instance_id: int
    color: tuple[float, float, float] = (0.7, 0.7, 0.7)


@dataclass
class Observation:
    """What one camera sees.

    Attributes:
        camera: the camera.
        depth: ``(H, W)`` float32 depth along the optical axis (m), 0 = no hit.
        mask: ``(H, W)`` int32 instance ids, 0 = background.
        points_world: ``(N, 3)`` float32 back-projected points of the valid pixels, world frame.
        point_ids: ``(N,)`` int32 instance id of each point.
        pixel_index: ``(N,)`` int64 row-major pixel index of each point.
        rgb: ``(H, W, 3)`` uint8 colour image, if asked for.
    """

    camera: Camera
    depth: np.ndarray
    mask: np.ndarray
    points_world: np.ndarray
    point_ids: np.ndarray
    pixel_index: np.ndarray
    rgb: np.ndarray | None = None

    @property
    def points_camera(self) -> np.ndarray:
        """``(N, 3)`` float32 points in the camera frame (OpenCV axes)."""
        T = np.linalg.inv(self.camera.T_world_camera)
        return (self.points_world.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def encode_ids(ids: np.ndarray) -> np.ndarray:
    """``(K,)`` int ids -> ``(K, 3)`` uint8 RGB colours (24-bit little-endian)."""
    ids = np.asarray(ids, dtype=np.int64)
    return np.stack([ids & 255, (ids >> 8) & 255, (ids >> 16) & 255], axis=-1).astype(np.uint8)


def decode_ids(color: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 colours -> ``(H, W)`` int32 ids."""
    c = color.astype(np.int32)
    return c[..., 0] | (c[..., 1] << 8) | (c[..., 2] << 16)


def _pyrender():
    if "OpenGL" in __import__("sys").modules and os.environ.get("PYOPENGL_PLATFORM") != "egl":
        log.warning("OpenGL was imported before render with PYOPENGL_PLATFORM=%s", os.environ.get("PYOPENGL_PLATFORM"))
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import pyrender
        from pyrender.platforms import egl
    except Exception as e:  # ImportError, OSError from ctypes, AttributeError from a missing libEGL
        raise RenderError(
            f"offscreen EGL rendering is unavailable ({e.__class__.__name__}: {e}); "
            "install the Debian packages libegl1 and libgl1-mesa-dri"
        ) from None
    return pyrender, egl


def _single_sample_renderer_class(pyrender):
    import pyrender.renderer as pr
    from OpenGL import GL

    class _SingleSampleRenderer(pr.Renderer):
        """pyrender's renderer with a one-sample colour buffer and a float32 depth buffer."""

        def _configure_main_framebuffer(self):
            multisample, single = pr.glRenderbufferStorageMultisample, pr.glRenderbufferStorage

            def depth32(fmt):
                return GL.GL_DEPTH_COMPONENT32F if fmt == GL.GL_DEPTH_COMPONENT24 else fmt

            pr.glRenderbufferStorageMultisample = lambda target, samples, fmt, w, h: multisample(target, 0, depth32(fmt), w, h)
            pr.glRenderbufferStorage = lambda target, fmt, w, h: single(target, depth32(fmt), w, h)
            try:
                super()._configure_main_framebuffer()
            finally:
                pr.glRenderbufferStorageMultisample, pr.glRenderbufferStorage = multisample, single

        #: set for the segmentation pass: the framebuffer read returns ``(H, W)`` ids, not colours
        ids_pass = False

        def _read_main_framebuffer(self, scene, flags):
            if not self.ids_pass:
                return super()._read_main_framebuffer(scene, flags)
            # The one-sample buffers are read directly (pyrender first blits them into a second framebuffer, an
            # identical copy here). Depth is linearised with pyrender's own float32 formula on the whole image at
            # once (the same values, without its masked copies); the colour is read as RGBA words, whose low
            # 24 bits are the instance id (encode_ids' little-endian order), so decoding is one mask.
            width, height = self._main_fb_dims[0], self._main_fb_dims[1]
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
            raw = np.frombuffer(GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT), dtype=np.float32)
            raw = raw.reshape(height, width)
            cam = scene.main_camera_node.camera
            z_near, z_far = float(cam.znear), None if cam.zfar is None else float(cam.zfar)
            z = raw * np.float32(2.0)  # float32 throughout, each step as pyrender's expression rounds it
            z -= np.float32(1.0)
            if z_far is None:
                np.subtract(np.float32(1.0), z, out=z)
                np.divide(np.float32(2 * z_near), z, out=z)
            else:
                z *= np.float32(z_far - z_near)
                np.subtract(np.float32(z_far + z_near), z, out=z)
                np.divide(np.float32(2.0 * z_near * z_far), z, out=z)
            z[raw == 1.0] = 0.0
            words = np.frombuffer(GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE), dtype="<i4")
            ids = words.reshape(height, width) & 0xFFFFFF
            return ids[::-1].copy(), z[::-1].copy()  # GL's rows run bottom to top

    return _SingleSampleRenderer


class Renderer:
    """Renders depth, instance masks and point clouds of posed meshes, reusing one context for all views.

    Args:
        items: the meshes to render with their poses and instance ids, or a scene-like record (anything
            with ``objects``, each with ``asset.mesh`` and ``T_world_object``; ids ``k + 1`` in order).
        width, height: initial framebuffer size (pixels); cameras of another size resize it.

    Raises:
        RenderError: EGL is unavailable. ValueError: no items, or duplicate / non-positive ids.

    Use as a context manager, or call :meth:`close`, to release the GL resources.
    """

    def __init__(self, items, *, width: int = 640, height: int = 480) -> None:
        if hasattr(items, "objects"):  # a scene-like record: objects with .asset.mesh and .T_world_object
            items = [RenderItem(o.asset.mesh, o.T_world_object, k + 1) for k, o in enumerate(items.objects)]
        items = list(items)
        if not items:
            raise ValueError("nothing to render: the scene is empty")
        ids = [int(it.instance_id) for it in items]
        if min(ids) < 1 or len(set(ids)) != len(ids) or max(ids) >= 2**24:
            raise ValueError(f"instance ids must be unique and in [1, 2^24), got {ids}")
        pyrender, egl = _pyrender()
        self._pyrender = pyrender
        self.items = items
        scene = pyrender.Scene(bg_color=[0, 0, 0, 0], ambient_light=[0.35, 0.35, 0.35])
        seg = {}
        colors = encode_ids(ids)
        for it, c in zip(items, colors):
            pm = pyrender.Mesh.from_trimesh(
                it.mesh,
                smooth=False,
                material=pyrender.MetallicRoughnessMaterial(baseColorFactor=[*it.color, 1.0], metallicFactor=0.0),
            )
            pm._bounds = np.asarray(it.mesh.bounds, dtype=np.float64)  # skips pyrender's np.infty path (numpy 2)
            node = scene.add(pm, pose=np.asarray(it.T_world_object, dtype=np.float64))
            seg[node] = c
        self._light = scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.0), pose=np.eye(4))
        self._cam_node = scene.add(pyrender.IntrinsicsCamera(1, 1, 1, 1, 0.05, 10.0), pose=np.eye(4))
        self._scene = scene
        self._seg = seg
        self._renderer = None
        try:
            device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
            self._platform = egl.EGLPlatform(width, height, device=device)
            self._platform.init_context()
            self._platform.make_current()
            self._renderer = _single_sample_renderer_class(pyrender)(width, height)
        except Exception as e:
            platform = getattr(self, "_platform", None)
            if platform is not None:
                platform._egl_display = None  # never terminate the display shared with other renderers
            raise RenderError(
                f"cannot create an EGL context ({e.__class__.__name__}: {e}); "
                "install the Debian packages libegl1 and libgl1-mesa-dri"
            ) from None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Release the GL context and buffers (idempotent)."""
        if getattr(self, "_renderer", None) is not None:
            from OpenGL import EGL

            p = self._platform
            p.make_current()
            self._renderer.delete()
            self._renderer = None
            # destroy only this context: the EGL display is shared by every renderer of the process, and
            # pyrender's delete_context() would terminate it under the others
            EGL.eglMakeCurrent(p._egl_display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)
            EGL.eglDestroyContext(p._egl_display, p._egl_context)
            p._egl_context = None
            p._egl_display = None  # so that pyrender's Platform.__del__ does not terminate the shared display

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def _set_camera(self, camera: Camera) -> None:
        cam = self._cam_node.camera
        # pyrender's principal point counts from the pixel corner; OpenCV's from the first pixel's centre
        cam.fx, cam.fy, cam.cx, cam.cy = camera.fx, camera.fy, camera.cx + 0.5, camera.cy + 0.5
        cam.znear, cam.zfar = camera.z_near, camera.z_far
        self._scene.set_pose(self._cam_node, camera.T_world_camera_gl)
        self._scene.set_pose(self._light, camera.T_world_camera_gl)
        r = self._renderer
        r.viewport_width, r.viewport_height = camera.width, camera.height

    def render(self, camera: Camera, *, rgb: bool = False) -> Observation:
        """Render one view: depth and mask from one segmentation pass (plus a shaded pass if ``rgb``)."""
        if self._renderer is None:
            raise RenderError("the renderer is closed")
        flags = self._pyrender.RenderFlags
        self._platform.make_current()
        self._set_camera(camera)
        self._renderer.ids_pass = True
        try:
            ids, depth = self._renderer.render(self._scene, flags.SEG | flags.OFFSCREEN, self._seg)
        finally:
            self._renderer.ids_pass = False
        mask = np.where(depth > 0, ids, 0).astype(np.int32)
        image = None
        if rgb:
            image, _ = self._renderer.render(self._scene, flags.OFFSCREEN)
            image = np.ascontiguousarray(image[..., :3])
        points, idx = backproject(depth, camera, world=True)
        return Observation(camera, depth, mask, points, mask.reshape(-1)[idx], idx, image)
