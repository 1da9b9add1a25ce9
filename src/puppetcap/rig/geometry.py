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


def marker_outline(size: float, segment_from_marker: FloatArray) -> FloatArray:
    """Corners of a marker with its quiet zone, in its segment's frame, shape (4, 3), metres."""
    half_marker = 0.5 * size * (1 + 2 * QUIET_ZONE)
    corners = np.array([[a, b, 0.0, 1.0] for a in (-1, 1) for b in (-1, 1)]) * [
        half_marker,
        half_marker,
        1,
        1,
    ]
    out: FloatArray = (corners @ segment_from_marker.T)[:, :3]
    return out


def segment_outline(rig: Rig, s: int) -> FloatArray:
    """Return what must show of segment ``s``, in its frame, shape (4 n_markers + 2, 3), metres.

    The corners of each of its markers with the quiet zone, the joint and the bone's end.
    """
    seg = rig.segments[s]
    corners = [marker_outline(m.size, m.segment_from_marker) for m in seg.markers]
    return np.concatenate([*corners, [np.zeros(3), seg.end]])


def segment_box(rig: Rig, s: int) -> tuple[FloatArray, FloatArray]:
    """Box centre and half extents in segment ``s``'s frame, each marker's face under it.

    On an axis some marker faces along, the box is symmetric about the bone and reaches
    0.5 mm short of the farthest such marker (the marker lies on its face); on the other
    axes it spans the markers' outlines and the bone.
    """
    seg = rig.segments[s]
    points = segment_outline(rig, s)
    lo, hi = points.min(axis=0), points.max(axis=0)
    faces: dict[int, float] = {}
    for m in seg.markers:
        normal_axis = int(np.argmax(np.abs(m.segment_from_marker[:3, 2])))
        face = abs(float(m.segment_from_marker[normal_axis, 3]))
        faces[normal_axis] = max(faces.get(normal_axis, 0.0), face)
    extent = np.maximum(np.abs(lo), np.abs(hi))
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    for axis in range(3):
        if axis in faces:
            centre[axis] = 0.0
            half[axis] = max(faces[axis] - 0.0005, 0.004)
        elif half[axis] < 0.006:
            centre[axis] = 0.0
            half[axis] = max(extent[axis], 0.006)
    return centre, half
