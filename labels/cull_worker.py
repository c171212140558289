"""Hand collision tests in a helper process started ahead of time, so that Warp's start-up overlaps other work.

Culling a scene's grasps tests the hand against the scene's meshes with Warp, and importing Warp and its
kernels takes a quarter to half a second, which make-scene would otherwise wait for at its end.
:class:`CullWorker` forks a process that imports Warp, loads the culling kernels and builds the hand's tables
while the caller loads and places objects; :meth:`CullWorker.collider` then gives a stand-in for
:class:`labels.collide.MeshCollider` whose ``in_collision`` runs there, with the same answers (the same code
runs in the worker). Grasp sampling does not use it: it counts points in the closing volume with a Warp kernel
of its own, so it imports Warp in the calling process anyway (measured: ``sample-grasps demo:box`` took
1.9-2.0 s through a worker against 1.6-1.7 s without).

make-scene forks it once its own imports are done, so that the worker inherits trimesh and the rest: forked
before them, both processes imported trimesh, which on 2 quiet cores cost 0.45 s of CPU for no wall time
(make-scene of Table + 10 Mugs, 5 runs each way: 1.07 s against 1.03 s in-process); forked after them, 1.09 s
against 1.11 s, with 0.09 s more CPU. The gain is the part of Warp's start-up that the loading and placing
hide; when the machine was busy (the same call taking 1.7-3.4 s), the early fork saved 0.1-0.45 s.

Where the worker cannot help (no ``fork`` on this platform, the worker died, or it reported an error), the
test runs in the calling process, which raises the error, if any, as it always did.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import sys
from collections.abc import Sequence

import numpy as np

__all__ = ["CullWorker", "WorkerCollider"]

log = logging.getLogger(__name__)

#: set to 0 to cull in the calling process only (benchmarks compare both ways)
ENV = "SCENEGEN_CULL_WORKER"


def _serve(conn, parent: int, hand: str, device: str) -> None:
    """The worker: warm up, then answer ``("collide", ...)`` requests until ``("quit",)`` or the pipe closes."""
    from labels.processes import watch_parent

    # stopped while it writes a cache entry, it removes the temporary file (labels.atomic) before it ends
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    watch_parent(parent)
    try:
        import trimesh

        from labels import _hand_kernels
        from labels.collide import MeshCollider
        from labels.gripper import panda
        from labels.warp_init import init_warp

        wp = init_warp()
        wp.load_module(_hand_kernels, device=device)
        gripper = panda(hand)
        MeshCollider([], np.zeros((0, 4, 4)), device=device)._hand_of(gripper, None)  # the hand's tables
    except Exception as e:  # reported with each request: the caller tests in its own process
        failure = f"{e.__class__.__name__}: {e}"
    else:
        failure = None
    colliders: dict[int, object] = {}
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] != "collide":
            return
        if failure is not None:
            conn.send(("error", failure))
            continue
        _, token, meshes, poses, transforms, exclude = msg
        try:
            if meshes is not None:  # a new set of meshes: its collider is kept for the requests that follow
                distinct = [trimesh.Trimesh(v, f, process=False) for v, f in meshes[0]]
                colliders = {token: MeshCollider([distinct[i] for i in meshes[1]], poses, device=device)}
            conn.send(("ok", colliders[token].in_collision(gripper, transforms, exclude=exclude)))
        except Exception as e:
            conn.send(("error", f"{e.__class__.__name__}: {e}"))


class CullWorker:
    """A helper process for one scene's culling, started now, used later.

    Args:
        hand: the Panda's collision model, ``"mesh"`` or ``"boxes"`` (as :func:`labels.gripper.panda`).
        device: the Warp device the worker culls on.

    Use as a context manager or call :meth:`close`. Set the environment variable ``SCENEGEN_CULL_WORKER=0``
    to start no worker (then every test runs in the calling process).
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

    def collider(self, meshes: Sequence, poses: np.ndarray) -> WorkerCollider:
        """A stand-in for ``MeshCollider(meshes, poses)`` whose tests run in this worker."""
        return WorkerCollider(self, meshes, poses)

    def _in_collision(self, token: int, meshes, poses: np.ndarray, T: np.ndarray, exclude) -> np.ndarray | None:
        """The worker's ``(N,)`` answer, or None where it cannot give one. ``meshes`` (the distinct meshes'
        arrays and each mesh's index among them) go with a set's first request only."""
        if self._conn is None:
            return None
        try:
            self._conn.send(("collide", token, meshes, poses, T, exclude))
            kind, value = self._conn.recv()
        except (EOFError, OSError) as e:
            log.debug("culling worker lost (%s): testing here", e)
            self.close()
            return None
        if kind != "ok":
            log.debug("culling worker failed (%s): testing here", value)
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
            if proc.is_alive():  # SIGTERM waits for the interpreter; a worker inside a long C call is killed
                proc.kill()
                proc.join()


class WorkerCollider:
    """``MeshCollider(meshes, poses)`` for :meth:`in_collision`, computed in a :class:`CullWorker`: the same
    answers. Where the worker cannot answer (gone, failed, another hand model, a partly closed hand), the
    test runs here, on a :class:`labels.collide.MeshCollider` built on first need, which raises what it raises.

    Args:
        worker: the worker.
        meshes: M meshes (trimesh), each in its own frame; the same object given twice is sent once.
        poses: ``(M, 4, 4)`` their poses ``T_world_mesh``.
    """

    _tokens = 0

    def __init__(self, worker: CullWorker, meshes: Sequence, poses: np.ndarray) -> None:
        self.worker = worker
        self.meshes = list(meshes)
        self.poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        WorkerCollider._tokens += 1
        self._token = WorkerCollider._tokens
        self._sent = False
        self._here = None

    def __len__(self) -> int:
        return len(self.meshes)

    def in_collision(self, gripper, T_world_gripper: np.ndarray, *, exclude: np.ndarray | None = None, opening: float | None = None) -> np.ndarray:
        """``(N,)`` bool, as :meth:`labels.collide.MeshCollider.in_collision`."""
        if opening is None and gripper.hand_model == self.worker.hand_model:
            meshes = None
            if not self._sent:
                from labels.collide import distinct_meshes

                distinct, index = distinct_meshes(self.meshes)
                meshes = ([(np.asarray(m.vertices), np.asarray(m.faces)) for m in distinct], index)
            T = np.asarray(T_world_gripper, dtype=np.float64)
            hit = self.worker._in_collision(self._token, meshes, self.poses, T, exclude)
            if hit is not None:
                self._sent = True
                return hit
        if self._here is None:
            from labels.collide import MeshCollider

            self._here = MeshCollider(self.meshes, self.poses)
        return self._here.in_collision(gripper, T_world_gripper, exclude=exclude, opening=opening)
