"""Puppet rig definition: segments, joints, markers; loading, validation and saving.

Conventions (the package-wide ones, see :mod:`puppetcap`, plus these):

- Lengths in metres, angles in radians (degrees only in YAML fields named ``*_deg``).
- Segments are topologically ordered: ``rig.parents[s] < s``; segment 0 is the root and
  has a 6-DOF joint (free position and orientation).
- Every segment has its own frame, with the origin at its joint (the point it rotates
  about). At the rig's **rest pose** every ``parent_from_child`` rotation is the identity,
  so all segment frames are parallel to the root's. For a humanoid the rest pose is the
  T-pose and the frame axes are ``x`` = the puppet's left, ``y`` = up, ``z`` = forward (the
  direction the puppet faces).
- ``parent_from_child = (R_joint, t)`` with ``t = segment.position`` (the joint position in
  the parent's frame, metres) and ``R_joint`` the joint rotation: any rotation for a 3-DOF
  joint, ``R(axis, angle)`` for a 1-DOF hinge (the axis has the same coordinates in the
  parent's and the child's frame).
- A marker's frame is OpenCV's (ArUco/AprilTag): origin at the marker centre, ``x`` to the
  right, ``y`` up in the printed image, ``z`` out of the paper. ``segment_from_marker`` places
  it on its segment.
- A segment carries one marker or several (front and side faces of a limb block, a band
  round it): ``marker:`` gives one, ``markers:`` a list of them. The first is the segment's
  **primary** marker (``Segment.marker_id``, ``marker_size``, ``segment_from_marker``: what
  code that knows one marker per segment uses); ``Segment.markers`` holds them all.
  :attr:`Rig.markers` lists every marker of the rig, the primaries first in segment order
  (so index ``s < n_segments`` is segment ``s``'s primary), then the extra ones.

YAML rig files (see the shipped ``humanoid-10.yaml``)::

    name: humanoid-10
    marker_dictionary: 4x4_50          # OpenCV name without DICT_: 4x4_50, apriltag_36h11, ...
    segments:
      - name: pelvis
        parent: null                   # exactly one root, listed first
        joint: {dof: 6}
        position: [0, 0.15, 0]         # root: rest position in the world (metres)
        length: 0.03                   # metres, along `direction`
        direction: [0, 1, 0]           # bone direction in the segment frame (normalised)
        marker: {id: 0, size: 0.025, position: [0, 0.015, 0.02]}  # rotation: 3x3, optional
      - name: forearm_l
        parent: upper_arm_l
        joint: {dof: 1, axis: [0, -1, 0], limits_deg: [0, 150]}
        ...

3-DOF joints may carry ``limits_deg: [[lo, hi], [lo, hi], [lo, hi]]`` on their Euler YXZ
angles (used by the general occlusion solver as soft bounds).
"""

from __future__ import annotations

import importlib.resources
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from puppetcap.io_utils import atomic_write_text
from puppetcap.rig.errors import RigError
from puppetcap.skeleton.model import FloatArray, IntArray
from puppetcap.skeleton.rotations import check_rotation_matrix
from puppetcap.textio import parse_yaml, read_text, stage_errors

#: Marker dictionaries a rig may name (OpenCV's predefined dictionaries, without ``DICT_``).
MARKER_DICTIONARIES = (
    "4x4_50",
    "4x4_100",
    "4x4_250",
    "4x4_1000",
    "5x5_50",
    "5x5_100",
    "5x5_250",
    "5x5_1000",
    "6x6_50",
    "6x6_100",
    "6x6_250",
    "6x6_1000",
    "7x7_50",
    "7x7_100",
    "7x7_250",
    "7x7_1000",
    "aruco_original",
    "apriltag_16h5",
    "apriltag_25h9",
    "apriltag_36h10",
    "apriltag_36h11",
)


@dataclass(frozen=True, eq=False)
class Marker:
    """One printed marker on a segment.

    Attributes
    ----------
    marker_id : int
        Id in the rig's dictionary.
    size : float, metres
        Printed side length of the black square.
    segment_from_marker : ndarray, shape (4, 4)
        Rigid transform of the marker frame into its segment's frame (metres).
    """

    marker_id: int
    size: float
    segment_from_marker: FloatArray


