"""The hand-vs-meshes kernel launched from plain arrays: the Warp half of :class:`labels.collide.MeshCollider`.

``MeshCollider`` prepares a hand's pieces and a scene's meshes with trimesh as NumPy arrays (its ``_Hand.arrays``
and ``_scene_arrays``); this module turns such arrays into the kernel's structs and launches
:func:`labels._hand_kernels.hand_vs_meshes` over all grasps. It imports neither trimesh nor FCL, so that a
culling worker (:mod:`labels.cull_worker`) forked before its caller imports them can run it while the caller
does: the worker then needs only NumPy and Warp.

Array names (shapes): a triangle-tree set ``tree_root (M,)``, ``tree_lo``/``tree_hi (K, 3)``,
``tree_first``/``tree_count (K,)``, ``tree_verts (V, 3)``, ``tree_faces (F, 3)`` (:class:`labels._hand_kernels.Trees`);
a hand adds ``sphere (4,)`` and the :class:`labels._hand_kernels.HandPieces` fields by name; a scene adds
``T_mesh_world (M, 4, 4)``, ``world_lo``/``world_hi (M, 3)`` and ``body_width (M,)``.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["default_threads", "hand_struct", "launch_status", "scene_struct"]

_HAND_FIELDS = {  # HandPieces field -> Warp dtype name
    "solid": "int32", "centre": "vec3d", "half": "vec3d", "plane_first": "int32", "plane_count": "int32",
    "planes": "vec4d", "inner_centre": "vec3d", "inner_half": "vec3d", "max_fit_width": "float64",
    "grid_origin": "vec3d", "grid_cell": "float64", "grid_dims": "vec3i", "grid_offset": "int32",
    "grid": "int16", "sdf": "float32",
}
_TREE_FIELDS = {"root": "int32", "lo": "vec3d", "hi": "vec3d", "first": "int32", "count": "int32", "verts": "vec3d", "faces": "vec3i"}
_NUMPY = {"int32": np.int32, "int16": np.int16, "float32": np.float32, "float64": np.float64, "vec3d": np.float64,
          "vec4d": np.float64, "vec3i": np.int32}


def default_threads() -> int:
    """Threads for CPU launches: ``OMP_NUM_THREADS`` where set (worker processes set it to 1), else the CPU count."""
    env = os.environ.get("OMP_NUM_THREADS", "")
    n = int(env) if env.isdigit() and int(env) > 0 else (os.cpu_count() or 1)
    return max(1, min(8, n))


def _warp_array(wp, a: np.ndarray, kind: str, device: str):
    return wp.array(np.ascontiguousarray(a, dtype=_NUMPY[kind]), dtype=getattr(wp, kind), device=device)


def _trees(wp, arrays: dict[str, np.ndarray], device: str):
    from labels import _hand_kernels

    s = _hand_kernels.Trees()
    for name, kind in _TREE_FIELDS.items():
        setattr(s, name, _warp_array(wp, arrays[f"tree_{name}"], kind, device))
    return s


def hand_struct(arrays: dict[str, np.ndarray], device: str):
    """A hand's arrays as the kernel's :class:`labels._hand_kernels.HandPieces` on ``device``."""
    from labels import _hand_kernels
    from labels.warp_init import init_warp

    wp = init_warp()
    s = _hand_kernels.HandPieces()
    for name, kind in _HAND_FIELDS.items():
        setattr(s, name, _warp_array(wp, arrays[name], kind, device))
    s.trees = _trees(wp, arrays, device)
    return s


def scene_struct(arrays: dict[str, np.ndarray], device: str) -> tuple:
    """A scene's arrays on ``device``: the meshes' :class:`labels._hand_kernels.Trees`, their inverse poses,
    world bounds and body widths, as :func:`launch_status` takes them."""
    from labels.warp_init import init_warp

    wp = init_warp()
    return (
        _trees(wp, arrays, device),
        wp.array(np.ascontiguousarray(arrays["T_mesh_world"], dtype=np.float64), dtype=wp.mat44d, device=device),
        _warp_array(wp, arrays["world_lo"], "vec3d", device),
        _warp_array(wp, arrays["world_hi"], "vec3d", device),
        _warp_array(wp, arrays["body_width"], "float64", device),
    )


def launch_status(
    hand, sphere: np.ndarray, scene: tuple, T_world_gripper: np.ndarray, exclude: np.ndarray,
    *, eps: float, stop_at_first: bool, device: str, threads: int,
) -> np.ndarray:
    """``(N, P, M)`` int8 SEPARATED / OVERLAP / UNDECIDED (:mod:`labels.hand_answers`) per (grasp, hand piece, mesh) from the kernel.

    Args:
        hand: :func:`hand_struct`'s struct; ``sphere``: ``(4,)`` centre (gripper frame) and radius of a ball
            around the whole hand (m).
        scene: :func:`scene_struct`'s tuple (M meshes).
        T_world_gripper: ``(N, 4, 4)`` finite float64 gripper poses. exclude: ``(N,)`` int, a mesh to skip per
            grasp (-1: none).
        eps: below this distance (m) from touching a test is UNDECIDED.
        stop_at_first: a grasp stops at its first overlap.
        threads: a CPU launch runs on one core, so the grasps go to this many threads in chunks of about
            1000, taken as each is free (grasps differ in cost, neighbours alike).
    """
    from labels import _hand_kernels as k
    from labels.warp_init import init_warp

    wp = init_warp()
    trees, T_mesh_world, world_lo, world_hi, body_width = scene
    n = len(T_world_gripper)
    T_all = wp.array(np.ascontiguousarray(T_world_gripper, dtype=np.float64), dtype=wp.mat44d, device=device)
    ex_all = wp.array(np.asarray(exclude).astype(np.int32), dtype=wp.int32, device=device)
    out = wp.zeros((n, hand.centre.shape[0], world_lo.shape[0]), dtype=wp.int8, device=device)
    sphere = wp.vec4d(*np.asarray(sphere, dtype=np.float64))

    def launch(chunk: slice) -> None:
        wp.launch(
            k.hand_vs_meshes,
            dim=chunk.stop - chunk.start,
            inputs=[T_all[chunk], ex_all[chunk], hand, trees, T_mesh_world, world_lo, world_hi, body_width,
                    sphere, wp.float64(eps), int(stop_at_first), out[chunk]],
            device=device,
        )

    workers = min(threads, max(1, n // 1024)) if wp.get_device(device).is_cpu else 1
    if workers > 1:
        wp.load_module(k, device=device)  # compiled once, before the threads
        bounds = np.linspace(0, n, max(workers, n // 1024) + 1).astype(int)
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(launch, [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]))
    else:
        launch(slice(0, n))
    return out.numpy()
