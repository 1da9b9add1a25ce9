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

    def __post_init__(self) -> None:
        """Index the segments by marker id."""
        self._by_marker.clear()
        self._by_marker.update({s.marker_id: i for i, s in enumerate(self.segments)})

    @property
    def n_segments(self) -> int:
        """Number of segments (= markers)."""
        return len(self.segments)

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
        """Marker id per segment, in segment order."""
        return tuple(s.marker_id for s in self.segments)

    @property
    def segment_from_marker(self) -> FloatArray:
        """All marker placements, shape (n_segments, 4, 4), metres."""
        return np.stack([s.segment_from_marker for s in self.segments])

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
    marker = data.get("marker")
    if not isinstance(marker, dict):
        raise _fail(where, f"{key}.marker", "a mapping with id, size, position", marker)
    marker_id = marker.get("id")
    if not isinstance(marker_id, int) or isinstance(marker_id, bool) or marker_id < 0:
        raise _fail(where, f"{key}.marker.id", "a non-negative integer", marker_id)
    size = _number(where, f"{key}.marker.size", marker.get("size"), positive=True)
    segment_from_marker = np.eye(4)
    segment_from_marker[:3, 3] = _vector(where, f"{key}.marker.position", marker.get("position"))
    if marker.get("rotation") is not None:
        segment_from_marker[:3, :3] = _rotation(
            where, f"{key}.marker.rotation", marker.get("rotation")
        )
    return Segment(
        name=name,
        parent=parent,
        dof=dof,
        axis=axis,
        position=position,
        length=length,
        direction=direction,
        marker_id=marker_id,
        marker_size=size,
        segment_from_marker=segment_from_marker,
        limits=limits,
    )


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
        if seg.marker_id in seen:
            raise _fail(
                rig.source or rig.name,
                f"segments[{i}].marker.id",
                f"an id not used by segment {rig.segments[seen[seg.marker_id]].name!r}",
                seg.marker_id,
            )
        seen[seg.marker_id] = i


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
        marker: dict[str, Any] = {
            "id": seg.marker_id,
            "size": round(seg.marker_size, 9),
            "position": vec(seg.segment_from_marker[:3, 3]),
        }
        if not np.allclose(seg.segment_from_marker[:3, :3], np.eye(3), atol=1e-12):
            marker["rotation"] = [vec(row) for row in seg.segment_from_marker[:3, :3]]
        segments.append(
            {
                "name": seg.name,
                "parent": None if seg.parent < 0 else rig.segments[seg.parent].name,
                "joint": joint,
                "position": vec(seg.position),
                "length": round(seg.length, 9),
                "direction": vec(seg.direction),
                "marker": marker,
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
        Unknown name, unreadable YAML or an invalid field (the message names it).
    FileNotFoundError
        If a path is given and does not exist.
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
        text = path.read_text(encoding="utf-8")
        where = str(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        raise RigError(
            f"not valid YAML: {getattr(exc, 'problem', exc)}", path=where, line=line
        ) from None
    return rig_from_dict(data, where)


def save_rig(rig: Rig, path: str | Path) -> None:
    """Write ``rig`` as YAML (atomically); :func:`load_rig` reads it back."""
    header = f"# puppetcap rig {rig.name}: metres, radians except *_deg fields\n"
    text = yaml.safe_dump(rig_to_dict(rig), sort_keys=False, default_flow_style=None)
    atomic_write_text(path, header + text)