@dataclass(frozen=True, eq=False)
class Segment:
    """One rigid part of the puppet, its joint to the parent and its marker.

    Attributes
    ----------
    name : str
    parent : int
        Index of the parent segment, ``-1`` for the root.
    dof : int
        6 (root only), 3 (ball joint) or 1 (hinge).
    axis : ndarray, shape (3,), unit
        Hinge axis in the parent's (= the child's) frame; ``(0, 0, 0)`` unless ``dof == 1``.
    position : ndarray, shape (3,), metres
        Joint position in the parent segment's frame (root: rest position in the world).
    length : float, metres
        Bone length, from the joint along ``direction``.
    direction : ndarray, shape (3,), unit
        Bone direction in this segment's frame.
    marker_id : int
        Id of the marker on this segment in the rig's dictionary.
    marker_size : float, metres
        Printed side length of the marker's black square.
    segment_from_marker : ndarray, shape (4, 4)
        Rigid transform of the marker frame into this segment's frame (metres).
    limits : ndarray, shape (3, 2) or (1, 2), radians, or None
        Joint limits: YXZ Euler ranges for a 3-DOF joint, the hinge range for 1 DOF.
    extra_markers : tuple of Marker
        Markers on other faces of the segment, after the primary one.
    """

    name: str
    parent: int
    dof: int
    axis: FloatArray
    position: FloatArray
    length: float
    direction: FloatArray
    marker_id: int
    marker_size: float
    segment_from_marker: FloatArray
    limits: FloatArray | None = None
    extra_markers: tuple[Marker, ...] = ()

    @property
    def markers(self) -> tuple[Marker, ...]:
        """Every marker of the segment, the primary first."""
        primary = Marker(self.marker_id, self.marker_size, self.segment_from_marker)
        return (primary, *self.extra_markers)

    @property
    def end(self) -> FloatArray:
        """Bone end point in this segment's frame, shape (3,), metres."""
        out: FloatArray = self.length * self.direction
        return out


