"""The rig-held refinement of a frame's marker poses (puppetcap.capture.rig_refine).

Synthetic chains with known poses: exact corners bring perturbed starts back to the truth,
the compiled kernel reaches the optimum a plain SciPy minimisation of the same objective
finds, a lone marker ends at its reprojection-only optimum, and with noisy corners the
rig's joints make face-on tilts better than each marker alone. Then the tracker with and
without it on a virtual-studio render.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from puppetcap.capture.camera import default_camera
from puppetcap.capture.ippe import marker_object_points, marker_pose_candidates
from puppetcap.capture.rig_refine import ROBUST_SCALE, RigEdges, refine_marker_poses
from puppetcap.evaluation.tracking import stage_clip
from puppetcap.pipeline.frames import PuppetPipeline
from puppetcap.rig.kinematics import joint_rotations_from_angles
from puppetcap.rig.model import load_rig
from puppetcap.sim.studio import StudioSettings

CAMERA = default_camera(640, 480)
SIZE = 0.025
#: A chest-like star: a centre segment and three children whose joints are 6 cm from the
#: centre's origin along +x, -x and -y; every marker 1 cm in front of its segment's origin.
LINKS = np.array([[0.06, 0.0, 0.0], [-0.06, 0.0, 0.0], [0.0, -0.06, 0.0]])
OFFSET = np.array([0.0, 0.0, 0.01])
N = 1 + len(LINKS)
SIGMAS = {"corner_sigma_px": 0.2, "gap_sigma_m": 0.003, "rigid_sigma_rad": 0.1}


def _pose(rotvec: np.ndarray, translation: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    pose[:3, 3] = translation
    return pose


def _star(rng: np.random.Generator) -> tuple[np.ndarray, RigEdges]:
    """Four markers of a star facing the camera, 0.45 m away, and its edges."""
    centre = _pose(np.array([np.pi, 0.0, 0.0]) + rng.normal(0, 0.3, 3), [0.0, 0.0, 0.45])
    segments = [centre]
    for link in LINKS:
        bend = _pose(rng.normal(0, 0.3, 3), np.zeros(3))
        bend[:3, 3] = link
        segments.append(centre @ bend)
    marker_from_segment = np.eye(4)
    marker_from_segment[:3, 3] = -OFFSET
    camera_from_marker = np.stack([s @ np.linalg.inv(marker_from_segment) for s in segments])
    edges = RigEdges(
        joint_pairs=np.array([[0, k] for k in range(1, N)]),
        joint_in_parent_marker=LINKS + marker_from_segment[:3, 3],
        origin_in_child_marker=np.tile(marker_from_segment[:3, 3], (N - 1, 1)),
        rigid_pairs=np.zeros((0, 2), dtype=np.int64),
        origin_in_first=np.zeros((0, 3)),
        origin_in_other=np.zeros((0, 3)),
        other_from_first=np.zeros((0, 3, 3)),
    )
    return camera_from_marker, edges


def _project(camera_from_marker: np.ndarray) -> np.ndarray:
    obj = marker_object_points(SIZE)
    out = []
    for pose in camera_from_marker:
        image, _ = cv2.projectPoints(
            obj, cv2.Rodrigues(pose[:3, :3])[0], pose[:3, 3], CAMERA.camera_matrix,
            CAMERA.distortion,
        )  # fmt: skip
        out.append(image.reshape(4, 2))
    return np.stack(out)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = (
        np.trace(np.swapaxes(a[..., :3, :3], -1, -2) @ b[..., :3, :3], axis1=-2, axis2=-1) - 1
    ) / 2
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _reference_cost(x: np.ndarray, corners: np.ndarray, edges: RigEdges) -> float:
    """The refinement's objective written plainly (rotation vectors and translations)."""
    poses = np.stack([_pose(x[6 * k : 6 * k + 3], x[6 * k + 3 : 6 * k + 6]) for k in range(N)])
    total = float((((_project(poses) - corners) / SIGMAS["corner_sigma_px"]) ** 2).sum())
    for (a, b), q, o in zip(
        edges.joint_pairs, edges.joint_in_parent_marker, edges.origin_in_child_marker, strict=True
    ):
        gap = poses[a, :3, :3] @ q + poses[a, :3, 3] - poses[b, :3, :3] @ o - poses[b, :3, 3]
        norm2 = float(((gap / SIGMAS["gap_sigma_m"]) ** 2).sum())
        total += ROBUST_SCALE**2 * np.log1p(norm2 / ROBUST_SCALE**2)
    return total


def test_exact_corners_bring_perturbed_starts_back_to_the_truth() -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        truth, edges = _star(rng)
        start = np.stack(
            [p @ _pose(rng.normal(0, 0.05, 3), rng.normal(0, 0.003, 3)) for p in truth]
        )
        refined, error = refine_marker_poses(
            start, _project(truth), np.full(N, SIZE), CAMERA, edges, **SIGMAS
        )
        assert _angle_deg(refined, truth).max() < 1e-3
        assert np.abs(refined[:, :3, 3] - truth[:, :3, 3]).max() < 1e-6
        assert error.max() < 1e-4


