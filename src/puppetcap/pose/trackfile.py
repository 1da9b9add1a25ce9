"""The track file: per-frame marker observations (and optionally solved joint angles).

Written by ``puppetcap track`` (the vision stage), read by ``puppetcap rig calibrate`` and
by retrieval. JSON, UTF-8, written atomically. Schema (version 1)::

    {
      "format": "puppetcap-track",
      "version": 1,
      "rig": "humanoid-10",                 # built-in rig name or rig file path
      "fps": 30.0,                          # frames per second (> 0)
      "camera": {...},                      # optional, free-form (intrinsics etc.)
      "frames": [
        {
          "t": 0.0,                         # seconds from the start
          "markers": [
            {"id": 7,                       # marker id in the rig's dictionary
             "rotation": [[...], [...], [...]],   # camera_from_marker rotation, 3x3
             "translation": [x, y, z],      # camera_from_marker translation, metres
             "reprojection_error": 0.4,     # optional, pixels
             "corners": [[u, v], ...]}      # optional: the 4 detected corners, pixels
                                            # (ArUco order), for `rig calibrate`'s corner fit
          ],
          "angles_deg": [[y, x, z], ...],   # optional: one row per rig segment, degrees,
                                            # layout of puppetcap.rig.kinematics; null rows
                                            # for unknown joints
          "states": ["observed", ...]       # optional: one JointState name per segment
        }
      ]
    }

Also read (as ``puppetcap track`` writes them): a frame index ``"frame"`` instead of
``"t"`` (``t = frame / fps``), and ``"joint_angles"`` in the unit named by a top-level
``"angle_units"`` (default ``"radians"``) instead of ``"angles_deg"``; other fields
(``segments``, ``ambiguous`` ...) are ignored, and so are top-level
fields of other names (the studio keeps a take's name there). Each frame's time must
come after the one before it.

Camera frame: OpenCV (x right, y down, z forward from the lens). Marker frame: OpenCV
ArUco/AprilTag (origin at the centre, z out of the paper). In memory angles are radians.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from puppetcap.errors import PuppetcapError
from puppetcap.io_utils import atomic_write_text
from puppetcap.pose.errors import TrackError
from puppetcap.pose.states import JointState
from puppetcap.rig.kinematics import transform
from puppetcap.rig.model import Rig, load_rig
from puppetcap.skeleton.model import FloatArray
from puppetcap.skeleton.rotations import check_rotation_matrix
from puppetcap.textio import read_json, stage_errors

TRACK_FORMAT = "puppetcap-track"
TRACK_VERSION = 1
#: Highest frame rate a track file may declare (frames per second).
MAX_TRACK_FPS = 10000.0
#: Frame times must lie within this many seconds of 0 (about 11 days).
MAX_TRACK_SECONDS = 1e6


@dataclass(frozen=True, eq=False)
class MarkerObservation:
    """One detected marker in one frame.

    Attributes
    ----------
    marker_id : int
    camera_from_marker : ndarray, shape (4, 4), metres
    reprojection_error : float or None, pixels
    corners : ndarray, shape (4, 2), pixels, or None
        The detected corners (ArUco order), if the file has them.
    """

    marker_id: int
    camera_from_marker: FloatArray
    reprojection_error: float | None = None
    corners: FloatArray | None = None


@dataclass(frozen=True, eq=False)
class TrackFrame:
    """Observations (and optional solved angles) of one video frame.

    Attributes
    ----------
    t : float, seconds
    markers : tuple of MarkerObservation
    angles : ndarray, shape (n_segments, 3), radians, or None
        NaN rows for unknown joints.
    states : ndarray, shape (n_segments,), int (JointState), or None
    """

    t: float
    markers: tuple[MarkerObservation, ...]
    angles: FloatArray | None = None
    states: np.ndarray | None = None

    def camera_from_marker(self) -> dict[int, FloatArray]:
        """Marker poses by id, the input of :func:`puppetcap.pose.solve_pose`."""
        return {m.marker_id: m.camera_from_marker for m in self.markers}


@dataclass(frozen=True, eq=False)
class Track:
    """A whole track file.

    Attributes
    ----------
    rig : str
        Rig name or path (as :func:`puppetcap.rig.load_rig` takes it).
    fps : float
    frames : tuple of TrackFrame
    camera : dict, optional
        Free-form camera description (intrinsics etc.), kept as written.
    """

    rig: str
    fps: float
    frames: tuple[TrackFrame, ...]
    camera: dict[str, Any] | None = field(default=None)

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return len(self.frames)


def _fail(path: Path | str, where: str, expected: str, found: Any) -> TrackError:
    text = repr(found)
    if len(text) > 60:
        text = text[:57] + "..."
    return TrackError(f"{where}: expected {expected}, found {text}", path=path, token=where)


def _num(path: Path | str, where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(path, where, "a finite number", value)
    return float(value)


def _matrix(path: Path | str, where: str, value: Any, rows: int, cols: int) -> FloatArray:
    shape = f"{rows}x{cols}" if rows > 1 else f"a list of {cols} numbers"
    if rows == 1:
        value = [value]
    if not isinstance(value, list) or len(value) != rows:
        raise _fail(path, where, shape, value)
    out = np.empty((rows, cols))
    for r, row in enumerate(value):
        if not isinstance(row, list) or len(row) != cols:
            raise _fail(path, where, shape, value if rows == 1 else row)
        for c, v in enumerate(row):
            sub = f"{where}[{r}][{c}]" if rows > 1 else f"{where}[{c}]"
            out[r, c] = _num(path, sub, v)
    return out


def _marker(path: Path | str, where: str, data: Any) -> MarkerObservation:
    if not isinstance(data, dict):
        raise _fail(path, where, "an object with id, rotation, translation", data)
    marker_id = data.get("id")
    if isinstance(marker_id, bool) or not isinstance(marker_id, int) or marker_id < 0:
        raise _fail(path, f"{where}.id", "a non-negative integer", marker_id)
    rot = _matrix(path, f"{where}.rotation", data.get("rotation"), 3, 3)
    rotation = check_rotation_matrix(rot)
    if rotation is None:
        raise _fail(
            path, f"{where}.rotation", "a rotation matrix (orthonormal, det +1)", rot.tolist()
        )
    trans = _matrix(path, f"{where}.translation", data.get("translation"), 1, 3)[0]
    err = data.get("reprojection_error")
    error = None if err is None else _num(path, f"{where}.reprojection_error", err)
    raw_corners = data.get("corners")
    corners = None if raw_corners is None else _matrix(path, f"{where}.corners", raw_corners, 4, 2)
    return MarkerObservation(marker_id, transform(rotation, trans), error, corners)


def _frame(path: Path | str, index: int, data: Any, fps: float, radians: bool) -> TrackFrame:
    where = f"frames[{index}]"
    if not isinstance(data, dict):
        raise _fail(path, where, "an object with t and markers", data)
    if "t" in data or "frame" not in data:
        key = "t"
        t = _num(path, f"{where}.t", data.get("t"))
    else:
        key = "frame"
        t = _num(path, f"{where}.frame", data.get("frame")) / fps
    if not abs(t) <= MAX_TRACK_SECONDS:
        raise _fail(path, f"{where}.{key}", f"a time within {MAX_TRACK_SECONDS:g} s", data[key])
    raw = data.get("markers")
    if not isinstance(raw, list):
        raise _fail(path, f"{where}.markers", "a list of markers", raw)
    markers = tuple(_marker(path, f"{where}.markers[{i}]", m) for i, m in enumerate(raw))
    ids = [m.marker_id for m in markers]
    if len(set(ids)) != len(ids):
        raise _fail(path, f"{where}.markers", "each marker id at most once", ids)
    angles = None
    key = "angles_deg" if data.get("angles_deg") is not None else "joint_angles"
    if data.get(key) is not None:
        rows = data[key]
        if not isinstance(rows, list):
            raise _fail(path, f"{where}.{key}", "a list of [y, x, z] rows or nulls", rows)
        angles = np.full((len(rows), 3), np.nan)
        scale = 1.0 if key == "joint_angles" and radians else np.pi / 180.0
        for r, row in enumerate(rows):
            if row is not None:
                angles[r] = scale * _matrix(path, f"{where}.{key}[{r}]", row, 1, 3)[0]
    states = None
    if data.get("states") is not None:
        names = data["states"]
        valid = [s.name.lower() for s in JointState]
        if not isinstance(names, list) or any(n not in valid for n in names):
            raise _fail(path, f"{where}.states", f"a list of {', '.join(valid)}", names)
        states = np.array([valid.index(n) for n in names], dtype=np.int64)
    return TrackFrame(t, markers, angles, states)


def _check_rows(path: Path, raw: list[Any], frames: tuple[TrackFrame, ...]) -> None:
    """Every frame's angles and states have as many rows as the first frame's that has them."""
    for name, keys in (("angles", ("angles_deg", "joint_angles")), ("states", ("states",))):
        expected = None
        for i, frame in enumerate(frames):
            rows = getattr(frame, name)
            if rows is None:
                continue
            if expected is None:
                expected = len(rows)
            elif len(rows) != expected:
                key = next(k for k in keys if raw[i].get(k) is not None)
                where = f"frames[{i}].{key}"
                raise _fail(path, where, f"{expected} rows, as the frames before", len(rows))


def read_track(path: str | Path) -> Track:
    """Read and validate a track file.

    Raises
    ------
    TrackError
        Naming the bad field, e.g. ``frames[3].markers[0].rotation``.
    TextInputError
        If the file is missing, a folder, not UTF-8 or not JSON.
    """
    path = Path(path)
    with stage_errors(TrackError):
        data = read_json(path, "a track file (JSON written by `puppetcap track`)")
    if not isinstance(data, dict) or data.get("format") != TRACK_FORMAT:
        found = data.get("format") if isinstance(data, dict) else data
        raise _fail(path, "format", f"{TRACK_FORMAT!r}", found)
    if data.get("version") != TRACK_VERSION:
        raise _fail(path, "version", str(TRACK_VERSION), data.get("version"))
    rig = data.get("rig")
    if not isinstance(rig, str) or not rig:
        raise _fail(path, "rig", "a rig name or path", rig)
    fps = _num(path, "fps", data.get("fps"))
    if not 0 < fps <= MAX_TRACK_FPS:
        raise _fail(path, "fps", f"a positive number up to {MAX_TRACK_FPS:g}", fps)
    camera = data.get("camera")
    if camera is not None and not isinstance(camera, dict):
        raise _fail(path, "camera", "an object", camera)
    raw = data.get("frames")
    if not isinstance(raw, list):
        raise _fail(path, "frames", "a list of frames", raw)
    units = data.get("angle_units", "radians")
    if units not in ("radians", "degrees"):
        raise _fail(path, "angle_units", "'radians' or 'degrees'", units)
    frames = tuple(_frame(path, i, f, fps, units == "radians") for i, f in enumerate(raw))
    _check_rows(path, raw, frames)
    for i in range(1, len(frames)):
        if not frames[i].t > frames[i - 1].t:
            key = "t" if "t" in raw[i] else "frame"
            after = f"a time after frames[{i - 1}] ({frames[i - 1].t:g} s)"
            raise _fail(path, f"frames[{i}].{key}", after, raw[i][key])
    return Track(rig, fps, frames, camera)


def _frame_to_dict(frame: TrackFrame) -> dict[str, Any]:
    out: dict[str, Any] = {"t": round(frame.t, 6), "markers": []}
    for m in frame.markers:
        item: dict[str, Any] = {
            "id": m.marker_id,
            "rotation": [[round(float(v), 9) for v in row] for row in m.camera_from_marker[:3, :3]],
            "translation": [round(float(v), 9) for v in m.camera_from_marker[:3, 3]],
        }
        if m.reprojection_error is not None:
            item["reprojection_error"] = round(float(m.reprojection_error), 4)
        if m.corners is not None:
            item["corners"] = [[round(float(v), 3) for v in row] for row in m.corners]
        out["markers"].append(item)
    if frame.angles is not None:
        out["angles_deg"] = [
            None if np.any(np.isnan(row)) else [round(float(v), 6) for v in np.degrees(row)]
            for row in frame.angles
        ]
    if frame.states is not None:
        out["states"] = [JointState(int(s)).name.lower() for s in frame.states]
    return out


def write_track(path: str | Path, track: Track, extra: Mapping[str, Any] | None = None) -> None:
    """Write ``track`` as JSON (atomically); :func:`read_track` reads it back.

    ``extra``: further top-level fields (e.g. the studio's take name), written before
    ``frames``; :func:`read_track` ignores them. They may not replace the track's own.
    """
    data: dict[str, Any] = {
        "format": TRACK_FORMAT,
        "version": TRACK_VERSION,
        "rig": track.rig,
        "fps": track.fps,
    }
    for key, value in (extra or {}).items():
        if key in data or key in ("camera", "frames", "angle_units"):
            raise TrackError(f"extra field {key!r} would replace a track field", token=key)
        data[key] = value
    if track.camera is not None:
        data["camera"] = track.camera
    data["frames"] = [_frame_to_dict(f) for f in track.frames]
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")


def check_track_rig(track: Track, path: str | Path, rig: Rig, against: str) -> None:
    """Refuse a track whose rig is not ``rig`` (same segments and marker ids).

    The track's ``rig`` field names a built-in rig or a rig file; a calibrated copy of a rig
    (other lengths and placements, same segments and markers) matches it. A name that
    cannot be loaded matches nothing.

    Parameters
    ----------
    track : Track
    path : str or Path
        The track file, for messages.
    rig : Rig
        The rig the track is used with.
    against : str
        What ``rig`` belongs to, for messages (``"the database"``, ``"--rig"``).

    Raises
    ------
    TrackError
        Naming the track's ``rig`` field and both rigs.
    """
    try:
        named = load_rig(track.rig)
    except (PuppetcapError, OSError):
        raise TrackError(
            f"rig: the track names rig {track.rig!r}, which is neither a built-in rig nor a "
            f"readable rig file; {against} is of rig {rig.name!r}",
            path=path,
            token="rig",
        ) from None
    if named.names != rig.names or named.marker_ids != rig.marker_ids:
        raise TrackError(
            f"rig: the track is of rig {named.name!r} ({named.n_segments} segments), "
            f"{against} of rig {rig.name!r} ({rig.n_segments} segments)",
            path=path,
            token="rig",
        )
