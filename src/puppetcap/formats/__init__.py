"""Motion file formats (stage 1 of the data flow): BVH, ASF/AMC, glTF.

:func:`puppetcap.formats.io.load_motion` and :func:`~puppetcap.formats.io.save_motion`
pick the format from the file extension; :mod:`puppetcap.formats.bvh` reads and writes
BVH exactly as written.
"""

from puppetcap.formats.bvh import (
    BvhFile,
    BvhJoint,
    BvhParseError,
    bvh_from_motion,
    load_bvh,
    parse_bvh,
    read_bvh,
    use_compiled_reader,
    write_bvh,
)
from puppetcap.formats.io import FormatError, find_motion_files, load_motion, save_motion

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
