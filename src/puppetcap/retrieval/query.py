"""Queries from files: a track file (``puppetcap track``) or a BVH/AMC motion.

- Track file (:func:`puppetcap.pose.trackfile.read_track`): each frame's solved angles if the
  file has them (``null`` rows are unknown joints), else the angles solved here from its
  marker poses (:func:`puppetcap.pose.solve_poses`, occlusion recovery included; joints it
  cannot determine are unknown). The root's orientation, relative to the camera there, is
  turned into one relative to the world assuming a level camera facing the puppet
  (:func:`puppetcap.retrieval.features.root_angles_in_world`). Continuous queries are
  smoothed as a recorded track, without lag, if ``smooth`` is on (:func:`puppetcap.pose.
  smoothing.smooth_recorded_angles`; off by default: on top of the tracker's own smoothing
  it flattens fast movement, and through the virtual studio the raw track is found better,
  ``docs/retrieval.md``), then resampled to the database rate
  by nearest frame in time; keyframe queries take every
  frame of a short track (at most :data:`MAX_TRACK_KEYFRAMES`) or ``keyframes`` frames
  spread evenly over a longer one.
- Motion file: converted like a database motion (:func:`puppetcap.motiondb.build.
  motion_angles`), optionally cut to database frames ``A:B``; ``keyframes`` N poses are
  spread evenly over the (cut) motion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppetcap.formats.io import load_motion, require_frames
from puppetcap.motiondb.build import motion_angles
from puppetcap.pose import solve_pose, solve_poses
from puppetcap.pose.smoothing import smooth_recorded_angles
from puppetcap.pose.trackfile import check_track_rig, read_track
from puppetcap.retrieval.errors import RetrievalError
from puppetcap.retrieval.features import root_angles_in_world
from puppetcap.retrieval.search import Query
from puppetcap.rig.model import Rig

#: Default number of key poses taken from a file.
DEFAULT_KEYFRAMES = 5
#: Keyframe tracks up to this many frames use every frame as a key pose.
MAX_TRACK_KEYFRAMES = 20
#: Most frames a query may have (a continuous track resampled to the database rate, or
#: key poses): about 9 hours at 30 fps.
MAX_QUERY_FRAMES = 1_000_000


def keyframe_indices(n_frames: int, n_keyframes: int) -> np.ndarray:
    """``n_keyframes`` indices spread evenly over ``n_frames`` (ends excluded by half a step)."""
    if not 1 <= n_keyframes <= MAX_QUERY_FRAMES:
        raise RetrievalError(
            f"keyframes: expected 1 to {MAX_QUERY_FRAMES}, got {n_keyframes}", token="keyframes"
        )
    if n_frames < 1:
        raise RetrievalError("keyframes: the query has no frames to take them from")
    positions = (np.arange(n_keyframes) + 0.5) * n_frames / n_keyframes
    return np.minimum(np.floor(positions).astype(np.int64), n_frames - 1)


def parse_frames(text: str) -> tuple[int, int]:
    """``"A:B"`` as ``(A, B)`` (database frames, B exclusive)."""
    parts = text.split(":")
    try:
        start, stop = int(parts[0]), int(parts[1])
    except (ValueError, IndexError):
        raise RetrievalError(f"frames A:B expected, got {text!r}", token="frames") from None
    if len(parts) != 2 or not 0 <= start < stop <= 10**12:
        raise RetrievalError(f"frames A:B with 0 <= A < B expected, got {text!r}", token="frames")
    return start, stop


def query_from_motion_file(
    path: str | Path,
    rig: Rig,
    fps: float,
    mode: str,
    keyframes: int | None = None,
    frames: tuple[int, int] | None = None,
) -> Query:
    """Return a query from a BVH/AMC file (see the module docstring)."""
    motion = require_frames(load_motion(path), path, 1, "in a query")
    angles = motion_angles(rig, motion, fps)
    if angles.shape[0] == 0:
        raise RetrievalError("the motion has no frames at the database rate", path=path)
    if frames is not None:
        start, stop = frames
        if start >= angles.shape[0]:
            raise RetrievalError(
                f"frames {start}:{stop} start past the motion's {angles.shape[0]} frames "
                f"at {fps:g} fps",
                path=path,
                token="frames",
            )
        angles = angles[start:stop]
    if mode == "keyframe":
        n = DEFAULT_KEYFRAMES if keyframes is None else keyframes
        angles = angles[keyframe_indices(angles.shape[0], n)]
    return Query(angles, np.ones(angles.shape[:2], dtype=bool), mode)


def query_from_track(
    path: str | Path,
    rig: Rig,
    fps: float,
    mode: str,
    keyframes: int | None = None,
    smooth: bool = False,
) -> Query:
    """Return a query from a track file (see the module docstring)."""
    track = read_track(path)
    check_track_rig(track, path, rig, "the database")
    if not track.frames:
        raise RetrievalError("track file has no frames", path=path)
    n_seg = rig.n_segments
    states: np.ndarray | None = None
    if all(f.angles is not None for f in track.frames):
        angles = np.stack([np.asarray(f.angles, dtype=np.float64) for f in track.frames])
        if all(f.states is not None for f in track.frames):
            for k, f in enumerate(track.frames):
                if f.states is not None and len(f.states) != angles.shape[1]:
                    raise RetrievalError(
                        f"frames[{k}].states: {angles.shape[1]} joint states expected "
                        f"(one per row of its angles), got {len(f.states)}",
                        path=path,
                        token="states",
                    )
            states = np.stack([np.asarray(f.states, dtype=np.int64) for f in track.frames])
    elif rig.multi_face:
        # several markers per segment: every frame's markers fused by the pose stage
        poses = [solve_pose(rig, f.camera_from_marker()) for f in track.frames]
        angles = np.stack([p.angles for p in poses])
        states = np.stack([p.states for p in poses])
    else:
        cfm = np.full((track.n_frames, n_seg, 4, 4), np.nan)
        for k, frame in enumerate(track.frames):
            for marker_id, pose in frame.camera_from_marker().items():
                segment = rig.segment_of_marker(marker_id)
                if segment is not None:
                    cfm[k, segment] = pose
        solved = solve_poses(rig, cfm)
        angles = np.asarray(solved.angles)
        states = np.asarray(solved.states)
    if angles.shape[1:] != (n_seg, 3):
        raise RetrievalError(
            f"angles for {n_seg} segments of rig {rig.name!r} expected, got {angles.shape[1]}",
            path=path,
        )
    # the pose stage gives the root relative to the camera; the database relative to the
    # world: assume a level camera facing the puppet
    angles = angles.copy()
    angles[:, 0] = root_angles_in_world(angles[:, 0])
    known = np.all(np.isfinite(angles), axis=2)
    times = np.array([f.t for f in track.frames])
    if mode == "continuous" and smooth:
        angles = smooth_recorded_angles(rig, angles, times)
    if mode == "continuous":
        span = times[-1] - times[0]
        if not span * fps < MAX_QUERY_FRAMES:
            raise RetrievalError(
                f"frames: the track spans {span:.3g} s, {span * fps:.3g} frames at the "
                f"database's {fps:g} fps; at most {MAX_QUERY_FRAMES} frames",
                path=path,
                token="t",
            )
        wanted = np.arange(0.0, times[-1] - times[0] + 1e-9, 1.0 / fps) + times[0]
        pick = np.clip(np.searchsorted(times, wanted), 0, len(times) - 1)
        earlier = np.clip(pick - 1, 0, len(times) - 1)
        closer = np.abs(times[earlier] - wanted) < np.abs(times[pick] - wanted)
        pick = np.where(closer, earlier, pick)
    elif track.n_frames <= MAX_TRACK_KEYFRAMES and keyframes is None:
        pick = np.arange(track.n_frames)
    else:
        n = DEFAULT_KEYFRAMES if keyframes is None else keyframes
        pick = keyframe_indices(track.n_frames, n)
    angles = np.where(known[..., None], angles, 0.0)[pick]
    return Query(angles, known[pick], mode, None if states is None else states[pick])


def load_query(
    path: str | Path,
    rig: Rig,
    fps: float,
    mode: str,
    keyframes: int | None = None,
    frames: tuple[int, int] | None = None,
    smooth: bool = False,
) -> Query:
    """Return a query from a track file (``.json``) or a motion file (``.bvh``, ``.amc``).

    ``smooth``: a continuous track file is smoothed as a recorded track (off by default;
    motion files are motion capture, never smoothed).
    """
    p = Path(path)
    if p.suffix.lower() == ".json":
        if frames is not None:
            raise RetrievalError("--frames applies to motion files, not track files", path=p)
        return query_from_track(p, rig, fps, mode, keyframes, smooth)
    return query_from_motion_file(p, rig, fps, mode, keyframes, frames)
