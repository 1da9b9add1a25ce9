"""Segment geometry: what of a segment must show, and the box the puppet's segment is.

Points are in the segment's own frame (``segment_from_marker`` places the marker in it),
metres. Used by the virtual studio (:mod:`puppetcap.sim.studio`) to build and frame the
puppet and by the retrieval evaluation to judge which markers a pose shows.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from puppetcap.rig.model import Rig

FloatArray = NDArray[np.float64]

#: White margin around each printed marker, as a fraction of the marker side (each side).
QUIET_ZONE = 0.2


def segment_outline(rig: Rig, s: int) -> FloatArray:
    """Return what must show of segment ``s``, in its frame, shape (6, 3), metres.

    The corners of its marker with the quiet zone, the joint and the bone's end.
    """
    seg = rig.segments[s]
    half_marker = 0.5 * seg.marker_size * (1 + 2 * QUIET_ZONE)
    corners = np.array([[a, b, 0.0, 1.0] for a in (-1, 1) for b in (-1, 1)]) * [
        half_marker,
        half_marker,
        1,
        1,
    ]
    return np.concatenate([(corners @ seg.segment_from_marker.T)[:, :3], [np.zeros(3), seg.end]])


def segment_box(rig: Rig, s: int) -> tuple[FloatArray, FloatArray]:
    """Box centre and half extents in segment ``s``'s frame, the marker face under it."""
    marker = rig.segments[s].segment_from_marker
    points = segment_outline(rig, s)
    lo, hi = points.min(axis=0), points.max(axis=0)
    normal_axis = int(np.argmax(np.abs(marker[:3, 2])))
    face = marker[normal_axis, 3]
    extent = np.maximum(np.abs(lo), np.abs(hi))
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    for axis in range(3):
        if axis == normal_axis:
            depth = max(abs(face) - 0.0005, 0.004)
            centre[axis] = 0.0
            half[axis] = depth
        elif half[axis] < 0.006:
            centre[axis] = 0.0
            half[axis] = max(extent[axis], 0.006)
    return centre, half
