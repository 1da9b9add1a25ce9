"""Tune the pose stage's fusion weight against ground truth (a tool, not a benchmark).

``python benchmarks/tune_fusion.py [CLIP ...]`` films each clip in the virtual studio
(40 frames, 0 and 2 hidden segments, ``humanoid-10`` and ``humanoid-10x2``, the second
camera of ``puppetcap eval tracking --cameras 2``), tracks it once with one camera and
once with two, keeps every seen marker (pose, corners, reprojection error), and then
replays only the pose stage (:class:`puppetcap.pose.PoseTracker`) with each candidate
weight. It prints the joint error median / p95 (degrees, as ``eval tracking`` computes
it) per setup and weight. The default clips are the four the weight was tuned on (CMU
10_02, 35_05, 60_02, 79_92); ``eval tracking``'s own clips (10_04, 10_01, 79_91) and
the dance 60_01 were held out (``docs/multiview.md``).

Candidates: the weight before tuning (``side^2 * max(cos, 0.05)``) and
``side^a * (sin^2 + c)`` for a few ``a`` and ``c`` (now: a = 2, c = 0.05); each divided by
``0.3^2 + reprojection^2``. The tracker's search does not depend on the weight, so the
replay gives what the pipeline gives except for its feedback to the tracker (where to
look), which the held-out ``eval tracking`` runs include.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace

import numpy as np

from puppetcap.evaluation.tracking import (
    SECOND_CAMERA_DEG,
    SECOND_CAMERA_ELEVATION_DEG,
    stage_clip,
)
from puppetcap.paths import resolve_data_dir
from puppetcap.pipeline.frames import PuppetFrame, PuppetPipeline
from puppetcap.pose import PoseTracker
from puppetcap.pose.fusion import WEIGHT_CORNER_SIGMA_PX, MarkerSet
from puppetcap.rig import load_rig
from puppetcap.rig.kinematics import joint_rotations_from_angles
from puppetcap.rig.model import Rig
from puppetcap.sim.studio import StudioSettings

TUNING_CLIPS = ("cmu/bvh/10_02.bvh", "cmu/bvh/35_05.bvh", "cmu/bvh/60_02.bvh", "cmu/bvh/79_92.bvh")
FRAMES = 40
RIGS = ("humanoid-10", "humanoid-10x2")


@dataclass(frozen=True)
class View:
    """One camera's seen markers in one frame (in that camera's frame)."""

    ids: np.ndarray
    camera_from_marker: np.ndarray
    side_px: np.ndarray
    reprojection_px: np.ndarray


@dataclass(frozen=True)
class Recording:
    """One clip, rig and hidden count: per frame the views, and the true joint angles."""

    one_camera: list[list[View]]
    two_cameras: list[list[View]]
    camera0_from_camera1: np.ndarray
    true_angles: np.ndarray


def _views(frame: PuppetFrame) -> list[View]:
    out = []
    for view in frame.views or (frame.markers,):
        obs = view.observations
        corners = np.array([o.detection.corners for o in obs]).reshape(-1, 4, 2)
        out.append(
            View(
                np.array([o.detection.marker_id for o in obs], dtype=np.int64),
                np.array([o.pose.camera_from_marker for o in obs]).reshape(-1, 4, 4),
                np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2).mean(axis=1),
                np.array([o.pose.reprojection_error for o in obs]),
            )
        )
    return out


def record(rig: Rig, clip: str, hidden: int) -> Recording:
    """Film and track one clip with one camera and with two (same renders)."""
    settings = replace(
        StudioSettings(),
        second_camera_deg=SECOND_CAMERA_DEG,
        second_camera_elevation_deg=SECOND_CAMERA_ELEVATION_DEG,
    )
    studio = stage_clip(rig, resolve_data_dir() / clip, hidden, settings, FRAMES)
    camera0_from_camera1 = studio.camera_from_world @ np.linalg.inv(studio.cameras_from_world[1])
    one = PuppetPipeline(rig, studio.camera, fps=settings.fps)
    two = PuppetPipeline(
        rig, studio.camera, fps=settings.fps, more_cameras=((studio.camera, camera0_from_camera1),)
    )
    one_camera, two_cameras = [], []
    for images, _ in studio.multi_frames():
        one_camera.append(_views(one.process(images[0])))
        two_cameras.append(_views(two.process(*images)))
    truth = studio.ground_truths[0].joint_angles[: len(one_camera)]
    return Recording(one_camera, two_cameras, camera0_from_camera1, truth)


def weight(view: View, form: str, side_exponent: float, face_on: float) -> np.ndarray:
    """A candidate weight of each marker of ``view``."""
    toward = -view.camera_from_marker[:, :3, 3]
    cos = np.einsum("ki,ki->k", view.camera_from_marker[:, :3, 2], toward)
    cos = np.clip(cos / np.linalg.norm(toward, axis=1), 0.0, 1.0)
    angle = np.maximum(cos, 0.05) if form == "cos" else 1.0 - cos**2 + face_on
    fit = WEIGHT_CORNER_SIGMA_PX**2 + view.reprojection_px**2
    out: np.ndarray = view.side_px**side_exponent * angle / fit
    return out


def joint_errors(rig: Rig, recordings: list[Recording], cameras: int, **form: object) -> np.ndarray:
    """Joint errors (degrees) of the pose stage replayed on ``recordings`` with a weight."""
    child = np.flatnonzero(rig.parents >= 0)
    errors = []
    for rec in recordings:
        tracker = PoseTracker(rig)
        frames = rec.one_camera if cameras == 1 else rec.two_cameras
        for k, views in enumerate(frames):
            sets = [
                MarkerSet(
                    v.ids,
                    v.camera_from_marker
                    if c == 0
                    else rec.camera0_from_camera1 @ v.camera_from_marker,
                    weight(v, **form),  # type: ignore[arg-type]
                )
                for c, v in enumerate(views)
            ]
            angles = tracker.update(MarkerSet.concatenate(sets)).angles
            known = ~np.isnan(angles[child]).any(axis=1)
            est = joint_rotations_from_angles(rig, np.nan_to_num(angles))[child][known]
            true = joint_rotations_from_angles(rig, rec.true_angles[k])[child][known]
            cos = (np.trace(np.swapaxes(est, -1, -2) @ true, axis1=-2, axis2=-1) - 1.0) / 2.0
            errors.extend(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).tolist())
    return np.asarray(errors)


def main(clips: list[str]) -> None:
    forms: list[tuple[str, dict[str, object]]] = [
        ("side^2 cos (before)", dict(form="cos", side_exponent=2.0, face_on=0.0)),
    ]
    forms += [
        (f"side^{a:g} (sin^2 + {c:g})", dict(form="sin", side_exponent=a, face_on=c))
        for a in (0.0, 2.0)
        for c in (0.02, 0.05, 0.2)
    ]
    recorded = {
        (name, hidden): [record(load_rig(name), clip, hidden) for clip in clips]
        for name in RIGS
        for hidden in (0, 2)
    }
    print(f"clips: {', '.join(clips)}; {FRAMES} frames each; joint error median / p95, deg")
    print(f"{'weight':>24} {'rig':>14} {'cameras':>7} {'0 hidden':>12} {'2 hidden':>12}")
    for label, form in forms:
        for name in RIGS:
            for cameras in (1, 2):
                cells = []
                for hidden in (0, 2):
                    e = joint_errors(load_rig(name), recorded[(name, hidden)], cameras, **form)
                    cells.append(f"{np.median(e):.2f} / {np.percentile(e, 95):.1f}")
                print(f"{label:>24} {name:>14} {cameras:>7} {cells[0]:>12} {cells[1]:>12}")


if __name__ == "__main__":
    main(sys.argv[1:] or list(TUNING_CLIPS))