def test_the_kernel_reaches_the_plain_objectives_optimum() -> None:
    rng = np.random.default_rng(1)
    truth, edges = _star(rng)
    corners = _project(truth) + rng.normal(0, 0.3, (N, 4, 2))
    refined, _ = refine_marker_poses(truth, corners, np.full(N, SIZE), CAMERA, edges, **SIGMAS)
    x_kernel = np.concatenate(
        [np.concatenate([Rotation.from_matrix(p[:3, :3]).as_rotvec(), p[:3, 3]]) for p in refined]
    )
    x_start = np.concatenate(
        [np.concatenate([Rotation.from_matrix(p[:3, :3]).as_rotvec(), p[:3, 3]]) for p in truth]
    )
    plain = minimize(_reference_cost, x_start, args=(corners, edges), method="BFGS",
                     options={"gtol": 1e-8, "maxiter": 5000})  # fmt: skip
    kernel_cost = _reference_cost(x_kernel, corners, edges)
    assert kernel_cost <= plain.fun * (1 + 1e-4), (kernel_cost, plain.fun)
    assert kernel_cost < 0.9 * _reference_cost(x_start, corners, edges)
    plain_poses = np.stack(
        [_pose(plain.x[6 * k : 6 * k + 3], plain.x[6 * k + 3 : 6 * k + 6]) for k in range(N)]
    )
    assert _angle_deg(refined, plain_poses).max() < 0.05


def test_a_lone_marker_ends_at_its_reprojection_optimum() -> None:
    rng = np.random.default_rng(2)
    truth, _ = _star(rng)
    corners = _project(truth[:1]) + rng.normal(0, 0.3, (1, 4, 2))
    start = marker_pose_candidates(corners[0], CAMERA, SIZE)[0].camera_from_marker[None]
    no_edges = RigEdges(
        np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)),
        np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)),
    )  # fmt: skip
    refined, _ = refine_marker_poses(start, corners, np.array([SIZE]), CAMERA, no_edges, **SIGMAS)
    ok, rvec, tvec = cv2.solvePnP(
        marker_object_points(SIZE), corners[0], CAMERA.camera_matrix, CAMERA.distortion,
        cv2.Rodrigues(start[0, :3, :3])[0], start[0, :3, 3].copy(), True, cv2.SOLVEPNP_ITERATIVE,
    )  # fmt: skip
    assert ok
    assert _angle_deg(refined[0], _pose(rvec.ravel(), tvec.ravel())) < 0.05
    assert np.abs(refined[0, :3, 3] - tvec.ravel()).max() < 1e-5


def test_joints_steady_noisy_face_on_tilts() -> None:
    rng = np.random.default_rng(3)
    alone, held = [], []
    for _ in range(40):
        truth, edges = _star(rng)
        corners = _project(truth) + rng.normal(0, 0.3, (N, 4, 2))
        # the IPPE hypothesis nearer the truth (the tracker's choice settles the flip)
        start = np.stack(
            [
                min(
                    (h.camera_from_marker for h in marker_pose_candidates(c, CAMERA, SIZE)),
                    key=lambda pose, true=true: float(_angle_deg(pose, true)),
                )
                for c, true in zip(corners, truth, strict=True)
            ]
        )
        # each marker alone: its reprojection optimum (no rig edges)
        empty = RigEdges(
            np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)),
            np.zeros((0, 2), dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)),
            np.zeros((0, 3, 3)),
        )  # fmt: skip
        single, _ = refine_marker_poses(start, corners, np.full(N, SIZE), CAMERA, empty, **SIGMAS)
        refined, _ = refine_marker_poses(start, corners, np.full(N, SIZE), CAMERA, edges, **SIGMAS)
        # the centre: its tilt moves its three joints by 6 cm levers
        alone.append(float(_angle_deg(single[0], truth[0])))
        held.append(float(_angle_deg(refined[0], truth[0])))
    rms_alone, rms_held = (float(np.sqrt(np.mean(np.square(e)))) for e in (alone, held))
    assert rms_held < 0.8 * rms_alone, (rms_held, rms_alone)  # measured 3.0 against 4.4


@pytest.mark.parametrize("rig_name", ["humanoid-10", "humanoid-10x2"])
def test_the_tracker_is_steadier_with_it_on_a_studio_render(data_dir: Path, rig_name: str) -> None:
    rig = load_rig(rig_name)
    studio = stage_clip(rig, data_dir / "cmu" / "bvh" / "10_04.bvh", 0, StudioSettings(), 20)
    frames = [images for images, _ in studio.multi_frames(webcams=[None])]
    truth = studio.ground_truths[0]
    child = np.flatnonzero(rig.parents >= 0)
    p95 = {}
    for refine in (False, True):
        pipeline = PuppetPipeline(rig, studio.camera, smooth=False, fps=30.0)
        pipeline.markers.rig_refinement = refine
        errors = []
        for k, images in enumerate(frames):
            angles = pipeline.process(*images).pose.angles
            known = ~np.isnan(angles[child]).any(axis=1)
            est = joint_rotations_from_angles(rig, np.nan_to_num(angles))[child][known]
            true = joint_rotations_from_angles(rig, truth.joint_angles[k])[child][known]
            errors.extend(_angle_deg(est, true).tolist())
        p95[refine] = float(np.percentile(errors, 95))
    # measured on 40 frames: p95 8.7 -> 4.1 deg (humanoid-10), 8.5 -> 4.3 (humanoid-10x2)
    assert p95[True] < 0.8 * p95[False], p95
