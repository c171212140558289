"""Derived arrays cached on disk, keyed by the content they are derived from.

Precomputations that depend only on geometry (the hand pieces' inside/outside grids, say) are built once per
machine instead of once per process: each is an ``.npz`` file named by the SHA-256 of its kind, a version
and the bytes of its inputs, under the user's cache folder (``platformdirs.user_cache_dir("scenegen")``) or
``$SCENEGEN_CACHE_DIR``; ``SCENEGEN_CACHE_DIR=off`` turns the cache off. Files are written atomically; a
damaged or unreadable file is rebuilt, and a cache folder that cannot be written only costs the rebuild.
Entries asked for with ``keep=True`` are also kept in memory, read-only, once read (up to
:data:`KEEP_BYTES` per process): a dataset worker reads each scene mesh's triangle tree once, not once per scene.
"""

from __future__ import annotations

import hashlib
import logging
import os
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from labels.atomic import atomic_output

__all__ = ["cache_dir", "cache_path", "cached_arrays", "content_digest", "read_arrays"]

log = logging.getLogger(__name__)

#: the most bytes of entries kept in memory per process (``keep=True``); the oldest go first beyond it
KEEP_BYTES = 64 * 2**20
_kept: dict[Path, dict[str, np.ndarray]] = {}  # by entry file, oldest first


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is off."""
    env = os.environ.get("SCENEGEN_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("scenegen", appauthor=False))


def content_digest(kind: str, version: int, inputs: list) -> str:
    """The SHA-256 (hex) of a kind, a version and the inputs' shapes and bytes (as float64): an entry's name."""
    h = hashlib.sha256(f"{kind}/{version}".encode())
    for x in inputs:
        a = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def cache_path(kind: str, version: int, inputs: list) -> Path | None:
    """Where :func:`cached_arrays` keeps the entry for these arguments (it may not exist yet), or None when
    the cache is off."""
    root = cache_dir()
    return root / kind / f"{content_digest(kind, version, inputs)}.npz" if root is not None else None


def read_arrays(path: Path) -> dict[str, np.ndarray] | None:
    """A cache entry's arrays, or None where the file is missing, damaged or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        return None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        log.debug("cache file %s unreadable (%s)", path, e)
        return None


def cached_arrays(
    kind: str, version: int, inputs: list, build: Callable[[], dict[str, np.ndarray]], *, keep: bool = False
) -> dict[str, np.ndarray]:
    """The arrays ``build()`` returns for ``inputs``, from the cache when it holds them.

    Args:
        kind: a folder name for this kind of precomputation.
        version: bump it when ``build`` changes what it returns for the same inputs.
        inputs: the arrays and numbers the result depends on (all of them).
        build: computes ``{name: array}``.
        keep: also keep the entry in this process's memory once read or built (its arrays then read-only, shared
            by every call for the same inputs), so that later calls neither read the file nor build it.
    """
    path = cache_path(kind, version, inputs)
    if keep and path in _kept:
        return _kept[path]
    found = read_arrays(path) if path is not None else None
    if found is None:
        found = build()  # none yet, or an unreadable one (replaced below)
        if path is not None:
            try:
                with atomic_output(path) as tmp:
                    np.savez(tmp, **found)
            except OSError as e:
                log.debug("cannot write the cache file %s (%s)", path, e)
    if keep and path is not None:
        _keep(path, found)
    return found


def _keep(path: Path, arrays: dict[str, np.ndarray]) -> None:
    for a in arrays.values():
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    _kept[path] = arrays
    total = sum(a.nbytes for entry in _kept.values() for a in entry.values() if isinstance(a, np.ndarray))
    while total > KEEP_BYTES and len(_kept) > 1:
        oldest = next(iter(_kept))
        total -= sum(a.nbytes for a in _kept.pop(oldest).values() if isinstance(a, np.ndarray))
