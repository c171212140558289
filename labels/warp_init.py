"""Starting NVIDIA Warp quietly, once per process, for the culling and shake kernels."""

from __future__ import annotations

import logging
import os
import sys
import tempfile

__all__ = ["init_warp"]

log = logging.getLogger(__name__)

_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"
_started = False


def init_warp():
    """Import and initialise Warp (no banner, no module-load messages); returns the ``warp`` module.

    Warp's native library writes a warning straight to the process's stderr when no CUDA driver is
    present: on every CPU-only machine, once in each worker process. That text is captured here and
    logged instead: the missing-driver line at debug level (CPU runs are the normal case), anything else
    Warp writes while starting as a warning.
    """
    global _started
    import warp as wp

    wp.config.log_level = max(wp.config.log_level, wp.LOG_ERROR)
    if _started:
        return wp
    sys.stderr.flush()
    with tempfile.TemporaryFile() as captured:
        saved = os.dup(2)
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            for line in captured.read().decode(errors="replace").splitlines():
                if line.strip():
                    log.log(logging.DEBUG if _NO_DRIVER in line else logging.WARNING, "%s", line.strip())
    _started = True
    return wp