@dataclass(frozen=True, eq=False)
class Rig:
    """A puppet: segments in topological order plus the marker dictionary.

    Attributes
    ----------
    name : str
    segments : tuple of Segment
    marker_dictionary : str
        One of :data:`MARKER_DICTIONARIES`.
    source : str
        Where the rig came from (file path or ``builtin:NAME``), for messages.
    """

    name: str
    segments: tuple[Segment, ...]
    marker_dictionary: str
    source: str = ""
    _by_marker: dict[int, int] = field(default_factory=dict, repr=False)
    _markers: list[tuple[int, Marker]] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        """Index the segments by marker id (every marker of every segment)."""
        primaries = [(i, s.markers[0]) for i, s in enumerate(self.segments)]
        extras = [(i, m) for i, s in enumerate(self.segments) for m in s.extra_markers]
        self._markers.clear()
        self._markers.extend(primaries + extras)
        self._by_marker.clear()
        for i, marker in reversed(self._markers):
            self._by_marker[marker.marker_id] = i

    @property
    def n_segments(self) -> int:
        """Number of segments."""
        return len(self.segments)

    @property
    def markers(self) -> tuple[tuple[int, Marker], ...]:
        """Every marker as ``(segment index, Marker)``, the primaries first (module docstring)."""
        return tuple(self._markers)

    @property
    def n_markers(self) -> int:
        """Number of markers on the rig (``n_segments`` when every segment has one)."""
        return len(self._markers)

    @property
    def multi_face(self) -> bool:
        """Whether some segment carries more than one marker."""
        return self.n_markers > self.n_segments

    @property
    def all_marker_ids(self) -> tuple[int, ...]:
        """Id of every marker, in :attr:`markers` order."""
        return tuple(m.marker_id for _, m in self._markers)

    @property
    def marker_segments(self) -> IntArray:
        """Segment of every marker, shape (n_markers,), in :attr:`markers` order."""
        return np.array([s for s, _ in self._markers], dtype=np.int64)

    @property
    def all_segment_from_marker(self) -> FloatArray:
        """Placement of every marker, shape (n_markers, 4, 4), in :attr:`markers` order."""
        return np.stack([m.segment_from_marker for _, m in self._markers])

    def marker(self, marker_id: int) -> Marker | None:
        """Return the rig's marker with id ``marker_id``, or None."""
        for _, m in self._markers:
            if m.marker_id == int(marker_id):
                return m
        return None

    @property
    def names(self) -> tuple[str, ...]:
        """Segment names in order."""
        return tuple(s.name for s in self.segments)

    @property
    def parents(self) -> IntArray:
        """Parent index per segment, shape (n_segments,), ``-1`` for the root."""
        return np.array([s.parent for s in self.segments], dtype=np.int64)

    @property
    def marker_ids(self) -> tuple[int, ...]:
        """Primary marker id per segment, in segment order (:attr:`all_marker_ids`: all)."""
        return tuple(s.marker_id for s in self.segments)

    @property
    def segment_from_marker(self) -> FloatArray:
        """Primary marker placements, shape (n_segments, 4, 4), metres."""
        return np.stack([s.segment_from_marker for s in self.segments])

    def same_skeleton(self, other: Rig) -> bool:
        """Whether ``other`` has this rig's skeleton, whatever markers either carries.

        Same segments (names, parents, joint types and axes, rest directions): joint angles
        of one mean the same on the other (a multi-face rig and its single-marker twin).
        """
        if other.names != self.names:
            return False
        return all(
            a.parent == b.parent
            and a.dof == b.dof
            and np.allclose(a.axis, b.axis)
            and np.allclose(a.direction, b.direction)
            for a, b in zip(other.segments, self.segments, strict=True)
        )

    def index(self, name: str) -> int:
        """Index of the segment called ``name`` (KeyError if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"rig {self.name!r} has no segment named {name!r}") from None

    def segment_of_marker(self, marker_id: int) -> int | None:
        """Index of the segment carrying ``marker_id``, or None if no segment does."""
        return self._by_marker.get(int(marker_id))

    def children(self, segment: int) -> list[int]:
        """Return the indices of the direct children of ``segment``."""
        return [i for i, s in enumerate(self.segments) if s.parent == segment]

    def with_segments(self, segments: tuple[Segment, ...], name: str | None = None) -> Rig:
        """Return a copy with other segments (e.g. calibrated ones); validated."""
        rig = Rig(name or self.name, segments, self.marker_dictionary, self.source)
        validate_rig(rig)
        return rig


def _fail(where: str, field_name: str, expected: str, found: Any) -> RigError:
    return RigError(f"{field_name}: expected {expected}, found {found!r}", path=where)


def _number(where: str, name: str, value: Any, *, positive: bool = False) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (positive and value <= 0):
        what = "a positive number in metres" if positive else "a finite number"
        raise _fail(where, name, what, value)
    return float(value)


def _vector(where: str, name: str, value: Any, *, unit: bool = False) -> FloatArray:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise _fail(where, name, "a list of 3 numbers", value)
    vec = np.array([_number(where, f"{name}[{k}]", v) for k, v in enumerate(value)])
    if unit:
        norm = float(np.linalg.norm(vec))
        if norm < 1e-9:
            raise _fail(where, name, "a non-zero direction", value)
        vec = vec / norm
    return vec


def _rotation(where: str, name: str, value: Any) -> FloatArray:
    rows = value if isinstance(value, list | tuple) else None
    if rows is None or len(rows) != 3:
        raise _fail(where, name, "a 3x3 rotation matrix (3 rows of 3 numbers)", value)
    mat = np.stack([_vector(where, f"{name}[{r}]", row) for r, row in enumerate(rows)])
    rotation = check_rotation_matrix(mat)
    if rotation is None:
        raise _fail(where, name, "an orthonormal rotation matrix with determinant +1", value)
    return rotation


def _limits(where: str, name: str, value: Any, dof: int) -> FloatArray | None:
    if value is None:
        return None
    pairs = [value] if dof == 1 else value
    if not isinstance(pairs, list | tuple) or len(pairs) != (1 if dof == 1 else 3):
        shape = "[lo, hi]" if dof == 1 else "[[lo, hi], [lo, hi], [lo, hi]] (Euler YXZ)"
        raise _fail(where, name, f"{shape} in degrees", value)
    out = np.empty((len(pairs), 2))
    for k, pair in enumerate(pairs):
        sub = name if dof == 1 else f"{name}[{k}]"
        if not isinstance(pair, list | tuple) or len(pair) != 2:
            raise _fail(where, sub, "[lo, hi] in degrees", pair)
        lo, hi = (_number(where, f"{sub}[{i}]", v) for i, v in enumerate(pair))
        if lo > hi:
            raise _fail(where, sub, "lo <= hi", pair)
        out[k] = np.radians([lo, hi])
    return out


def _segment_from_dict(where: str, index: int, data: Any, names: list[str]) -> Segment:
    key = f"segments[{index}]"
    if not isinstance(data, dict):
        raise _fail(where, key, "a mapping with name, parent, joint, ...", data)
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise _fail(where, f"{key}.name", "a non-empty string", name)
    if name in names:
        raise _fail(where, f"{key}.name", "a unique segment name", name)
    parent_name = data.get("parent")
    if index == 0:
        if parent_name is not None:
            raise _fail(where, f"{key}.parent", "null (the first segment is the root)", parent_name)
        parent = -1
    else:
        if parent_name not in names:
            raise _fail(
                where, f"{key}.parent", f"the name of an earlier segment ({names})", parent_name
            )
        parent = names.index(parent_name)
    joint = data.get("joint")
    if not isinstance(joint, dict):
        raise _fail(where, f"{key}.joint", "a mapping with dof (and axis for dof 1)", joint)
    raw_dof = joint.get("dof")
    allowed = (6,) if index == 0 else (1, 3)
    if raw_dof not in allowed:
        raise _fail(where, f"{key}.joint.dof", " or ".join(map(str, allowed)), raw_dof)
    dof = allowed[allowed.index(raw_dof)]
    axis: FloatArray = np.zeros(3)
    if dof == 1:
        axis = _vector(where, f"{key}.joint.axis", joint.get("axis"), unit=True)
    limits = (
        None
        if dof == 6
        else _limits(where, f"{key}.joint.limits_deg", joint.get("limits_deg"), dof)
    )
    position = _vector(where, f"{key}.position", data.get("position"))
    length = _number(where, f"{key}.length", data.get("length"), positive=True)
    direction = _vector(where, f"{key}.direction", data.get("direction"), unit=True)
    markers = _markers_from_dict(where, key, data)
    primary = markers[0]
    return Segment(
        name=name,
        parent=parent,
        dof=dof,
        axis=axis,
        position=position,
        length=length,
        direction=direction,
        marker_id=primary.marker_id,
        marker_size=primary.size,
        segment_from_marker=primary.segment_from_marker,
        limits=limits,
        extra_markers=tuple(markers[1:]),
    )


def _marker_from_dict(where: str, key: str, marker: Any) -> Marker:
    if not isinstance(marker, dict):
        raise _fail(where, key, "a mapping with id, size, position", marker)
    marker_id = marker.get("id")
    if not isinstance(marker_id, int) or isinstance(marker_id, bool) or marker_id < 0:
        raise _fail(where, f"{key}.id", "a non-negative integer", marker_id)
    size = _number(where, f"{key}.size", marker.get("size"), positive=True)
    segment_from_marker = np.eye(4)
    segment_from_marker[:3, 3] = _vector(where, f"{key}.position", marker.get("position"))
    if marker.get("rotation") is not None:
        segment_from_marker[:3, :3] = _rotation(where, f"{key}.rotation", marker.get("rotation"))
    return Marker(marker_id, size, segment_from_marker)


def _markers_from_dict(where: str, key: str, data: dict[str, Any]) -> list[Marker]:
    """Parse the segment's ``marker:`` (one) or ``markers:`` (a list, the primary first)."""
    if "markers" in data:
        if "marker" in data:
            raise _fail(where, f"{key}.markers", "marker or markers, not both", data["markers"])
        raw = data["markers"]
        if not isinstance(raw, list) or not raw:
            raise _fail(where, f"{key}.markers", "a non-empty list of markers", raw)
        return [_marker_from_dict(where, f"{key}.markers[{k}]", m) for k, m in enumerate(raw)]
    return [_marker_from_dict(where, f"{key}.marker", data.get("marker"))]


