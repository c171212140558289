"""Opening HDF5 files for reading, with one clear error for a missing or unreadable file."""

from __future__ import annotations

import os
from pathlib import Path

import h5py

__all__ = ["open_h5"]


def open_h5(path: str | os.PathLike[str], error: type[Exception]) -> h5py.File:
    """``h5py.File(path, "r")``, or ``error("<path>: ...")`` if the file is missing or not HDF5
    (corrupt, truncated, another format)."""
    from labels.pathcheck import not_a_file

    path = Path(path)
    problem = not_a_file(path)
    if problem:
        raise error(problem)
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise error(f"{path}: not a readable HDF5 file ({e.__class__.__name__}: {e})") from None
