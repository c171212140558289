"""Scene grasp culling in a helper process started ahead of time, so that Warp's start-up overlaps other work.

Culling needs Warp, and importing Warp and its kernels takes about half a second, which the caller would
otherwise wait for at the end of building a scene. :class:`CullWorker` forks a process that imports Warp,
compiles (or loads) the culling kernels and builds the hand's tables while the caller loads and places
objects; the caller then hands it the scene's meshes and grasps and gets the same answers as
:func:`labels.cull.collision_free_grasps` in its own process (the same code runs in the worker).

Where the worker cannot help (no ``fork`` on this platform, the worker died, or it reported an error),
:meth:`CullWorker.collision_free` returns None and the caller culls in its own process, which raises the
error, if any, as it always did.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["CullWorker"]

log = logging.getLogger(__name__)

#: set to 0 to cull in the calling process only (benchmarks compare both ways)
ENV = "SCENEGEN_CULL_WORKER"


def _serve(conn, parent: int, hand: str, device: str) -> None:
    """The worker: warm up, then answer ``("cull", ...)`` requests until ``("quit",)`` or the pipe closes."""
    from labels.processes import watch_parent

    # stopped while it writes a cache entry, it removes the temporary file (labels.atomic) before it ends
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    watch_parent(parent)
    try:
        import trimesh

        from labels import _hand_kernels
        from labels.collide import MeshCollider
        from labels.cull import collision_free_grasps
        from labels.gripper import panda
        from labels.warp_init import init_warp

        wp = init_warp()
        wp.load_module(_hand_kernels, device=device)
        gripper = panda(hand)
        MeshCollider([], np.zeros((0, 4, 4)), device=device)._hand_of(gripper, None)  # the hand's tables
    except Exception as e:  # reported with the first request: the caller culls in its own process
        failure = f"{e.__class__.__name__}: {e}"
    else:
        failure = None
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] != "cull":
            return
        if failure is not None:
            conn.send(("error", failure))
            continue
        _, meshes, index, poses, transforms, owners = msg
        try:
            distinct = [trimesh.Trimesh(v, f, process=False) for v, f in meshes]
            collider = MeshCollider([distinct[i] for i in index], poses, device=device)
            free = collision_free_grasps(gripper, collider, transforms, owners)
            conn.send(("ok", free))
        except Exception as e:
            conn.send(("error", f"{e.__class__.__name__}: {e}"))


class CullWorker:
    """A helper process for one scene's culling, started now, used later.

    Args:
        hand: the Panda's collision model, ``"mesh"`` or ``"boxes"`` (as :func:`labels.gripper.panda`).
        device: the Warp device the worker culls on.

    Use as a context manager or call :meth:`close`. Set the environment variable ``SCENEGEN_CULL_WORKER=0``
    to start no worker (then :meth:`collision_free` always returns None).
    """

    def __init__(self, hand: str = "mesh", *, device: str = "cpu") -> None:
        self.hand = hand
        #: the gripper's ``hand_model`` this worker culls for
        self.hand_model = f"panda/{hand}"
        self._conn = None
        self._proc = None
        if os.environ.get(ENV, "1") == "0" or "fork" not in multiprocessing.get_all_start_methods():
            return
        try:
            ctx = multiprocessing.get_context("fork")
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=_serve, args=(child, os.getpid(), hand, device), daemon=True, name="scenegen-cull")
            self._proc.start()
            child.close()
        except OSError as e:  # no process to be had: cull in this one
            log.debug("no culling worker: %s", e)
            self._conn = self._proc = None

    def __enter__(self) -> CullWorker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def collision_free(
        self,
        meshes: Sequence,
        poses: np.ndarray,
        T_world_grasps: Sequence[np.ndarray],
        owners: Sequence[int],
    ) -> list[np.ndarray] | None:
        """:func:`labels.cull.collision_free_grasps` for the Panda of ``hand``, computed by the worker.

        Args:
            meshes: M scene meshes (trimesh), each in its own frame; the same object given twice is sent once.
            poses: ``(M, 4, 4)`` their world poses.
            T_world_grasps: per object, ``(N_k, 4, 4)`` world-frame grasps.
            owners: per object, its mesh index in ``meshes``.

        Returns:
            Per object, ``(N_k,)`` bool (True: collision-free), or None where the worker could not answer.
        """
        if self._conn is None:
            return None
        unique: dict[int, int] = {}
        distinct, index = [], []
        for m in meshes:
            if id(m) not in unique:
                unique[id(m)] = len(distinct)
                distinct.append((np.asarray(m.vertices), np.asarray(m.faces)))
            index.append(unique[id(m)])
        try:
            self._conn.send(("cull", distinct, index, np.asarray(poses, dtype=np.float64), list(T_world_grasps), list(owners)))
            kind, value = self._conn.recv()
        except (EOFError, OSError) as e:
            log.debug("culling worker lost (%s): culling here", e)
            self.close()
            return None
        if kind != "ok":
            log.debug("culling worker failed (%s): culling here", value)
            return None
        return value

    def close(self) -> None:
        """Stop the worker (idempotent)."""
        conn, proc = self._conn, self._proc
        self._conn = self._proc = None
        if conn is not None:
            try:
                conn.send(("quit",))
            except (OSError, ValueError):
                pass
            conn.close()
        if proc is not None:
            # an idle worker ends at once; one still starting (the caller failed early) is stopped, not waited for
            proc.join(timeout=0.05)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=1.0)
