"""The view file format: one rendered view's arrays and images, and the instance ids they use.

Instance ids in masks and point clouds: 0 is background; scene object k (in ``Scene.objects`` order,
support first) has id ``k + 1``, so the support is id 1.

Files per view ``view_NNN`` (see ``docs/formats.md``): ``.npz`` with the arrays, ``_depth.png`` (16-bit
millimetres) and ``_mask.png`` (ids as colours, for people to look at). Since format version 2 the ``.npz``
holds no point cloud: :func:`read_view` back-projects it from the depth image, bit for bit the renderer's
(``render.backproject``), so the files are about a twelfth of the size and four times faster to write.
"""

from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path

import numpy as np

from labels import atomic_output
from scenegen.errors import ViewFileError
from scenegen.scene import Scene

__all__ = ["SUPPORT_ID", "VIEW_FORMAT_VERSION", "instance_ids", "mask_palette", "write_view", "read_view"]

SUPPORT_ID = 1
#: 2 since the nineteenth session: ``points_world`` and ``point_ids`` are derived on reading, not stored
VIEW_FORMAT_VERSION = 2


def instance_ids(scene: Scene) -> dict[str, int]:
    """Object name -> instance id (support 1, then the placed objects in order)."""
    return {o.name: k + 1 for k, o in enumerate(scene.objects)}


def mask_palette(n: int) -> np.ndarray:
    """``(n, 3)`` uint8 distinct colours; entry 0 (background) black."""
    rng = np.random.default_rng(12345)  # a fixed palette, not a random choice of the pipeline
    colors = rng.integers(64, 256, size=(max(n, 1), 3)).astype(np.uint8)
    colors[0] = 0
    return colors


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An ``.npz`` (as ``np.load`` reads it) with fixed zip timestamps, so equal arrays give equal bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            data = io.BytesIO()
            np.lib.format.write_array(data, np.ascontiguousarray(arr), allow_pickle=False)
            z.writestr(info, data.getvalue(), compresslevel=1)
    return buf.getvalue()


def _png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    # zlib level 1, as the .npz: the same pixels, encoded about twice as fast, in files about 1.6 times larger
    # (12 KB against 7 KB for a demo view's; its .npz is about 0.5 MB)
    pixels = image if image.dtype == np.uint16 else image.astype(np.uint8)
    Image.fromarray(pixels).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def write_view(out_dir: str | os.PathLike[str], index: int, obs, *, palette: np.ndarray | None = None) -> Path:
    """Write one view's files atomically; returns the ``.npz`` path."""
    out = Path(out_dir)
    stem = f"view_{index:03d}"
    arrays = {
        "format_version": np.array(VIEW_FORMAT_VERSION, dtype=np.int32),
        "depth": obs.depth.astype(np.float32),
        "mask": obs.mask.astype(np.int32),
        "K": obs.camera.K,
        "T_world_camera": obs.camera.T_world_camera,
        "z_range": np.array([obs.camera.z_near, obs.camera.z_far]),
    }
    if obs.rgb is not None:
        arrays["rgb"] = obs.rgb
    palette = mask_palette(int(obs.mask.max()) + 1) if palette is None else palette
    depth_mm = np.clip(np.round(obs.depth * 1000.0), 0, 65535).astype(np.uint16)
    files = {
        out / f"{stem}.npz": _npz_bytes(arrays),
        out / f"{stem}_depth.png": _png_bytes(depth_mm),
        # np.take with clipped indices: palette[np.clip(mask, 0, n - 1)], in a quarter of the time
        out / f"{stem}_mask.png": _png_bytes(np.take(palette, obs.mask, axis=0, mode="clip")),
    }
    for path, data in files.items():
        with atomic_output(path) as tmp:
            tmp.write_bytes(data)
    return out / f"{stem}.npz"


def read_view(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Read a view ``.npz``: ``depth (H, W)``, ``mask (H, W)``, ``K (3, 3)``, ``T_world_camera (4, 4)``, ``z_range
    (2,)``, ``points_world (N, 3)`` float32 and ``point_ids (N,)`` int32 of the ``N`` pixels with depth, row-major
    (and ``rgb (H, W, 3)``). Files of format version 2 hold no cloud: it is back-projected here from the depth
    image, the same values as the renderer's."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise ViewFileError(f"{path}: not a readable view file ({e})") from None
    version = int(np.asarray(data["format_version"]).reshape(-1)[0]) if "format_version" in data else 0
    if version > VIEW_FORMAT_VERSION:
        raise ViewFileError(f"{path}: view format version {version} is newer than this reader ({VIEW_FORMAT_VERSION})")
    need = {"depth", "mask", "K", "T_world_camera"} | ({"points_world", "point_ids"} if version < 2 else set())
    missing = need - set(data)
    if missing:
        raise ViewFileError(f"{path}: missing arrays {sorted(missing)}")
    if "points_world" not in data or "point_ids" not in data:
        data["points_world"], data["point_ids"] = _cloud(path, data)
    return data


def _cloud(path: Path, data: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 3)`` float32 world points and ``(N,)`` int32 ids of a view's pixels with depth, as rendered."""
    from render.camera import Camera
    from render.pointcloud import backproject

    depth, mask, K = data["depth"], data["mask"], np.asarray(data["K"], dtype=np.float64)
    if depth.ndim != 2 or mask.shape != depth.shape or K.shape != (3, 3) or np.shape(data["T_world_camera"]) != (4, 4):
        raise ViewFileError(
            f"{path}: inconsistent view arrays (depth {depth.shape}, mask {mask.shape}, K {K.shape}, "
            f"T_world_camera {np.shape(data['T_world_camera'])})"
        )
    z_range = np.asarray(data.get("z_range", [0.05, 10.0]), dtype=np.float64).reshape(-1)
    try:
        camera = Camera(
            fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
            width=depth.shape[1], height=depth.shape[0], z_near=float(z_range[0]), z_far=float(z_range[1]),
            T_world_camera=np.asarray(data["T_world_camera"], dtype=np.float64),
        )
    except (ValueError, IndexError) as e:
        raise ViewFileError(f"{path}: not a valid camera ({e})") from None
    points, idx = backproject(depth.astype(np.float32, copy=False), camera, world=True)
    return points, mask.reshape(-1)[idx].astype(np.int32, copy=False)
