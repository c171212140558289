"""Offscreen rendering with pyrender on EGL: metric depth and instance masks from one pass.

One :class:`Renderer` holds one GL context and one pyrender scene for a set of posed meshes and renders
any number of cameras with it. One pass gives ids and depth: pyrender's segmentation shader (flat
per-instance colours) with its GL state and draw order, issued by :meth:`Renderer._draw_ids` without
pyrender's per-primitive Python work. :meth:`Renderer.render_many` issues each view's pass before turning
the previous view's buffers into an :class:`Observation`, so the rasteriser works meanwhile; with Mesa's GL
thread (:data:`GLTHREAD_ENV`, on by default) and the draws issued through ctypes (:class:`_DrawCalls`), llvmpipe's
vertex work runs on that thread meanwhile too. pyrender renders into a 4x multisampled framebuffer, whose resolve
blends colours and picks depth samples off the pixel centre at silhouettes; :class:`_SingleSampleRenderer`
allocates the same framebuffer with one sample and a 32-bit float depth buffer instead, so ids are exact
and depth is the pixel-centre depth.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import trimesh

from render.camera import Camera
from render.pointcloud import backproject_pixels

__all__ = ["RenderItem", "Observation", "Renderer", "RenderError", "encode_ids", "decode_ids"]

log = logging.getLogger(__name__)


#: ``GL_MESA_pack_invert``'s pixel-store parameter: glReadPixels returns the rows top first.
_GL_PACK_INVERT_MESA = 0x8758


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
        point_ids: ``(N,)`` int32 instance id of each pixel with depth (row-major).
        pixel_index: ``(N,)`` int64 row-major pixel index of each of them.
        rgb: ``(H, W, 3)`` uint8 colour image, if asked for.
        points_world: ``(N, 3)`` float32 those pixels back-projected, world frame: computed on first access
            (:func:`render.backproject_pixels`) and kept, so that a caller who needs no cloud (view files store
            none) does not pay for it.
    """

    camera: Camera
    depth: np.ndarray
    mask: np.ndarray
    point_ids: np.ndarray
    pixel_index: np.ndarray
    rgb: np.ndarray | None = None

    @functools.cached_property
    def points_world(self) -> np.ndarray:
        return backproject_pixels(self.pixel_index, self.depth.reshape(-1)[self.pixel_index], self.camera, world=True)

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


#: Mesa's driconf option that runs a context's GL calls on a thread of their own (``glthread``), read when the
#: EGL display is initialised. With it, the draws of a view (llvmpipe's vertex shading, clipping and binning,
#: about 250 ns per triangle on the calling thread) proceed while the caller back-projects the previous view.
#: Set to ``false`` in the environment to keep every GL call on the calling thread. Where the renderer sets it
#: itself (while EGL starts, :func:`_mesa_options`), it also sets ``MESA_DEBUG=silent`` (unless set), since
#: Mesa otherwise prints a notice on standard error that an option came from the environment.
GLTHREAD_ENV = "mesa_glthread"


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


@contextlib.contextmanager
def _mesa_options():
    """Mesa's GL thread asked for while EGL starts (Mesa reads its options then), unless the environment says;
    the environment is restored afterwards, so that child processes (dataset workers) do not inherit it."""
    added = {}  # nothing where the user set it: their own setting, and Mesa's notice about it
    if GLTHREAD_ENV not in os.environ:
        added = {GLTHREAD_ENV: "true", **({} if "MESA_DEBUG" in os.environ else {"MESA_DEBUG": "silent"})}
    os.environ.update(added)
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _gl_address(name: str) -> int | None:
    """The current platform's address of the GL entry point ``name`` (``eglGetProcAddress``), or None."""
    from OpenGL import platform  # pyrender's EGL set-up may replace the module's PLATFORM: look it up now

    return platform.PLATFORM.getExtensionProcedure(name.encode()) or None


