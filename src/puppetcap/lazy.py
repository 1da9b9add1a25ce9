"""Lazy package attributes: a package names its public API without importing it.

A stage package's ``__init__`` maps each public name to the module that defines it and
sets ``__getattr__ = lazy_attributes(__name__, homes)``: ``from puppetcap.pose import
solve_poses`` then imports :mod:`puppetcap.pose.solver` on first use only, so the command
line starts without numba, scipy or OpenCV (``tests/test_cli_startup.py``).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_attributes(package: str, homes: Mapping[str, str]) -> Callable[[str], Any]:
    """Return a module ``__getattr__`` that imports ``homes[name]`` and returns its ``name``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    homes : mapping of str to str
        Public name -> the module (dotted path) that defines it.

    Returns
    -------
    callable
        ``__getattr__(name)``: the attribute, cached in the package's namespace after the
        first import; :class:`AttributeError` for a name not in ``homes``.
    """

    def attribute(name: str) -> Any:
        """Return the public name ``name``, imported from its module on first use."""
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home), name)
        setattr(sys.modules[package], name, value)
        return value

    return attribute
