"""Tracking accuracy on virtual-studio renders against their ground truth.

For each clip and each number of hidden markers, the clip is rendered
(:class:`puppetcap.sim.studio.Studio`, markers covered at random, changed once a second)
and run through the frames-to-angles pipeline (:class:`puppetcap.pipeline.PuppetPipeline`)
with the true intrinsics; with a virtual webcam (:class:`puppetcap.sim.webcam.Webcam`) the
frames go through it and the pipeline gets the intrinsics of a calibration with residual
error (:meth:`~puppetcap.sim.webcam.Webcam.calibrated_camera`).

- detection rate: detected markers that the ground truth marks visible, over all visible;
- found rate: markers detected at their true place over all markers not covered on purpose
  (so a marker the puppet's own limbs hide, or one turned away, counts as not found: it
  compares puppets of different proportions, where the detection rate only compares
  detectors);
- false detections: detections that are not a visible marker of the rig at its true place
  (wrong id, a covered marker, or corners more than :data:`FALSE_DETECTION_PX` from the
  true projection);
- corner error: for every detection that is not false, the mean distance of its corners
  from the true projection of the marker's corners (pixels; median and 95th percentile);
- joint angle error: for every non-root joint the tracker reports, the angle of the
  rotation between its ``parent_from_child`` and the true one (degrees); median and 95th
  percentile over frames and joints; ``coverage`` is the fraction of those joints known;
  ``observed_*`` restrict the error to joints whose two markers were both seen (the
  others are the pose stage's occlusion recovery).

A multi-face rig (several markers per segment) is rendered with every marker; hidden
markers are hidden *segments* (all of a segment's markers covered). With ``cameras=2`` the
studio films with a second camera too (:data:`SECOND_CAMERA_DEG` from the first, about the
puppet) and the pipeline fuses both cameras' markers in the first camera's frame, with
the true relative pose (what a stereo calibration gives); the detection and corner counts
pool both cameras.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from puppetcap.capture.ippe import marker_object_points
from puppetcap.formats.io import load_motion
from puppetcap.pipeline.frames import PuppetPipeline
from puppetcap.pose import JointState
from puppetcap.rig.kinematics import joint_rotations_from_angles
from puppetcap.rig.model import Rig
from puppetcap.sim.studio import Studio, StudioSettings
from puppetcap.sim.webcam import Webcam, WebcamSettings

#: A detection farther than this (mean corner distance, pixels) from the truth is false.
FALSE_DETECTION_PX = 5.0

#: Azimuth (degrees) of the second camera from the first, about the puppet.
SECOND_CAMERA_DEG = 60.0
#: Elevation (degrees) of the second camera (looking down on the puppet a little).
SECOND_CAMERA_ELEVATION_DEG = 20.0

#: Shared clips used by default: walk, soccer kick, football throw.
DEFAULT_CLIPS = ("cmu/bvh/10_04.bvh", "cmu/bvh/10_01.bvh", "cmu/bvh/79_91.bvh")


@dataclass(frozen=True)
class TrackingScore:
    """Scores of one condition (all clips pooled)."""

    hidden: int
    frames: int
    detection_rate: float
    false_detections: int
    median_deg: float
    p95_deg: float
    coverage: float
    observed_median_deg: float
    observed_p95_deg: float
    corner_median_px: float = float("nan")
    corner_p95_px: float = float("nan")
    found_rate: float = float("nan")

    def as_dict(self) -> dict[str, float | int]:
        """Return the JSON row."""
        return {
            "hidden": self.hidden,
            "frames": self.frames,
            "detection_rate": round(self.detection_rate, 4),
            "found_rate": round(self.found_rate, 4),
            "false_detections": self.false_detections,
            "median_deg": round(self.median_deg, 3),
            "p95_deg": round(self.p95_deg, 3),
            "coverage": round(self.coverage, 4),
            "observed_median_deg": round(self.observed_median_deg, 3),
            "observed_p95_deg": round(self.observed_p95_deg, 3),
            "corner_median_px": round(self.corner_median_px, 4),
            "corner_p95_px": round(self.corner_p95_px, 4),
        }


def _geodesic_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = (np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@dataclass
class _Tally:
    visible: int = 0
    detected: int = 0
    uncovered: int = 0
    found: int = 0
    false: int = 0
    frames: int = 0
    known: int = 0
    joints: int = 0

    def __post_init__(self) -> None:
        self.errors: list[float] = []
        self.observed_errors: list[float] = []
        self.corner_errors: list[float] = []


def stage_clip(
    rig: Rig,
    motion_path: Path,
    hidden: int,
    settings: StudioSettings,
    max_frames: int,
    first_frame: int = 0,
) -> Studio:
    """Return the studio :func:`evaluate_clip` films: ``max_frames`` frames of the clip.

    The motion's frame 0 (often a T-pose reference) is left out, and then ``first_frame``
    frames at the studio's rate; ``hidden`` markers are covered at random, changed once a
    second.
    """
    motion = load_motion(motion_path)
    start = 1 + round(first_frame * motion.fps / settings.fps)
    motion = motion.slice_frames(start, start + round(max_frames * motion.fps / settings.fps) + 1)
    return Studio(rig, motion, settings, random_hidden=hidden, max_frames=max_frames)


def evaluate_clip(
    rig: Rig,
    motion_path: Path,
    hidden: int,
    settings: StudioSettings,
    max_frames: int,
    tally: _Tally,
    progress: Callable[[], None] | None = None,
    webcam: WebcamSettings | None = None,
    first_frame: int = 0,
    cameras: int = 1,
) -> None:
    """Render and track one clip, adding its counts to ``tally`` (through ``webcam``)."""
    if cameras == 2:
        settings = replace(
            settings,
            second_camera_deg=SECOND_CAMERA_DEG,
            second_camera_elevation_deg=SECOND_CAMERA_ELEVATION_DEG,
        )
    studio = stage_clip(rig, motion_path, hidden, settings, max_frames, first_frame)
    camera = studio.camera
    captures: list[Webcam | None] = [None] * cameras
    if webcam is not None:
        captures = [Webcam(replace(webcam, seed=webcam.seed + c)) for c in range(cameras)]
        camera = captures[0].calibrated_camera(studio.camera)  # type: ignore[union-attr]
    more = tuple(
        (camera, studio.camera_from_world @ np.linalg.inv(camera_from_world))
        for camera_from_world in studio.cameras_from_world[1:cameras]
    )
    pipeline = PuppetPipeline(rig, camera, smooth=False, fps=settings.fps, more_cameras=more)
    cam = studio.camera
    estimated = []
    for images, _ in studio.multi_frames(webcams=captures):
        estimated.append(pipeline.process(*images))
        if progress is not None:
            progress()
    if not studio.ground_truths:
        return
    truth = studio.ground_truths[0]
    row_of = {marker_id: m for m, marker_id in enumerate(rig.all_marker_ids)}
    segment_of_marker = np.array([segment for segment, _ in rig.markers])
    parents = rig.parents
    for k, result in enumerate(estimated):
        tally.frames += 1
        views = result.views or (result.markers,)
        for view, view_truth in zip(views, studio.ground_truths, strict=False):
            visible = view_truth.visible[k]
            tally.visible += int(visible.sum())
            tally.uncovered += int((~view_truth.hidden[k][segment_of_marker]).sum())
            for obs in view.observations:
                m = row_of[obs.detection.marker_id]
                pose = view_truth.camera_from_marker[k, m]
                obj = marker_object_points(rig.markers[m][1].size)
                true_px, _ = cv2.projectPoints(
                    obj,
                    cv2.Rodrigues(pose[:3, :3])[0],
                    pose[:3, 3],
                    cam.camera_matrix,
                    cam.distortion,
                )
                corners = obs.detection.corners
                distance = np.linalg.norm(true_px.reshape(4, 2) - corners, axis=1).mean()
                if view_truth.hidden[k, obs.segment] or distance > FALSE_DETECTION_PX:
                    tally.false += 1
                    continue
                tally.found += 1
                if visible[m]:
                    tally.detected += 1
                    tally.corner_errors.append(float(distance))
        est = result.pose.angles
        child = np.flatnonzero(parents >= 0)
        tally.joints += len(child)
        known = ~np.isnan(est[child]).any(axis=1)
        tally.known += int(known.sum())
        if known.any():
            est_rot = joint_rotations_from_angles(rig, np.nan_to_num(est))[child][known]
            true_rot = joint_rotations_from_angles(rig, truth.joint_angles[k])[child][known]
            errors = _geodesic_deg(est_rot, true_rot)
            tally.errors.extend(errors.tolist())
            observed = np.asarray(result.pose.states)[child][known] == JointState.OBSERVED
            tally.observed_errors.extend(errors[observed].tolist())


def evaluate_tracking(
    rig: Rig,
    motion_paths: list[Path],
    hidden_counts: tuple[int, ...] = (0, 2),
    *,
    settings: StudioSettings | None = None,
    max_frames: int = 60,
    progress: Callable[[], None] | None = None,
    webcam: WebcamSettings | None = None,
    first_frames: tuple[int, ...] = (),
    cameras: int = 1,
) -> list[TrackingScore]:
    """Scores per number of hidden markers, pooled over ``motion_paths``.

    Parameters
    ----------
    rig : Rig
    motion_paths : list of Path
        BVH or AMC clips.
    hidden_counts : tuple of int
    settings : StudioSettings, optional
        Default: 640x480, 30 fps, the studio's default lens, blur and noise.
    max_frames : int
        Frames rendered per clip (from the clip's start, after the reference frame).
    progress : callable, optional
        Called once per tracked frame.
    webcam : WebcamSettings, optional
        Film through this virtual webcam (a new one per clip, seeded by the settings).
    first_frames : tuple of int, optional
        Per clip, the frames (at the studio's rate) skipped before the filmed ones
        (default none).
    cameras : {1, 2}
        Film with one camera or two (see the module docstring).

    Returns
    -------
    list of TrackingScore
    """
    settings = settings or StudioSettings()
    rows = []
    for hidden in hidden_counts:
        tally = _Tally()
        for k, path in enumerate(motion_paths):
            first = first_frames[k] if k < len(first_frames) else 0
            evaluate_clip(
                rig, path, hidden, settings, max_frames, tally, progress, webcam, first, cameras
            )
        errors = np.asarray(tally.errors) if tally.errors else np.full(1, np.nan)
        seen = np.asarray(tally.observed_errors) if tally.observed_errors else np.full(1, np.nan)
        corners = np.asarray(tally.corner_errors) if tally.corner_errors else np.full(1, np.nan)
        rows.append(
            TrackingScore(
                hidden,
                tally.frames,
                tally.detected / max(tally.visible, 1),
                tally.false,
                float(np.median(errors)),
                float(np.percentile(errors, 95)),
                tally.known / max(tally.joints, 1),
                float(np.median(seen)),
                float(np.percentile(seen, 95)),
                float(np.median(corners)),
                float(np.percentile(corners, 95)),
                tally.found / max(tally.uncovered, 1),
            )
        )
    return rows
