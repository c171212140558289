"""Task executors for dataset generation: one task per scene behind a small interface.

``LocalExecutor`` runs tasks in local processes (``concurrent.futures``); ``DaskExecutor`` on a Dask
distributed cluster (an existing scheduler, or a local cluster bound to 127.0.0.1). Both yield
``(item, result, error)`` as tasks finish; another engine needs only ``map_unordered``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any, Protocol

from scenegen.errors import UsageError

__all__ = ["Executor", "LocalExecutor", "DaskExecutor", "make_executor"]

log = logging.getLogger(__name__)


class Executor(Protocol):
    """Runs ``fn(item)`` for every item; yields ``(item, result, None)`` or ``(item, None, error_text)``."""

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[tuple[Any, Any, str | None]]: ...

    def close(self) -> None: ...


def data_errors() -> tuple[type[BaseException], ...]:
    """The errors a task reports as a failed item (bad input: a mesh, a grasp file, an unplaceable object, a
    file system problem); anything else is a bug and ends the run with its traceback."""
    from labels import GraspFileError, GraspSamplingError
    from scenegen.errors import ScenegenError
    from sim.calibration import CalibrationError

    return (ScenegenError, GraspFileError, GraspSamplingError, CalibrationError, OSError)


#: What each worker's environment sets, unless already set: one thread for BLAS, OpenMP and Mesa's llvmpipe,
#: and no GL thread (``render.renderer.GLTHREAD_ENV``; it overlaps a view's draws with the caller's work, which
#: other workers already do on the other cores), without Mesa's notice that an option came from the environment.
_WORKER_ENV = {**dict.fromkeys(("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS",
                                "NUMEXPR_NUM_THREADS"), "1"), "mesa_glthread": "false", "MESA_DEBUG": "silent"}


def _one_thread_per_worker(parent: int) -> None:
    """Worker initializer: each worker keeps to one thread (BLAS, OpenMP, Mesa's llvmpipe), one core each,
    so that workers do not oversubscribe the cores; and it ends when the run's main process does (a watchdog
    thread, however the parent ended, SIGKILL included)."""
    import os

    from labels.processes import watch_parent

    for var, value in _WORKER_ENV.items():
        os.environ.setdefault(var, value)
    watch_parent(parent)  # the parent's pid, from the parent: it may already be gone by now


class LocalExecutor:
    """Local worker processes (spawned, so each starts clean; one thread each)."""

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise UsageError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        # spawned children read these at start-up, before any library sizes its thread pool (the
        # initializer alone is too late: a child re-imports the parent's main module first)
        self._saved_env = {v: os.environ.get(v) for v in _WORKER_ENV}
        for v, value in _WORKER_ENV.items():
            os.environ.setdefault(v, value)
        self._pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=get_context("spawn"), initializer=_one_thread_per_worker,
            initargs=(os.getpid(),)
        )

    def map_unordered(self, fn, items):
        expected = data_errors()
        futures = {self._pool.submit(fn, item): item for item in items}
        for f in as_completed(futures):
            item = futures[f]
            try:
                yield item, f.result(), None
            except expected as e:  # a task that failed on its data is reported; the others go on
                yield item, None, f"{e.__class__.__name__}: {e}"

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        for v, old in self._saved_env.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


class DaskExecutor:
    """Dask distributed: join ``scheduler`` (an address) or start a local cluster on 127.0.0.1."""

    def __init__(self, workers: int = 1, scheduler: str | None = None) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as e:  # pragma: no cover - a declared dependency
            raise ImportError("the dask backend needs dask[distributed]: pip install 'dask[distributed]'") from e
        logging.getLogger("distributed").setLevel(logging.ERROR)
        self._cluster = None
        if scheduler:
            self.client = Client(scheduler)
        else:
            self._cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, silence_logs=logging.ERROR,
            )
            self.client = Client(self._cluster)

    def map_unordered(self, fn, items):
        from dask.distributed import as_completed as dask_completed

        expected = data_errors()
        items = list(items)
        futures = {self.client.submit(fn, item, pure=False): item for item in items}
        for f in dask_completed(list(futures)):
            item = futures[f]
            try:
                yield item, f.result(), None
            except expected as e:  # as the local executor: data errors reported, bugs raised
                yield item, None, f"{e.__class__.__name__}: {e}"

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(backend: str, *, workers: int = 1, scheduler: str | None = None) -> Executor:
    """``"local"`` (processes) or ``"dask"``."""
    if backend == "local":
        return LocalExecutor(workers)
    if backend == "dask":
        return DaskExecutor(workers, scheduler)
    raise UsageError(f"backend must be 'local' or 'dask', got {backend!r}")
