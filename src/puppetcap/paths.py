"""Where puppetcap finds its data and keeps its cache.

Data resolution, everywhere (highest first):

1. an explicit directory (``--data DIR`` on the command line),
2. the ``PUPPETCAP_DATA`` environment variable,
3. ``../shared/data`` beside the repository checkout, if it exists,
4. the user cache (``$XDG_CACHE_HOME/puppetcap`` or ``~/.cache/puppetcap``), where
   ``puppetcap data fetch`` stores downloads.

Paths are resolved from this file's location, never from the working directory.
"""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs

ENV_DATA = "PUPPETCAP_DATA"


def repo_root() -> Path:
    """Return the checkout this package was imported from (``src/puppetcap`` -> repo root)."""
    return Path(__file__).resolve().parents[2]


def shared_data_dir() -> Path:
    """``../shared/data`` beside the checkout (may not exist)."""
    return repo_root().parent / "shared" / "data"


def cache_dir() -> Path:
    """Return the per-user cache directory for downloads (not created here)."""
    return Path(platformdirs.user_cache_dir("puppetcap", appauthor=False))


def resolve_data_dir(explicit: str | Path | None = None) -> Path:
    """Return the data directory by the resolution order in the module docstring.

    Parameters
    ----------
    explicit : str or Path, optional
        A directory given by the user; wins over everything else.

    Returns
    -------
    Path
        The directory (the cache directory is returned even if it does not exist yet).
    """
    if explicit is not None:
        return Path(explicit).expanduser().resolve()
    env = os.environ.get(ENV_DATA)
    if env:
        return Path(env).expanduser().resolve()
    shared = shared_data_dir()
    if shared.is_dir():
        return shared
    return cache_dir()