def rig_from_dict(data: Any, where: str = "<rig>") -> Rig:
    """Build and validate a rig from parsed YAML.

    Parameters
    ----------
    data : dict
        The parsed rig file.
    where : str
        File name for error messages.

    Raises
    ------
    RigError
        Naming the bad field, e.g. ``segments[3].marker.size``.
    """
    if not isinstance(data, dict):
        raise _fail(where, "rig", "a mapping with name, marker_dictionary, segments", data)
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise _fail(where, "name", "a non-empty string", name)
    dictionary = data.get("marker_dictionary")
    if dictionary not in MARKER_DICTIONARIES:
        raise _fail(
            where, "marker_dictionary", f"one of {', '.join(MARKER_DICTIONARIES)}", dictionary
        )
    raw = data.get("segments")
    if not isinstance(raw, list) or not raw:
        raise _fail(where, "segments", "a non-empty list of segments", raw)
    names: list[str] = []
    segments = []
    for i, item in enumerate(raw):
        seg = _segment_from_dict(where, i, item, names)
        names.append(seg.name)
        segments.append(seg)
    rig = Rig(name, tuple(segments), str(dictionary), where)
    validate_rig(rig)
    return rig


def validate_rig(rig: Rig) -> None:
    """Check cross-segment rules (unique marker ids); raise :class:`RigError` otherwise."""
    seen: dict[int, int] = {}
    for i, seg in enumerate(rig.segments):
        for k, marker in enumerate(seg.markers):
            if marker.marker_id in seen:
                field_name = (
                    f"segments[{i}].markers[{k}].id"
                    if seg.extra_markers
                    else f"segments[{i}].marker.id"
                )
                raise _fail(
                    rig.source or rig.name,
                    field_name,
                    f"an id not used by segment {rig.segments[seen[marker.marker_id]].name!r}",
                    marker.marker_id,
                )
            seen[marker.marker_id] = i


