"""The old import paths of the application's modules, forwarded for one release.

``scenegen.cli``, ``scenegen.dataset`` and the rest of the application moved to :mod:`scenegen.app`; each old
path is a two-line module that calls :func:`forward`, which warns and makes the old name the new module
itself (so attributes, monkeypatching and pickles agree).
"""

from __future__ import annotations

import importlib
import sys
import warnings


def forward(old: str) -> None:
    """Make the module named ``old`` (``scenegen.X``) an alias of ``scenegen.app.X``, with a DeprecationWarning."""
    new = "scenegen.app." + old.split(".", 1)[1]
    warnings.warn(f"{old} moved to {new}; the old path goes away in the next release", DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)
