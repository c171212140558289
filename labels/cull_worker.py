"""Hand collision tests in a helper process started ahead of time, so that Warp's start-up overlaps other work.

Culling a scene's grasps tests the hand against the scene's meshes with a Warp kernel, and importing Warp and
loading its kernels takes a quarter to half a second, which make-scene would otherwise wait for at its end.
:class:`CullWorker` forks a process that imports Warp and loads the culling kernel while the caller imports
trimesh and loads and places the objects. :meth:`CullWorker.collider` then gives a
:class:`labels.collide.MeshCollider` whose kernel runs there: the caller prepares the hand's and the scene's
arrays (with trimesh, :mod:`labels.hand_status`), the worker launches the kernel on them (it imports neither
trimesh nor FCL) and sends back the kernel's answer; FCL's part, for the few tests the kernel leaves
undecided, stays with the caller. The same code, so the same answers.

make-scene forks it first thing, before importing trimesh (0.5-0.8 s on 2 cores), so that the worker is
ready when the scene's grasps are culled. An earlier version forked it after those imports, because its
worker built the hand's tables with trimesh itself; it was still starting when asked (it answered 0.21-0.25 s
after the request). Grasp sampling does not use it: it counts points in the closing volume with a Warp kernel
of its own, so it imports Warp in the calling process anyway (measured: ``sample-grasps demo:box`` took 1.9-2.0 s
through a worker against 1.6-1.7 s without).

Where the worker cannot answer (no ``fork`` on this platform, the worker died, or it reported an error), the
kernel runs in the calling process, which raises the error, if any, as it always did.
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


def _serve(conn, parent: int, device: str) -> None:
    """The worker: import Warp and load the kernel, then answer ``("status", ...)`` requests until ``("quit",)``
    or the pipe closes. It keeps the hands' and the last scene's structs under the keys they came with."""
    from labels.processes import watch_parent

    # stopped while it writes a cache entry, it removes the temporary file (labels.atomic) before it ends
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    watch_parent(parent)
    from labels.diskcache import read_arrays

    try:
        from labels import _hand_kernels
        from labels.hand_status import default_threads, hand_struct, launch_status, scene_struct
        from labels.warp_init import init_warp

        init_warp().load_module(_hand_kernels, device=device)
    except Exception as e:  # reported with each request: the caller tests in its own process
        failure = f"{e.__class__.__name__}: {e}"
    else:
        failure = None
    hands: dict = {}
    scenes: dict = {}
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "hand":  # offered ahead of the request, as a disk cache file (no answer)
            _, hand_key, path = msg
            arrays = read_arrays(path) if failure is None and hand_key not in hands else None
            if arrays is not None:
                try:
                    hands[hand_key] = (hand_struct(arrays, device), arrays["sphere"])
                except Exception as e:  # the request then asks for the arrays
                    log.debug("offered hand %s unusable: %s", path, e)
            continue
        if msg[0] != "status":
            return
        if failure is not None:
            conn.send(("error", failure))
            continue
        _, hand_key, hand_arrays, scene_key, scene_arrays, T, exclude, eps, stop_at_first = msg
        if hand_arrays is None and hand_key not in hands:
            conn.send(("need_hand", None))  # an offered file it could not read: sent again with the arrays
            continue
        try:
            if hand_arrays is not None:
                hands[hand_key] = (hand_struct(hand_arrays, device), hand_arrays["sphere"])
            if scene_arrays is not None:  # a new scene: the requests that follow are about it
                scenes = {scene_key: scene_struct(scene_arrays, device)}
            hand, sphere = hands[hand_key]
            status = launch_status(hand, sphere, scenes[scene_key], T, exclude, eps=eps, stop_at_first=stop_at_first,
                                   device=device, threads=default_threads())
            conn.send(("ok", status))
        except Exception as e:
            conn.send(("error", f"{e.__class__.__name__}: {e}"))


class CullWorker:
    """A helper process for one scene's culling, started now, used later.

    Args:
        device: the Warp device the worker culls on.

    Use as a context manager or call :meth:`close`; :meth:`release` lets it go early without waiting for it.
    Set the environment variable ``SCENEGEN_CULL_WORKER=0`` to start no worker (then every test runs in the
    calling process).
    """

    def __init__(self, *, device: str = "cpu") -> None:
        self.device = device
        #: requests the worker answered (the rest ran in the calling process)
        self.answered = 0
        self._conn = None
        self._proc = None
        self._hands_sent: set = set()  # the hands the worker keeps
        self._scene_sent = None  # and the one scene
        if os.environ.get(ENV, "1") == "0" or "fork" not in multiprocessing.get_all_start_methods():
            return
        try:
            ctx = multiprocessing.get_context("fork")
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=_serve, args=(child, os.getpid(), device), daemon=True, name="scenegen-cull")
            self._proc.start()
            child.close()
        except OSError as e:  # no process to be had: cull in this one
            log.debug("no culling worker: %s", e)
            self._conn = self._proc = None

    def __enter__(self) -> CullWorker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def collider(self, meshes: Sequence, poses: np.ndarray, **kwargs):
        """``MeshCollider(meshes, poses, **kwargs)`` whose kernel runs in this worker."""
        from labels.collide import MeshCollider

        return MeshCollider(meshes, poses, device=self.device, status_by=self, **kwargs)

    def offer_hand(self, gripper, opening: float | None = None) -> None:
        """Let the worker read the hand of ``gripper`` (:func:`labels.collide.gripper_hand`) from the disk cache
        while it waits, where the cache holds it, so that the request that culls with it sends neither the hand's
        arrays nor waits for them to be read here. Nothing happens where the cache does not hold it (the
        request sends the arrays then), nor without a worker."""
        if self._conn is None:
            return
        from labels.collide import gripper_hand

        hand = gripper_hand(gripper, opening)
        path = hand.cache_file
        if path is None or hand.key in self._hands_sent:
            return
        try:
            self._conn.send(("hand", hand.key, path))
        except (OSError, ValueError) as e:
            log.debug("culling worker lost (%s)", e)
            self.close()
            return
        self._hands_sent.add(hand.key)  # the request asks for the arrays if the worker could not read them

    def status(self, hand, scene_key, scene_arrays: dict, T: np.ndarray, exclude: np.ndarray,
               *, eps: float, stop_at_first: bool) -> np.ndarray | None:
        """The kernel's ``(N, P, M)`` answer (:func:`labels.hand_status.launch_status`) computed in the worker,
        or None where it cannot give one. ``hand`` is a hand of :func:`labels.collide.gripper_hand` (its ``key``
        and ``arrays``). A hand's and a scene's arrays go with their first request only."""
        if self._conn is None:
            return None
        scene = None if scene_key == self._scene_sent else scene_arrays
        arrays = None if hand.key in self._hands_sent else hand.arrays
        try:
            self._conn.send(("status", hand.key, arrays, scene_key, scene, T, exclude, eps, stop_at_first))
            kind, value = self._conn.recv()
            if kind == "need_hand":  # an offered hand it could not read
                self._conn.send(("status", hand.key, hand.arrays, scene_key, scene, T, exclude, eps, stop_at_first))
                kind, value = self._conn.recv()
        except (EOFError, OSError) as e:
            log.debug("culling worker lost (%s): testing here", e)
            self.close()
            return None
        if kind != "ok":
            log.debug("culling worker failed (%s): testing here", value)
            self._hands_sent.discard(hand.key)  # what it may have lost goes again with the next request
            self._scene_sent = None
            return None
        self._hands_sent.add(hand.key)
        self._scene_sent = scene_key
        self.answered += 1
        return value

    def release(self) -> None:
        """Tell the worker to end, without waiting for it to exit (idempotent): the caller goes on (writes its
        files) while the worker's interpreter shuts down, and :meth:`close` then finds it gone. Later tests run
        in the calling process."""
        conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.send(("quit",))
            except (OSError, ValueError):
                pass
            conn.close()

    def close(self) -> None:
        """Stop the worker and wait for it to exit (idempotent)."""
        self.release()
        proc, self._proc = self._proc, None
        if proc is not None:
            # an idle worker ends at once; one still starting (the caller failed early) is stopped, not waited for
            proc.join(timeout=0.05)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=1.0)
            if proc.is_alive():  # SIGTERM waits for the interpreter; a worker inside a long C call is killed
                proc.kill()
                proc.join()