def rig_to_dict(rig: Rig) -> dict[str, Any]:
    """Return the YAML-ready mapping of a rig (inverse of :func:`rig_from_dict`)."""

    def vec(v: FloatArray) -> list[float]:
        return [round(float(x), 9) for x in v]

    segments = []
    for seg in rig.segments:
        joint: dict[str, Any] = {"dof": seg.dof}
        if seg.dof == 1:
            joint["axis"] = vec(seg.axis)
        if seg.limits is not None:
            deg = np.degrees(seg.limits)
            joint["limits_deg"] = vec(deg[0])[:2] if seg.dof == 1 else [vec(row)[:2] for row in deg]
        markers: list[dict[str, Any]] = []
        for m in seg.markers:
            marker: dict[str, Any] = {
                "id": m.marker_id,
                "size": round(m.size, 9),
                "position": vec(m.segment_from_marker[:3, 3]),
            }
            if not np.allclose(m.segment_from_marker[:3, :3], np.eye(3), atol=1e-12):
                marker["rotation"] = [vec(row) for row in m.segment_from_marker[:3, :3]]
            markers.append(marker)
        segments.append(
            {
                "name": seg.name,
                "parent": None if seg.parent < 0 else rig.segments[seg.parent].name,
                "joint": joint,
                "position": vec(seg.position),
                "length": round(seg.length, 9),
                "direction": vec(seg.direction),
                **({"markers": markers} if len(markers) > 1 else {"marker": markers[0]}),
            }
        )
    return {"name": rig.name, "marker_dictionary": rig.marker_dictionary, "segments": segments}


def builtin_rig_names() -> tuple[str, ...]:
    """Names of the rigs shipped with puppetcap (``humanoid-10``, ``lamp-4``, ...)."""
    folder = importlib.resources.files("puppetcap.rig") / "builtin"
    return tuple(
        sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))
    )


def load_rig(name_or_path: str | Path) -> Rig:
    """Load a built-in rig by name or a rig YAML file.

    Parameters
    ----------
    name_or_path : str or Path
        A name from :func:`builtin_rig_names` or a path to a YAML file.

    Returns
    -------
    Rig

    Raises
    ------
    RigError
        Unknown name or an invalid field (the message names it).
    TextInputError
        If a path is given that is missing, a folder, not UTF-8 or not YAML.
    """
    text: str
    where: str
    name = str(name_or_path)
    if isinstance(name_or_path, str) and name in builtin_rig_names():
        resource = importlib.resources.files("puppetcap.rig") / "builtin" / f"{name}.yaml"
        text = resource.read_text(encoding="utf-8")
        where = f"builtin:{name}"
    else:
        path = Path(name_or_path)
        if not path.exists() and path.suffix not in (".yaml", ".yml"):
            raise RigError(
                f"unknown rig {name!r}: expected one of {', '.join(builtin_rig_names())} "
                "or a path to a rig .yaml file"
            )
        with stage_errors(RigError):
            text = read_text(path, "a rig file (YAML)")
        where = str(path)
    with stage_errors(RigError):
        data = parse_yaml(text, where, "a rig file (YAML)")
    return rig_from_dict(data, where)


def save_rig(rig: Rig, path: str | Path) -> None:
    """Write ``rig`` as YAML (atomically); :func:`load_rig` reads it back."""
    header = f"# puppetcap rig {rig.name}: metres, radians except *_deg fields\n"
    text = yaml.safe_dump(rig_to_dict(rig), sort_keys=False, default_flow_style=None)
    atomic_write_text(path, header + text)
