"""Worker processes that end with their run: the parent watchdog that every process pool of the packages
(make-dataset's scene workers, the shake simulator's CPU workers, make-scene's culling worker) starts in each worker."""

from __future__ import annotations

import os
import threading
import time

__all__ = ["watch_parent"]


def watch_parent(parent: int, period: float = 0.5) -> None:
    """Exit this process soon after the process ``parent`` is gone, however it ended (SIGKILL included): this
    process is re-parented then, which a daemon thread checks every ``period`` s. Meant as (part of) a pool's
    worker initializer, with ``parent`` the pool owner's pid passed from the owner (by the time the worker runs,
    the owner may already be gone)."""
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(period)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
