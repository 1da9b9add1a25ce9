"""The two IPPE poses of a square marker, and choosing between them."""

from __future__ import annotations

import itertools

import cv2
import numpy as np

from puppetcap.capture.camera import default_camera
from puppetcap.capture.ippe import (
    choose_marker_pose,
    is_ambiguous,
    marker_object_points,
    marker_pose_candidates,
    marker_pose_candidates_batch,
    rotation_angle,
)
from puppetcap.capture.tracking import choose_hypotheses


def _facing(rvec: np.ndarray) -> np.ndarray:
    """A marker rotation facing the camera (z towards it), tilted by ``rvec``."""
    return cv2.Rodrigues(np.asarray(rvec, float))[0] @ np.diag([1.0, -1.0, -1.0])


def _corners(camera, rotation, translation, size, noise, rng) -> np.ndarray:
    projected, _ = cv2.projectPoints(
        marker_object_points(size),
        cv2.Rodrigues(rotation)[0],
        translation,
        camera.camera_matrix,
        camera.distortion,
    )
    return projected.reshape(4, 2) + rng.normal(0, noise, (4, 2))


def test_clear_view_is_not_ambiguous_and_is_recovered() -> None:
    rng = np.random.default_rng(1)
    camera = default_camera(640, 480)
    rotation = _facing([0.6, 0.3, 0.2])
    corners = _corners(camera, rotation, np.array([0.02, -0.01, 0.25]), 0.05, 0.05, rng)
    candidates = marker_pose_candidates(corners, camera, 0.05)
    assert len(candidates) == 2 and not is_ambiguous(candidates)
    best = choose_marker_pose(candidates, reference_rotation=None)
    assert np.degrees(rotation_angle(best.camera_from_marker[:3, :3], rotation)) < 3


def test_small_face_on_noisy_markers_are_resolved_by_the_reference() -> None:
    """Small (about 25 px), nearly face-on, 0.3 px noise: the errors cannot tell; a prior can.

    The prior is the truth turned by about 7 degrees (a previous frame). Choosing by
    reprojection error alone flips the marker (> 20 degrees off) in a good share of cases;
    the prior almost never does.
    """
    rng = np.random.default_rng(7)
    camera = default_camera(640, 480)
    by_error, by_reference = [], []
    for _ in range(200):
        tilt = rng.normal(0, 0.12, 3)
        tilt[2] = rng.uniform(-np.pi, np.pi)
        rotation = _facing(tilt)
        translation = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08), 0.6])
        corners = _corners(camera, rotation, translation, 0.024, 0.3, rng)
        candidates = marker_pose_candidates(corners, camera, 0.024)
        if not is_ambiguous(candidates):
            continue
        jitter = cv2.Rodrigues(rng.normal(0, np.radians(4), 3))[0]
        chosen = choose_marker_pose(candidates, reference_rotation=jitter @ rotation)
        by_error.append(rotation_angle(candidates[0].camera_from_marker[:3, :3], rotation))
        by_reference.append(rotation_angle(chosen.camera_from_marker[:3, :3], rotation))
    flips_error = np.mean(np.degrees(by_error) > 20)
    flips_reference = np.mean(np.degrees(by_reference) > 20)
    assert len(by_error) > 150
    assert flips_error > 0.08
    assert flips_reference < 0.03
    assert np.median(by_reference) < np.median(by_error)


def test_reference_is_ignored_when_the_errors_decide() -> None:
    rng = np.random.default_rng(3)
    camera = default_camera(640, 480)
    rotation = _facing([0.9, 0.0, 0.0])
    corners = _corners(camera, rotation, np.array([0.0, 0.0, 0.2]), 0.05, 0.0, rng)
    candidates = marker_pose_candidates(corners, camera, 0.05)
    wrong = candidates[1].camera_from_marker[:3, :3]
    assert not is_ambiguous(candidates)
    chosen = choose_marker_pose(candidates, reference_rotation=wrong)
    assert chosen is candidates[0]


def test_batched_closed_form_matches_opencv_ippe_square() -> None:
    """Both poses and errors as ``cv2.solvePnPGeneric(SOLVEPNP_IPPE_SQUARE)``, with distortion."""
    rng = np.random.default_rng(11)
    base = default_camera(640, 480)
    camera = type(base)(
        base.camera_matrix, np.array([-0.12, 0.03, 0.001, -0.002, 0.0]), 640, 480, False
    )
    corners, sizes = [], []
    for _ in range(40):
        size = rng.uniform(0.02, 0.06)
        translation = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), 0.5])
        corners.append(
            _corners(camera, _facing(rng.normal(0, 0.5, 3)), translation, size, 0.3, rng)
        )
        sizes.append(size)
    poses, errors = marker_pose_candidates_batch(np.array(corners), camera, np.array(sizes))
    assert poses.shape == (40, 2, 4, 4) and errors.shape == (40, 2)
    assert (errors[:, 0] <= errors[:, 1]).all()
    for k in range(40):
        count, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            marker_object_points(sizes[k]),
            corners[k].reshape(4, 1, 2),
            camera.camera_matrix,
            camera.distortion,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
        order = np.argsort(np.ravel(errs)[:count])
        for mine, theirs in enumerate(order):
            rotation = cv2.Rodrigues(rvecs[theirs])[0]
            assert np.allclose(poses[k, mine, :3, :3], rotation, atol=1e-6)
            assert np.allclose(poses[k, mine, :3, 3], tvecs[theirs].ravel(), atol=1e-7)
            assert abs(errors[k, mine] - np.ravel(errs)[theirs]) < 1e-6


def test_joint_choice_is_the_least_cost_labelling() -> None:
    """Dynamic programming over the tree gives the brute-force optimum on random forests."""
    rng = np.random.default_rng(5)
    for _ in range(30):
        n = int(rng.integers(1, 9))
        parents = np.array([-1] + [int(rng.integers(-1, i)) for i in range(1, n)])
        unary = rng.exponential(1.0, (n, 2))
        pair = {(int(p), c): rng.exponential(3.0, (2, 2)) for c, p in enumerate(parents) if p >= 0}
        choice = choose_hypotheses(parents, unary, pair)

        def cost(labels: tuple[int, ...], unary=unary, pair=pair) -> float:
            total = sum(unary[i, label] for i, label in enumerate(labels))
            return total + sum(v[labels[p], labels[c]] for (p, c), v in pair.items())

        best = min(itertools.product((0, 1), repeat=n), key=cost)
        assert np.isclose(cost(tuple(int(c) for c in choice)), cost(best))