class _DrawCalls:
    """The per-primitive GL entry points of the ids pass, called through ctypes without PyOpenGL's wrappers.

    PyOpenGL follows its calls with ``glGetError``, which waits for a GL thread (Mesa's ``glthread``) to
    finish everything queued before it; these calls queue instead, so a view's draws run while the caller
    works. The next PyOpenGL call still reports any error they raised (GL keeps its error flag). Where the
    platform gives no address for one of them, PyOpenGL's own functions are used.
    """

    _NAMES = {
        "glUseProgram": (None, ctypes.c_uint),
        "glUniformMatrix4fv": (None, ctypes.c_int, ctypes.c_int, ctypes.c_ubyte, ctypes.c_void_p),
        "glUniform3fv": (None, ctypes.c_int, ctypes.c_int, ctypes.c_void_p),
        "glBindVertexArray": (None, ctypes.c_uint),
        "glDrawArraysInstanced": (None, ctypes.c_uint, ctypes.c_int, ctypes.c_int, ctypes.c_int),
        "glDrawElementsInstanced": (None, ctypes.c_uint, ctypes.c_int, ctypes.c_uint, ctypes.c_void_p, ctypes.c_int),
        "glFlush": (None,),
    }

    def __init__(self) -> None:
        from OpenGL import GL

        self.raw = True
        for name, (res, *args) in self._NAMES.items():
            address = _gl_address(name)
            if not address:
                self.raw = False
                break
            setattr(self, name, ctypes.CFUNCTYPE(res, *args)(address))
        if not self.raw:  # PyOpenGL's, taking arrays where the raw ones take pointers (see pointer)
            for name in self._NAMES:
                setattr(self, name, getattr(GL, name))

    def pointer(self, a: np.ndarray):
        """What the uniform calls take for the C-contiguous float32 array ``a``."""
        return a.ctypes.data if self.raw else a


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

    #: at most this many meshes stay uploaded between :meth:`set_items` calls (those of the current items
    #: always do); beyond it the ones not drawn now are released
    KEEP_MESHES = 64

    def __init__(self, items, *, width: int = 640, height: int = 480) -> None:
        items = self._check_items(items)
        pyrender, egl = _pyrender()
        self._pyrender = pyrender
        self._scene = pyrender.Scene(bg_color=[0, 0, 0, 0], ambient_light=[0.35, 0.35, 0.35])
        self._light = self._scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=3.0), pose=np.eye(4))
        self._cam_node = self._scene.add(pyrender.IntrinsicsCamera(1, 1, 1, 1, 0.05, 10.0), pose=np.eye(4))
        #: one mesh node per (mesh, content, k-th use in one set of items) drawn so far: (the trimesh, kept so
        #: that its id is not reused; node)
        self._nodes: dict[tuple, tuple[trimesh.Trimesh, object]] = {}
        self._place(items)
        self._renderer = None
        #: whether this renderer asked for Mesa's GL thread (:data:`GLTHREAD_ENV`)
        self.gl_thread = os.environ.get(GLTHREAD_ENV, "true").lower() not in ("false", "0", "no", "off")
        try:
            with _mesa_options():
                device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
                self._platform = egl.EGLPlatform(width, height, device=device)
                self._platform.init_context()
            self._platform.make_current()
            self._renderer = _single_sample_renderer_class(pyrender)(width, height)
            self._gl = _DrawCalls()
            from OpenGL import GL

            n = GL.glGetIntegerv(GL.GL_NUM_EXTENSIONS)
            self._pack_invert = any(GL.glGetStringi(GL.GL_EXTENSIONS, i) == b"GL_MESA_pack_invert" for i in range(n))
            self._passes = 0  # passes drawn: render_many sees whether another call drew while it waited
            self._prepare_ids_pass()
        except Exception as e:
            platform = getattr(self, "_platform", None)
            if platform is not None:
                platform._egl_display = None  # never terminate the display shared with other renderers
            raise RenderError(
                f"cannot create an EGL context ({e.__class__.__name__}: {e}); "
                "install the Debian packages libegl1 and libgl1-mesa-dri"
            ) from None

    @staticmethod
    def _check_items(items) -> list[RenderItem]:
        if hasattr(items, "objects"):  # a scene-like record: objects with .asset.mesh and .T_world_object
            items = [RenderItem(o.asset.mesh, o.T_world_object, k + 1) for k, o in enumerate(items.objects)]
        items = list(items)
        if not items:
            raise ValueError("nothing to render: the scene is empty")
        ids = [int(it.instance_id) for it in items]
        if min(ids) < 1 or len(set(ids)) != len(ids) or max(ids) >= 2**24:
            raise ValueError(f"instance ids must be unique and in [1, 2^24), got {ids}")
        return items

    def set_items(self, items) -> None:
        """Render ``items`` from now on (the same arguments as the constructor's), in this renderer's context.

        The context, its compiled programs and framebuffer stay, and so does every mesh uploaded before
        (up to :data:`KEEP_MESHES`): a mesh object drawn again, in any colour, is not uploaded again (one changed
        in place is). The observations are the same as a new renderer's of ``items``. A dataset worker renders every scene this way.

        Raises:
            ValueError: no items, or duplicate / non-positive ids. RenderError: the renderer is closed.
        """
        if self._renderer is None:
            raise RenderError("the renderer is closed")
        items = self._check_items(items)
        self._place(items)
        self._platform.make_current()
        self._prepare_ids_pass()

    def _place(self, items: list[RenderItem]) -> None:
        """Show ``items`` in the pyrender scene: the k-th item of a mesh in the k-th node made for that mesh
        (made on first use), at its pose and in its colour; every other node hidden. Nodes beyond
        :data:`KEEP_MESHES` that are not shown are removed (pyrender then frees their buffers)."""
        pyrender, scene = self._pyrender, self._scene
        shown = {}
        uses: dict[tuple, int] = {}
        colors = encode_ids([int(it.instance_id) for it in items])
        for it, c in zip(items, colors):
            # the mesh object and its content's hash (trimesh's, updated when its arrays change in place), then
            # which use of that mesh in these items: one node draws one instance
            mesh_key = (id(it.mesh), hash(it.mesh))
            key = (*mesh_key, uses.get(mesh_key, 0))
            uses[mesh_key] = key[-1] + 1
            entry = self._nodes.get(key)
            if entry is None:
                pm = pyrender.Mesh.from_trimesh(
                    it.mesh,
                    smooth=False,
                    material=pyrender.MetallicRoughnessMaterial(baseColorFactor=[*it.color, 1.0], metallicFactor=0.0),
                )
                pm._bounds = np.asarray(it.mesh.bounds, dtype=np.float64)  # skips pyrender's np.infty path (numpy 2)
                entry = self._nodes[key] = (it.mesh, scene.add(pm, pose=np.asarray(it.T_world_object, dtype=np.float64)))
            else:
                scene.set_pose(entry[1], np.asarray(it.T_world_object, dtype=np.float64))
                for prim in entry[1].mesh.primitives:  # a uniform: drawn in the new colour without an upload
                    prim.material.baseColorFactor = [*it.color, 1.0]
            shown[key] = (entry[1], c)
        for key, (_, node) in list(self._nodes.items()):
            if key not in shown:
                if len(self._nodes) > self.KEEP_MESHES:
                    scene.remove_node(node)
                    del self._nodes[key]
                else:
                    node.mesh.is_visible = False
        for node, _ in shown.values():
            node.mesh.is_visible = True
        self.items = items
        self._seg = {node: c for node, c in shown.values()}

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

    def _prepare_ids_pass(self) -> None:
        """Upload the meshes and compile pyrender's segmentation program now (pyrender would on the first
        render), and keep per mesh node what its draw needs: the primitives' programs, its pose and id colour as
        float32 (what pyrender's uniform calls convert them to)."""
        from OpenGL import GL
        from pyrender.constants import ProgramFlags

        r, flags = self._renderer, self._pyrender.RenderFlags
        r._update_context(self._scene, flags.SEG)
        self._draws = {}
        for node, color in self._seg.items():
            prims = []
            for prim in node.mesh.primitives:
                prog = r._get_primitive_program(prim, flags.SEG | flags.OFFSCREEN, ProgramFlags.USE_MATERIAL)
                loc = {k: GL.glGetUniformLocation(prog._program_id, k) for k in ("V", "P", "M", "color")}
                prims.append((prim, prog, loc))
            pose = np.ascontiguousarray(np.asarray(self._scene.get_pose(node), dtype=np.float64).astype(np.float32))
            self._draws[node] = (prims, pose, np.ascontiguousarray((np.asarray(color) / 255.0).astype(np.float32)))
        self._passes += 1  # the items changed: a view render_many has pending is drawn again

    def _draw_ids(self) -> None:
        """Issue the ids-and-depth pass for the current camera: pyrender's segmentation pass (its shader, GL
        state, back-to-front node order and uniform values), with each program bound and the camera's matrices
        set once instead of per primitive, through :class:`_DrawCalls`. Returns at once; the read waits for the
        GL thread, if any, and the rasteriser."""
        from OpenGL import GL

        r, flags, gl = self._renderer, self._pyrender.RenderFlags, self._gl
        r._configure_forward_pass_viewport(flags.OFFSCREEN)  # framebuffer (resized if needed), viewport, depth test
        GL.glClearColor(0.0, 0.0, 0.0, 1.0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glDisable(GL.GL_MULTISAMPLE)
        GL.glEnable(GL.GL_CULL_FACE)
        GL.glCullFace(GL.GL_BACK)
        GL.glEnable(GL.GL_BLEND)
        GL.glBlendFunc(GL.GL_ONE, GL.GL_ZERO)
        GL.glPolygonMode(GL.GL_FRONT_AND_BACK, GL.GL_FILL)
        GL.glDisable(GL.GL_PROGRAM_POINT_SIZE)
        V, P = r._get_camera_matrices(self._scene)
        # kept alive until the calls below have been queued (a GL thread copies uniform values when queuing)
        V, P = np.ascontiguousarray(V, dtype=np.float32), np.ascontiguousarray(P, dtype=np.float32)
        bound = None
        for node in r._sorted_mesh_nodes(self._scene):
            draw = self._draws.get(node)
            if draw is None or not node.mesh.is_visible:
                continue
            prims, pose, color = draw
            for prim, prog, loc in prims:
                if prog is not bound:
                    gl.glUseProgram(prog._program_id)  # what pyrender's prog._bind() does
                    gl.glUniformMatrix4fv(loc["V"], 1, GL.GL_TRUE, gl.pointer(V))
                    gl.glUniformMatrix4fv(loc["P"], 1, GL.GL_TRUE, gl.pointer(P))
                    bound = prog
                gl.glUniformMatrix4fv(loc["M"], 1, GL.GL_TRUE, gl.pointer(pose))
                gl.glUniform3fv(loc["color"], 1, gl.pointer(color))
                gl.glBindVertexArray(prim._vaid)
                n = 1 if prim.poses is None else len(prim.poses)
                if prim.indices is not None:
                    gl.glDrawElementsInstanced(prim.mode, prim.indices.size, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0), n)
                else:
                    gl.glDrawArraysInstanced(prim.mode, 0, len(prim.positions), n)
        gl.glBindVertexArray(0)
        if bound is not None:
            gl.glUseProgram(0)  # pyrender's prog._unbind()
        gl.glFlush()
        self._passes += 1

    def _read_ids(self) -> tuple[np.ndarray, np.ndarray]:
        """The pass's buffers, waiting for the rasteriser: ``(H, W)`` float32 depth-buffer values and ``(H, W)``
        int32 RGBA words (low 24 bits: the id, :func:`encode_ids`' little-endian order), top row first. The
        one-sample buffers are read directly (pyrender first blits them into a second, identical framebuffer);
        where the driver has ``GL_MESA_pack_invert`` (Mesa's), it returns the rows top first, else the rows
        are flipped here."""
        from OpenGL import GL

        r = self._renderer
        width, height = r._main_fb_dims[0], r._main_fb_dims[1]
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, r._main_fb_ms)
        if self._pack_invert:
            GL.glPixelStorei(_GL_PACK_INVERT_MESA, GL.GL_TRUE)
        try:
            raw = np.frombuffer(GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT), dtype=np.float32)
            words = np.frombuffer(GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE), dtype="<i4")
        finally:
            if self._pack_invert:  # pyrender's own reads (the colour pass) flip the rows themselves
                GL.glPixelStorei(_GL_PACK_INVERT_MESA, GL.GL_FALSE)
        raw, words = raw.reshape(height, width), words.reshape(height, width)
        return (raw, words) if self._pack_invert else (raw[::-1], words[::-1])

    def _observation(self, camera: Camera, raw: np.ndarray, words: np.ndarray, image: np.ndarray | None) -> Observation:
        """Depth and mask from :meth:`_read_ids`' buffers (the points on demand: :attr:`Observation.points_world`).
        Depth is linearised with pyrender's own float32 formula (each step rounded as its expression rounds it),
        on the covered pixels only."""
        h, w = raw.shape
        raw = raw.reshape(-1)
        idx = np.flatnonzero(raw != np.float32(1.0))  # the far plane's value: nothing drawn there
        z = raw[idx] * np.float32(2.0)
        z -= np.float32(1.0)
        z_near, z_far = float(camera.z_near), None if camera.z_far is None else float(camera.z_far)
        if z_far is None:
            np.subtract(np.float32(1.0), z, out=z)
            np.divide(np.float32(2 * z_near), z, out=z)
        else:
            z *= np.float32(z_far - z_near)
            np.subtract(np.float32(z_far + z_near), z, out=z)
            np.divide(np.float32(2.0 * z_near * z_far), z, out=z)
        depth = np.zeros(h * w, dtype=np.float32)
        depth[idx] = z
        ids = (words.reshape(-1)[idx] & 0xFFFFFF).astype(np.int32, copy=False)
        mask = np.zeros(h * w, dtype=np.int32)
        mask[idx] = ids
        return Observation(camera, depth.reshape(h, w), mask.reshape(h, w), ids, idx, image)

    def _rgb(self) -> np.ndarray:
        image, _ = self._renderer.render(self._scene, self._pyrender.RenderFlags.OFFSCREEN)
        return np.ascontiguousarray(image[..., :3])

    def render(self, camera: Camera, *, rgb: bool = False) -> Observation:
        """Render one view: depth and mask from one pass (plus a shaded pass if ``rgb``)."""
        raw, words, image = self._pass(camera, rgb)
        return self._observation(camera, raw, words, image)

    def _pass(self, camera: Camera, rgb: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Draw one view and read its buffers (:meth:`_read_ids`), and its colour image if ``rgb``."""
        if self._renderer is None:
            raise RenderError("the renderer is closed")
        self._draw(camera)
        raw, words = self._read_ids()
        return raw, words, self._rgb() if rgb else None

    def _draw(self, camera: Camera) -> None:
        """Issue ``camera``'s ids-and-depth pass in this renderer's context (the caller may have made another
        context current)."""
        self._platform.make_current()
        self._set_camera(camera)
        self._draw_ids()

    def render_many(self, cameras, *, rgb: bool = False) -> Iterator[Observation]:
        """Render views in turn: the same observations as :meth:`render` of each camera, faster.

        Each view's pass is issued before the previous view's buffers are turned into depth, mask and points
        (and before that observation is handed over), so the rasteriser (llvmpipe's threads, or the GPU) draws
        while this thread works. The caller may render with this renderer between two views (the pending view
        is then drawn again).

        Args:
            cameras: an iterable of :class:`render.Camera`.
            rgb: also a shaded colour image per view.

        Yields:
            one :class:`Observation` per camera, in order.
        """
        if self._renderer is None:
            raise RenderError("the renderer is closed")
        pending = None
        for camera in cameras:
            self._draw(camera)
            drawn = self._passes
            if pending is not None:
                yield self._observation(*pending)
                if self._renderer is None:
                    raise RenderError("the renderer is closed")
                if self._passes != drawn:  # the caller rendered with this renderer meanwhile: draw this view again
                    self._draw(camera)
                else:
                    self._platform.make_current()  # the caller may have made another context current
            raw, words = self._read_ids()
            pending = (camera, raw, words, self._rgb() if rgb else None)
        if pending is not None:
            yield self._observation(*pending)
