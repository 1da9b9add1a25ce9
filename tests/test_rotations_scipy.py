"""The rotation helpers and the pose kernel's compiled helpers against SciPy's ``Rotation``.

An independent implementation: :class:`scipy.spatial.transform.Rotation` (quaternions
``(x, y, z, w)``, intrinsic Euler orders in upper case). Seeded random rotations, including
the awkward ones (near identity, near 180 degrees, gimbal lock).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from puppetcap.pose import kernel
from puppetcap.skeleton import rotations as rot

ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


def _wxyz(r: Rotation) -> np.ndarray:
    q = r.as_quat()
    q = np.concatenate([q[..., 3:], q[..., :3]], axis=-1)
    return np.where(q[..., :1] < 0, -q, q)


def _same_rotation(a: np.ndarray, b: np.ndarray) -> bool:
    """Quaternion arrays equal up to sign."""
    dot = np.abs(np.sum(a * b, axis=-1))
    return bool(np.all(np.abs(dot - 1.0) < 1e-9))


@pytest.fixture
def rotations() -> Rotation:
    rng = np.random.default_rng(12)
    tricky = Rotation.from_rotvec(
        [[0, 0, 0], [1e-9, 0, 0], [np.pi, 0, 0], [0, np.pi - 1e-7, 0], [1, 1, 1]]
    )
    return Rotation.concatenate([Rotation.random(200, random_state=rng), tricky])


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matrices_and_quaternions_agree_with_scipy(order: str) -> None:
    rng = np.random.default_rng(3)
    angles = rng.uniform(-np.pi, np.pi, size=(300, 3))
    angles[:, 1] = rng.uniform(-1.5, 1.5, size=300)
    expected = Rotation.from_euler(order, angles)
    assert np.allclose(rot.matrix_from_euler(angles, order), expected.as_matrix(), atol=1e-12)
    assert _same_rotation(rot.quaternion_from_euler(angles, order), _wxyz(expected))
    assert _same_rotation(rot.quaternions_from_euler_fast(angles, order), _wxyz(expected))
    back = rot.euler_from_matrix(expected.as_matrix(), order)
    assert np.allclose(back, expected.as_euler(order), atol=1e-9)


@pytest.mark.parametrize("order", ["ZXY", "YXZ", "XYZ"])
def test_euler_at_gimbal_lock_gives_the_same_rotation_as_scipy(order: str) -> None:
    """At an exact lock the returned angles reproduce the matrix (SciPy's, within rounding).

    The matrices come from :func:`matrix_from_euler`: SciPy rounds the zero entries of a
    locked matrix differently (1e-17 instead of 6e-17), and then ``cos(middle)`` comes out
    near 1e-8, above ``GIMBAL_EPS``, and the first and last angles split rounding noise.
    """
    angles = np.array([[0.3, np.pi / 2, -0.2], [-1.0, -np.pi / 2, 0.4]])
    matrix = rot.matrix_from_euler(angles, order)
    assert np.allclose(matrix, Rotation.from_euler(order, angles).as_matrix(), atol=1e-12)
    back = rot.euler_from_matrix(matrix, order)
    assert np.allclose(rot.matrix_from_euler(back, order), matrix, atol=1e-9)


def test_quaternions_agree_with_scipy(rotations: Rotation) -> None:
    matrices = rotations.as_matrix()
    q = rot.quaternion_from_matrix(matrices)
    assert _same_rotation(q, _wxyz(rotations))
    assert np.allclose(rot.matrix_from_quaternion(q), matrices, atol=1e-12)
    other = Rotation.random(len(rotations), random_state=5)
    product = rot.quaternion_multiply(q, _wxyz(other))
    assert _same_rotation(product, _wxyz(rotations * other))
    vectors = np.random.default_rng(6).normal(size=(len(rotations), 3))
    assert np.allclose(rot.quaternion_apply(q, vectors), rotations.apply(vectors), atol=1e-12)
    assert np.allclose(
        rot.quaternion_angle(q, _wxyz(other)), (rotations.inv() * other).magnitude(), atol=1e-7
    )
    assert np.allclose(
        rot.matrix_angle(matrices, other.as_matrix()),
        (rotations.inv() * other).magnitude(),
        atol=1e-6,
    )


def test_axis_angle_agrees_with_scipy(rotations: Rotation) -> None:
    rotvec = rotations.as_rotvec()
    angle = np.linalg.norm(rotvec, axis=-1)
    axis = rotvec / np.where(angle > 0, angle, 1.0)[:, None]
    axis[angle == 0] = [1.0, 0.0, 0.0]
    assert np.allclose(rot.matrix_from_axis_angle(axis, angle), rotations.as_matrix(), atol=1e-12)
    assert _same_rotation(rot.quaternion_from_axis_angle(axis, angle), _wxyz(rotations))


def test_slerp_agrees_with_scipy() -> None:
    from scipy.spatial.transform import Slerp

    ends = Rotation.random(2, random_state=9)
    t = np.linspace(0.0, 1.0, 11)
    expected = Slerp([0.0, 1.0], ends)(t)
    q = _wxyz(ends)
    got = rot.quaternion_slerp(q[0][None], q[1][None], t)
    assert _same_rotation(got, _wxyz(expected))


def test_pose_kernel_exp_log_and_quaternion_agree_with_scipy(rotations: Rotation) -> None:
    for r in rotations:
        v = r.as_rotvec()
        assert np.allclose(kernel._exp(v), r.as_matrix(), atol=1e-12)
        assert _same_rotation(kernel._quat(r.as_matrix()), _wxyz(r))
        if r.magnitude() < np.pi - 1e-6:
            assert np.allclose(kernel._log(r.as_matrix()), v, atol=1e-9)
        else:  # at 180 degrees the axis sign is free: the same rotation
            assert np.allclose(kernel._exp(kernel._log(r.as_matrix())), r.as_matrix(), atol=1e-6)


def test_pose_kernel_hinge_and_swing_agree_with_scipy() -> None:
    rng = np.random.default_rng(21)
    for _ in range(100):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(-np.pi + 1e-6, np.pi - 1e-6)
        hinge = Rotation.from_rotvec(axis * angle)
        assert np.allclose(kernel._axis_angle(axis, angle), hinge.as_matrix(), atol=1e-12)
        assert np.isclose(kernel._hinge_angle(axis, hinge.as_matrix()), angle, atol=1e-9)
        u, v = rng.normal(size=3), rng.normal(size=3)
        swing = kernel._swing(u, v)
        expected, _ = Rotation.align_vectors([v], [u])
        assert np.allclose(swing, expected.as_matrix(), atol=1e-9)
        assert np.isclose(kernel._signed_angle(axis, u, hinge.apply(u)), angle, atol=1e-9)


def test_pose_kernel_euler_yxz_agrees_with_scipy(rotations: Rotation) -> None:
    keep = np.abs(rotations.as_euler("YXZ")[:, 1]) < np.pi / 2 - 1e-4
    for r in rotations[keep]:
        assert np.allclose(kernel._euler_yxz(r.as_matrix()), r.as_euler("YXZ"), atol=1e-9)


def test_check_rotation_matrix_accepts_rotations_and_rejects_the_rest() -> None:
    r = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    assert np.allclose(rot.check_rotation_matrix(r), r, atol=1e-15)
    rounded = np.round(r, 5)  # what a file with 5 decimals holds
    nearest = rot.check_rotation_matrix(rounded)
    assert nearest is not None and np.allclose(nearest @ nearest.T, np.eye(3), atol=1e-15)
    assert np.isclose(np.linalg.det(nearest), 1.0)
    assert rot.check_rotation_matrix(-r) is None  # a reflection: determinant -1
    assert rot.check_rotation_matrix(1.01 * r) is None  # not orthonormal
    assert rot.check_rotation_matrix(np.full((3, 3), np.nan)) is None
    assert rot.check_rotation_matrix(np.eye(4)) is None
