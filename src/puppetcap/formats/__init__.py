"""Motion file formats (stage 1 of the data flow): BVH, ASF/AMC, glTF.

:func:`puppetcap.formats.io.load_motion` and :func:`~puppetcap.formats.io.save_motion`
pick the format from the file extension; :mod:`puppetcap.formats.bvh` reads and writes
BVH exactly as written.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.lazy import lazy_attributes

if TYPE_CHECKING:
    from puppetcap.formats.bvh import (
        BvhFile,
        BvhJoint,
        load_bvh,
        parse_bvh,
        read_bvh,
        use_compiled_reader,
    )
    from puppetcap.formats.bvh_write import bvh_from_motion, write_bvh
    from puppetcap.formats.errors import BvhParseError, FormatError
    from puppetcap.formats.io import find_motion_files, load_motion, save_motion

#: Module of each public name, imported on first use (importing a submodule stays cheap).
_HOMES = {
    "BvhFile": "puppetcap.formats.bvh",
    "BvhJoint": "puppetcap.formats.bvh",
    "BvhParseError": "puppetcap.formats.errors",
    "bvh_from_motion": "puppetcap.formats.bvh_write",
    "load_bvh": "puppetcap.formats.bvh",
    "parse_bvh": "puppetcap.formats.bvh",
    "read_bvh": "puppetcap.formats.bvh",
    "use_compiled_reader": "puppetcap.formats.bvh",
    "write_bvh": "puppetcap.formats.bvh_write",
    "FormatError": "puppetcap.formats.errors",
    "find_motion_files": "puppetcap.formats.io",
    "load_motion": "puppetcap.formats.io",
    "save_motion": "puppetcap.formats.io",
}

__all__ = [
    "BvhFile",
    "BvhJoint",
    "BvhParseError",
    "FormatError",
    "bvh_from_motion",
    "find_motion_files",
    "load_bvh",
    "load_motion",
    "parse_bvh",
    "read_bvh",
    "save_motion",
    "use_compiled_reader",
    "write_bvh",
]


__getattr__ = lazy_attributes(__name__, _HOMES)
