"""Why an input path cannot be read as a file: one wording for every reader (meshes, grasp and scene files,
the viewer's inputs), so that a folder, a dangling or looping symbolic link and a missing file are told apart."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["not_a_file"]


def not_a_file(path: str | os.PathLike[str], *, folder_hint: str = "") -> str | None:
    """None if ``path`` is a readable regular file, else the problem, starting with the path.

    Args:
        folder_hint: appended when the path is a folder (e.g. what to give instead).
    """
    p = Path(path)
    try:
        if p.is_file():
            return None if os.access(p, os.R_OK) else f"{p}: not readable (permission denied)"
        if p.is_dir():
            return f"{p}: is a folder, not a file" + (f"; {folder_hint}" if folder_hint else "")
        if p.is_symlink():
            return f"{p}: a symbolic link that leads nowhere (its target is missing, or the links form a loop)"
    except OSError as e:  # e.g. too many levels of symbolic links while resolving
        return f"{p}: cannot be read ({e.strerror or e})"
    return f"{p}: no such file"
