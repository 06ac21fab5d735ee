"""Where numba keeps its compiled kernels: a user cache folder, never the installed package.

numba's ``cache=True`` writes beside the module (``__pycache__``) unless ``NUMBA_CACHE_DIR`` says
otherwise. Inside an installed package that folder may be read-only, and beside an editable install it
holds kernels compiled from another checkout's source, which numba may load in place of this one's
(its index keys on the file's path and modification time). :func:`configure` points numba at
``$XDG_CACHE_HOME/relight/numba`` (``~/.cache/relight/numba``) unless the user set ``NUMBA_CACHE_DIR``;
every module with a cached kernel calls it before it imports numba.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["cache_dir", "configure"]


def cache_dir() -> Path:
    """The folder numba's cache goes to: ``NUMBA_CACHE_DIR`` when set, else relight's user cache folder."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "relight" / "numba"


def configure() -> Path:
    """Set ``NUMBA_CACHE_DIR`` (for this process and the workers it spawns) unless it is set; when numba is
    already imported, its configuration too (it reads the variable once, at import)."""
    folder = cache_dir()
    os.environ.setdefault("NUMBA_CACHE_DIR", str(folder))
    numba = sys.modules.get("numba")
    if numba is not None and not getattr(numba.config, "CACHE_DIR", ""):
        numba.config.CACHE_DIR = str(folder)
    return folder
