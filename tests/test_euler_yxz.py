"""Euler YXZ extraction: our convention, round trips, and where the paper's Eq. 1-6 differ."""

from __future__ import annotations

import numpy as np

from puppetcap.pose.euler import (
    euler_yxz_from_matrix,
    matrix_from_euler_yxz,
    paper_euler_from_matrix,
    paper_matrix,
)
from puppetcap.skeleton.rotations import (
    matrix_about_axis,
    matrix_from_quaternion,
    random_quaternions,
)


def test_yxz_means_ry_rx_rz_with_the_written_out_entries() -> None:
    rng = np.random.default_rng(0)
    y, x, z = rng.uniform(-1.5, 1.5, (3, 100))
    r = matrix_about_axis(1, y) @ matrix_about_axis(0, x) @ matrix_about_axis(2, z)
    assert np.allclose(matrix_from_euler_yxz(np.stack([y, x, z], -1)), r)
    assert np.allclose(r[:, 1, 2], -np.sin(x))
    assert np.allclose(r[:, 0, 2], np.sin(y) * np.cos(x))
    assert np.allclose(r[:, 1, 0], np.cos(x) * np.sin(z))
    assert np.allclose(euler_yxz_from_matrix(r), np.stack([y, x, z], -1), atol=1e-12)


def test_round_trip_random_rotations_and_the_singular_case() -> None:
    rng = np.random.default_rng(1)
    mats = matrix_from_quaternion(random_quaternions(2000, rng))
    back = matrix_from_euler_yxz(euler_yxz_from_matrix(mats))
    assert np.max(np.abs(back - mats)) < 1e-12
    # cos x = 0: only y - z (x = +90 deg) or y + z (x = -90 deg) is defined
    for x in (np.pi / 2, -np.pi / 2):
        y, z = rng.uniform(-3, 3, (2, 200))
        m = matrix_from_euler_yxz(np.stack([y, np.full(200, x), z], -1))
        angles = euler_yxz_from_matrix(m)
        assert np.allclose(angles[:, 2], 0.0)
        assert np.allclose(angles[:, 1], x)
        assert np.max(np.abs(matrix_from_euler_yxz(angles) - m)) < 1e-12
        combined = y - z if x > 0 else y + z
        assert np.allclose(np.cos(angles[:, 0] - combined), 1.0)


def test_eq1_is_the_row_vector_form_of_parent_from_child() -> None:
    rng = np.random.default_rng(2)
    camera_from_parent, camera_from_child = matrix_from_quaternion(random_quaternions(2, rng))
    ours = camera_from_parent.T @ camera_from_child  # parent_from_child, column vectors
    # Eq. 1 literally, with our column matrices, is a different rotation ...
    literal = camera_from_child @ np.linalg.inv(camera_from_parent)
    assert not np.allclose(literal, ours, atol=1e-3)
    # ... but with row-vector matrices (M_row = M_col^T) it is ours, transposed
    row = camera_from_child.T @ np.linalg.inv(camera_from_parent.T)
    assert np.allclose(row, ours.T)


def test_printed_eq2_to_4_invert_an_xzy_matrix_not_our_yxz() -> None:
    rng = np.random.default_rng(3)
    tx, tz = rng.uniform(-1.4, 1.4, (2, 500))
    ty = rng.uniform(-1.4, 1.4, 500)
    x_mat = paper_matrix(tx, ty, tz)
    # the exact forms recover the angles of X = Ry(-y) Rz(z) Rx(-x) = (Rx(x) Rz(-z) Ry(y))^T
    exact = paper_euler_from_matrix(x_mat, corrected=True)
    assert np.allclose(exact, np.stack([tx, ty, tz], -1), atol=1e-12)
    column = matrix_about_axis(0, tx) @ matrix_about_axis(2, -tz) @ matrix_about_axis(1, ty)
    assert np.allclose(np.swapaxes(column, -1, -2), x_mat)
    # the printed Eq. 4 (asin(X31) / cos z) is only right when theta_z = 0 ...
    printed = paper_euler_from_matrix(x_mat)
    assert np.allclose(printed[:, [0, 2]], exact[:, [0, 2]], atol=1e-12)
    assert np.max(np.abs(printed[:, 1] - ty)) > 0.1
    flat = paper_euler_from_matrix(paper_matrix(tx, ty, np.zeros(500)))
    assert np.allclose(flat[:, 1], ty, atol=1e-12)
    # ... and cannot return |theta_y| > 90 deg (the case split only flips the sign)
    wide = paper_euler_from_matrix(paper_matrix(0.1, 2.5, 0.0))
    assert abs(wide[1]) <= np.pi / 2 + 1e-12
    assert np.isclose(paper_euler_from_matrix(paper_matrix(0.1, 2.5, 0.0), corrected=True)[1], 2.5)
    # the same printed formulas on our YXZ matrix do not give our angles
    ours = np.stack([ty, tx, tz], -1)
    r = matrix_from_euler_yxz(ours)
    on_ours = paper_euler_from_matrix(r, corrected=True)
    assert np.max(np.abs(on_ours - np.stack([tx, ty, tz], -1))) > 0.1


def test_eq5_6_singular_case_and_its_sign() -> None:
    for tz in (np.pi / 2, -np.pi / 2):
        x_mat = paper_matrix(0.3, 0.0, tz)
        printed = paper_euler_from_matrix(x_mat)
        exact = paper_euler_from_matrix(x_mat, corrected=True)
        assert printed[1] == 0.0 and exact[1] == 0.0
        assert np.isclose(exact[0], 0.3) and np.isclose(printed[0], -0.3)
        assert np.allclose(paper_matrix(*exact), x_mat, atol=1e-12)
        assert not np.allclose(paper_matrix(*printed), x_mat, atol=1e-3)
