"""Forward kinematics and resampling on tiny skeletons with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from puppetcap.skeleton import Motion, Skeleton, forward_kinematics, resample, rest_motion
from puppetcap.skeleton import rotations as rot


def _arm() -> Skeleton:
    return Skeleton(
        names=("root", "shoulder", "elbow"),
        parents=np.array([-1, 0, 1]),
        offsets=np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]]),
        rest_rotations=np.tile([1.0, 0, 0, 0], (3, 1)),
        end_sites={2: np.array([1.0, 0, 0])},
    )


def test_fk_known_answer_two_links() -> None:
    skel = _arm()
    m = rest_motion(skel, 2)
    # Frame 1: shoulder turned +90 deg about Z, so the elbow points along +Y.
    m.local_rotations[1, 1] = rot.quaternion_from_axis_angle([0, 0, 1], np.pi / 2)
    pose = forward_kinematics(m)
    np.testing.assert_allclose(pose.positions[0], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(pose.positions[1], [[0, 0, 0], [1, 0, 0], [1, 1, 0]], atol=1e-12)


def test_fk_rest_rotation_is_applied_before_local_rotation() -> None:
    skel = _arm()
    rest = np.tile([1.0, 0, 0, 0], (3, 1))
    rest[1] = rot.quaternion_from_axis_angle([0, 0, 1], np.pi / 2)
    skel2 = Skeleton(skel.names, skel.parents, skel.offsets, rest)
    pose = forward_kinematics(rest_motion(skel2))
    np.testing.assert_allclose(pose.positions[0, 2], [1, 1, 0], atol=1e-12)


def test_fk_matches_per_frame_matrix_reference() -> None:
    rng = np.random.default_rng(7)
    n_j, n_f = 12, 9
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, n_j)])
    skel = Skeleton(
        tuple(f"j{j}" for j in range(n_j)),
        parents,
        rng.normal(size=(n_j, 3)),
        rot.random_quaternions(n_j, rng),
    )
    m = Motion(
        skel,
        rot.random_quaternions(n_f * n_j, rng).reshape(n_f, n_j, 4),
        rng.normal(size=(n_f, n_j, 3)),
        1 / 30,
    )
    pose = forward_kinematics(m)
    for f in range(n_f):
        world = [np.eye(4) for _ in range(n_j)]
        for j in range(n_j):
            local = np.eye(4)
            local[:3, :3] = rot.matrix_from_quaternion(
                rot.quaternion_multiply(skel.rest_rotations[j], m.local_rotations[f, j])
            )
            local[:3, 3] = m.local_translations[f, j]
            world[j] = local if parents[j] < 0 else world[parents[j]] @ local
            np.testing.assert_allclose(pose.positions[f, j], world[j][:3, 3], atol=1e-9)
            np.testing.assert_allclose(
                rot.matrix_from_quaternion(pose.rotations[f, j]), world[j][:3, :3], atol=1e-9
            )


def test_resample_halves_frame_count_and_interpolates() -> None:
    skel = _arm()
    m = rest_motion(skel, 5, frame_time=1 / 120)
    angles = np.linspace(0, 1, 5)
    m.local_rotations[:, 1] = rot.quaternion_from_axis_angle(np.tile([0, 0, 1.0], (5, 1)), angles)
    m.local_translations[:, 0, 0] = np.linspace(0, 4, 5)
    r = resample(m, 240)
    assert r.n_frames == 9
    assert r.fps == pytest.approx(240)
    _, ang = rot.axis_angle_from_quaternion(r.local_rotations[:, 1])
    np.testing.assert_allclose(ang, np.linspace(0, 1, 9), atol=1e-9)
    np.testing.assert_allclose(r.root_translation[:, 0], np.linspace(0, 4, 9), atol=1e-12)


def test_skeleton_rejects_unsorted_parents() -> None:
    with pytest.raises(ValueError, match="topologically"):
        Skeleton(("a", "b"), np.array([-1, 1]), np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))
