"""Seeded round trips and known answers for the rotation conventions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from puppetcap.skeleton import rotations as rot

ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matrix_round_trip(order: str) -> None:
    rng = np.random.default_rng(1)
    angles = rng.uniform([-np.pi, -np.pi / 2, -np.pi], [np.pi, np.pi / 2, np.pi], (2000, 3))
    back = rot.euler_from_matrix(rot.matrix_from_euler(angles, order), order)
    np.testing.assert_allclose(back, angles, atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_gimbal_lock_reproduces_matrix(order: str) -> None:
    rng = np.random.default_rng(2)
    angles = rng.uniform(-np.pi, np.pi, (200, 3))
    angles[:100, 1] = np.pi / 2
    angles[100:, 1] = -np.pi / 2
    m = rot.matrix_from_euler(angles, order)
    back = rot.euler_from_matrix(m, order)
    np.testing.assert_allclose(rot.matrix_from_euler(back, order), m, atol=1e-9)
    np.testing.assert_allclose(back[:, 2], 0.0)


def test_euler_order_means_left_to_right_product() -> None:
    a = np.array([0.3, -0.2, 1.1])
    expected = (
        rot.matrix_about_axis(2, a[0])
        @ rot.matrix_about_axis(0, a[1])
        @ rot.matrix_about_axis(1, a[2])
    )
    np.testing.assert_allclose(rot.matrix_from_euler(a, "ZXY"), expected)
    # A +90 degree turn about Z maps +X to +Y (right-handed, column vectors).
    np.testing.assert_allclose(
        rot.matrix_about_axis(2, np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15
    )


def test_quaternion_matrix_round_trip_and_product() -> None:
    rng = np.random.default_rng(3)
    q = rot.random_quaternions(5000, rng)
    np.testing.assert_allclose(
        rot.quaternion_from_matrix(rot.matrix_from_quaternion(q)), q, atol=1e-12
    )
    p = rot.random_quaternions(5000, rng)
    np.testing.assert_allclose(
        rot.matrix_from_quaternion(rot.quaternion_multiply(p, q)),
        rot.matrix_from_quaternion(p) @ rot.matrix_from_quaternion(q),
        atol=1e-12,
    )
    v = rng.normal(size=(5000, 3))
    np.testing.assert_allclose(
        rot.quaternion_apply(q, v),
        np.einsum("nij,nj->ni", rot.matrix_from_quaternion(q), v),
        atol=1e-12,
    )


@pytest.mark.parametrize("order", ORDERS)
def test_quaternion_euler_round_trip(order: str) -> None:
    rng = np.random.default_rng(4)
    q = rot.random_quaternions(1000, rng)
    np.testing.assert_allclose(
        rot.quaternion_from_euler(rot.euler_from_quaternion(q, order), order), q, atol=1e-9
    )


def test_slerp_endpoints_and_midpoint_angle() -> None:
    rng = np.random.default_rng(5)
    a, b = rot.random_quaternions(100, rng), rot.random_quaternions(100, rng)
    np.testing.assert_allclose(rot.quaternion_slerp(a, b, np.zeros(100)), a, atol=1e-12)
    np.testing.assert_allclose(
        rot.quaternion_angle(rot.quaternion_slerp(a, b, np.ones(100)), b), 0.0, atol=1e-6
    )
    mid = rot.quaternion_slerp(a, b, np.full(100, 0.5))
    np.testing.assert_allclose(
        rot.quaternion_angle(a, mid), 0.5 * rot.quaternion_angle(a, b), atol=1e-7
    )


def test_angles_between_rotations_agree() -> None:
    rng = np.random.default_rng(6)
    a, b = rot.random_quaternions(500, rng), rot.random_quaternions(500, rng)
    np.testing.assert_allclose(
        rot.quaternion_angle(a, b),
        rot.matrix_angle(rot.matrix_from_quaternion(a), rot.matrix_from_quaternion(b)),
        atol=1e-6,
    )


def test_bad_order_is_rejected() -> None:
    with pytest.raises(ValueError, match="permutation of XYZ"):
        rot.matrix_from_euler([0, 0, 0], "XXY")
