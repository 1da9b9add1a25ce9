"""The formats stage's error classes."""

from __future__ import annotations

from puppetcap.errors import PuppetcapError


class BvhParseError(PuppetcapError, ValueError):
    """A BVH file that does not follow the format.

    ``str(error)`` is ``FILE:LINE: expected X, found Y``; the attributes ``path``,
    ``line`` (1-based) and ``token`` (the offending text, if any) say where.
    """


class AsfAmcParseError(PuppetcapError, ValueError):
    """A malformed or unsupported ASF or AMC file.

    Attributes
    ----------
    path : str
        The file.
    line : int or None
        1-based line number of the problem (``None`` for the whole file).
    token : str or None
        The offending token or field name.
    """


class FormatError(PuppetcapError):
    """A motion file whose format is unknown or whose companion file is missing."""


class GltfError(PuppetcapError, ValueError):
    """A glTF/GLB file that cannot be read, or a request it cannot satisfy."""
