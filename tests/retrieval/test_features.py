"""Features beyond raw Euler angles (velocities, centered angles), the root's lean, the
index's candidate floor, and the default variant's search equal to the plain reference DTW
on random queries."""

from __future__ import annotations

import numpy as np
import pytest

from puppetcap.motiondb.index import candidate_mask
from puppetcap.retrieval.features import (
    LEVEL_CAMERA_FROM_WORLD,
    VELOCITY_SPAN,
    VELOCITY_WEIGHT,
    compute_features,
    root_angles_in_world,
)
from puppetcap.retrieval.reference import dtw_reference
from puppetcap.retrieval.search import VARIANTS, Query, SearchEngine
from puppetcap.rig.kinematics import (
    EULER_ORDER,
    forward_kinematics,
    joint_rotations_from_angles,
)
from puppetcap.rig.model import load_rig
from puppetcap.skeleton.rotations import euler_from_matrix, matrix_from_euler


def _random_angles(rng: np.random.Generator, n: int, n_segments: int) -> np.ndarray:
    angles = rng.uniform(-np.pi, np.pi, size=(n, n_segments, 3))
    angles[:, :, 1] = rng.uniform(-1.4, 1.4, size=(n, n_segments))
    return angles


def test_directions_are_unit_bones_in_the_root_frame() -> None:
    rig = load_rig("humanoid-10")
    rng = np.random.default_rng(0)
    angles = _random_angles(rng, 6, rig.n_segments)
    direction = compute_features(rig, angles, "direction")
    swing = compute_features(rig, angles, "swing")
    assert direction.shape == swing.shape == (6, rig.n_segments, 3)
    np.testing.assert_allclose(np.linalg.norm(direction, axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(swing, axis=2), 1.0, atol=1e-12)
    # the bone from joint to bone end, seen from the root, is the direction
    rotations = joint_rotations_from_angles(rig, angles)
    rotations[:, 0] = np.eye(3)
    poses = forward_kinematics(rig, rotations, np.zeros(3))
    forearm = rig.index("forearm_l")
    seg = rig.segments[forearm]
    bone = poses[:, forearm, :3, :3] @ (seg.length * seg.direction)
    np.testing.assert_allclose(direction[:, forearm], bone / seg.length, atol=1e-12)
    # the swing does not depend on the parent's rotation, the direction does
    turned = angles.copy()
    turned[:, rig.index("upper_arm_l")] += 0.3
    np.testing.assert_allclose(
        compute_features(rig, turned, "swing")[:, forearm], swing[:, forearm], atol=1e-12
    )
    assert not np.allclose(compute_features(rig, turned, "direction")[:, forearm], bone)


def test_velocity_is_per_clip_and_scaled() -> None:
    rig = load_rig("humanoid-10")
    rng = np.random.default_rng(1)
    first = np.cumsum(rng.normal(0, 0.05, size=(12, rig.n_segments, 3)), axis=0)
    second = np.cumsum(rng.normal(0, 0.05, size=(9, rig.n_segments, 3)), axis=0) + 1.0
    both = np.concatenate([first, second])
    together = compute_features(rig, both, "euler-velocity", (np.array([0, 12]), np.array([12, 9])))
    alone = [compute_features(rig, c, "euler-velocity") for c in (first, second)]
    np.testing.assert_allclose(together, np.concatenate(alone), atol=1e-12)
    assert together.shape == (21, rig.n_segments, 6)
    # an inner frame: central difference over VELOCITY_SPAN frames each side
    k = 5
    wrapped = (first + np.pi) % (2 * np.pi) - np.pi
    step = wrapped[k + VELOCITY_SPAN] - wrapped[k - VELOCITY_SPAN]
    step = (step + np.pi) % (2 * np.pi) - np.pi
    expected = np.clip(step * VELOCITY_WEIGHT / (2 * VELOCITY_SPAN), -np.pi / 2, np.pi / 2)
    np.testing.assert_allclose(alone[0][k, :, 3:], expected, atol=1e-12)
    np.testing.assert_allclose(alone[0][k, :, :3], wrapped[k], atol=1e-12)


def _plain_moving_deviation(values: np.ndarray, window: int) -> np.ndarray:
    """Reference: each frame's deviation from the circular mean of its window, by loops."""
    n = values.shape[0]
    out = np.empty_like(values)
    for f in range(n):
        lo = min(max(f - window // 2, 0), max(n - window, 0))
        part = values[lo : lo + min(window, n)]
        mean = np.arctan2(np.sin(part).sum(axis=0), np.cos(part).sum(axis=0))
        out[f] = (values[f] - mean + np.pi) % (2 * np.pi) - np.pi
    return out


def test_centered_part_drops_a_constant_posture() -> None:
    rig = load_rig("humanoid-10")
    rng = np.random.default_rng(5)
    first = np.cumsum(rng.normal(0, 0.08, size=(40, rig.n_segments, 3)), axis=0)
    second = np.cumsum(rng.normal(0, 0.08, size=(7, rig.n_segments, 3)), axis=0) - 2.0
    both = np.concatenate([first, second])
    clips = (np.array([0, 40]), np.array([40, 7]))
    together = compute_features(rig, both, "euler-centered", clips, center_window=10)
    assert together.shape == (47, rig.n_segments, 6)
    wrapped = (both + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(together[..., :3], wrapped, atol=1e-12)
    # a moving window inside the long clip, the whole clip for the short one
    np.testing.assert_allclose(together[:40, :, 3:], _plain_moving_deviation(first, 10), atol=1e-9)
    np.testing.assert_allclose(together[40:, :, 3:], _plain_moving_deviation(second, 10), atol=1e-9)
    # a style's constant offset (across the wrap too) changes the angles, not the deviation
    offset = rng.uniform(-3.0, 3.0, size=(1, rig.n_segments, 3))
    shifted = compute_features(rig, both + offset, "euler-centered", clips, center_window=10)
    np.testing.assert_allclose(shifted[..., 3:], together[..., 3:], atol=1e-9)
    # a query's mean is over its known frames only: unknown frames' values do not matter
    known = rng.random((12, rig.n_segments)) > 0.3
    query = first[:12].copy()
    a = compute_features(rig, query, "euler-centered", known=known)
    query[~known] = 99.0
    b = compute_features(rig, query, "euler-centered", known=known)
    np.testing.assert_allclose(a[known], b[known], atol=1e-9)
    three = compute_features(rig, both, "euler-centered-velocity", clips, center_window=10)
    np.testing.assert_allclose(three[..., :6], together, atol=1e-12)
    np.testing.assert_allclose(
        three[..., 6:], compute_features(rig, both, "euler-velocity", clips)[..., 3:], atol=1e-12
    )


def test_root_angles_in_world_undo_the_camera() -> None:
    rng = np.random.default_rng(2)
    world = _random_angles(rng, 8, 1)[:, 0]
    world_from_root = matrix_from_euler(world, EULER_ORDER)
    camera_from_world = matrix_from_euler(np.array([0.4, -0.2, 0.1]), EULER_ORDER)
    camera = euler_from_matrix(camera_from_world @ world_from_root, EULER_ORDER)
    camera[3] = np.nan
    back = root_angles_in_world(camera, camera_from_world)
    assert np.all(np.isnan(back[3]))
    keep = np.arange(8) != 3
    np.testing.assert_allclose(
        matrix_from_euler(back[keep], EULER_ORDER), world_from_root[keep], atol=1e-9
    )
    # the level camera looks along -z of the world with y down: an upright root seen by
    # it is a half turn about x
    level = root_angles_in_world(np.array([[0.0, 0.0, np.pi]]))
    np.testing.assert_allclose(
        LEVEL_CAMERA_FROM_WORLD @ matrix_from_euler(level, EULER_ORDER)[0],
        matrix_from_euler(np.array([0.0, 0.0, np.pi]), EULER_ORDER),
        atol=1e-9,
    )


def test_candidate_floor_takes_the_most_similar() -> None:
    rng = np.random.default_rng(3)
    affected = rng.random((40, 10)) < 0.3
    affected[:, 0] = False
    moved = np.zeros(10, dtype=bool)
    moved[[2, 3, 6, 7]] = True
    shared = np.sum(affected & moved, axis=1)
    either = np.sum(affected | moved, axis=1)
    similarity = shared / np.maximum(either, 1)
    strict = float(np.sort(similarity)[-3])
    plain = candidate_mask(affected, moved, strict)
    assert 3 <= plain.sum() < 15
    floored = candidate_mask(affected, moved, strict, min_count=15)
    assert floored.sum() >= 15
    assert np.all(floored[plain])
    assert similarity[floored].min() >= similarity[~floored].max()
    assert np.array_equal(candidate_mask(affected, moved, strict, min_count=2), plain)


@pytest.mark.parametrize("name", ["default", "velocity6-penalty"])
@pytest.mark.parametrize("mode", ["keyframe", "continuous"])
def test_default_search_equals_reference_dtw(engine: SearchEngine, mode: str, name: str) -> None:
    """Root lean, centered angles, (continuous) velocities, part weights and (continuous,
    ``velocity6-penalty``) the step penalty through the compiled search, against the
    textbook DTW on features built here from each clip alone, on random queries (a part
    weight of w is the reference's column listed w times)."""
    rng = np.random.default_rng(4)
    db, rig = engine.db, engine.rig
    variant = VARIANTS[name]
    n = 5 if mode == "keyframe" else 25
    angles = _random_angles(rng, n, rig.n_segments) * 0.6
    known = rng.random((n, rig.n_segments)) > 0.15
    known[:, 1] = True  # every frame keeps a compared joint
    query = Query(angles, known, mode)
    exclude = {r.id for r in db.records[6:]}  # six clips left: reference DTW is slow
    everything = list(db.joint_names[1:])
    found = engine.search(query, variant, 6, joints=everything, exclude=exclude)
    assert found
    kind = variant.feature_kind(mode)
    expected_kind = "euler-centered-velocity" if mode == "continuous" else "euler-centered"
    assert kind == expected_kind
    velocity_weight = {"default": 4, "velocity6-penalty": 6}[name]
    assert variant.part_weights == (1.0, 2.0, velocity_weight)
    columns = [(0, 1), (0, 2)]
    for j in range(1, rig.n_segments):
        columns += [(j, d) for d in range(1 if rig.segments[j].dof == 1 else 3)]
    n_parts = 3 if mode == "continuous" else 2
    repeat = {0: 1, 1: 2, 2: velocity_weight}
    parts = [3 * p for p in range(n_parts) for _ in range(repeat[p])]

    def flat(features: np.ndarray) -> np.ndarray:
        return np.stack([features[:, j, p + d] for p in parts for j, d in columns], axis=1)

    q = flat(compute_features(rig, angles, kind, known=known))[:, :, None]
    q_known = np.stack([known[:, j] for _ in parts for j, _ in columns], axis=1)
    options = variant.dtw_options(mode)
    penalty = 0.1 if name == "velocity6-penalty" and mode == "continuous" else 0.0
    assert options.step_penalty == penalty
    for match in found:
        clip = np.asarray(db.angles(match.motion_id), dtype=np.float64)
        whole = (np.array([0]), np.array([clip.shape[0]]))
        x = flat(compute_features(rig, clip, kind, whole, center_window=engine.center_window))
        ref = dtw_reference(q, q_known, x[:, :, None], options)
        assert match.score == pytest.approx(ref.cost, rel=1e-4, abs=1e-6)
        assert (match.start, match.end) == (ref.start, ref.end)
