"""Posing the rig from database motions: skeleton families, comparable angles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppetcap.formats.gltf import load_gltf_skeleton
from puppetcap.formats.io import load_motion
from puppetcap.rig import (
    detect_family,
    joint_angles_from_motion,
    joint_quaternions_from_motion,
    joint_rotations_from_poses,
    load_rig,
    motion_mapping,
    rig_pose_from_motion,
)
from puppetcap.rig.errors import MotionMappingError
from puppetcap.rig.kinematics import hinge_matrix
from puppetcap.skeleton.model import rest_motion
from puppetcap.skeleton.rotations import quaternion_angle


@pytest.mark.parametrize(
    ("path", "family"),
    [
        ("cmu/bvh/10_04.bvh", "cmu-bvh"),
        ("cmu/asfamc/01_01.amc", "cmu-asf"),
        ("bandai/dataset-1/data/dataset-1_walk_normal_001.bvh", "bandai"),
    ],
)
def test_motion_families_pose_the_rig(data_dir: Path, path: str, family: str) -> None:
    rig = load_rig("humanoid-10")
    motion = load_motion(data_dir / path)
    assert detect_family(motion.skeleton)[0].name == family
    pose = rig_pose_from_motion(rig, motion)
    n = motion.n_frames
    assert pose.world_from_segment.shape == (n, 10, 4, 4)
    assert pose.joint_angles.shape == (n, 10, 3) and np.all(np.isfinite(pose.joint_angles))
    # the rig keeps its own geometry: FK of the joint rotations with the rig's offsets
    assert np.allclose(
        joint_rotations_from_poses(rig, pose.world_from_segment), pose.joint_rotations
    )
    for s, seg in enumerate(rig.segments[1:], start=1):
        p = pose.world_from_segment[:, seg.parent]
        expected = p[:, :3, 3] + np.einsum("fij,j->fi", p[:, :3, :3], seg.position)
        assert np.allclose(pose.world_from_segment[:, s, :3, 3], expected)
        if seg.dof == 1:
            # hinges are pure hinges within their limits
            hinge = hinge_matrix(rig, s, pose.joint_angles[:, s, 0])
            assert np.allclose(hinge, pose.joint_rotations[:, s], atol=1e-9)
            assert np.all(pose.joint_angles[:, s, 0] >= seg.limits[0, 0] - 1e-12)
            assert np.all(pose.joint_angles[:, s, 1:] == 0)
    # a walking or kicking actor bends the knees a lot, and the hips somewhat
    knees = np.degrees(pose.joint_angles[:, [rig.index("shin_l"), rig.index("shin_r")], 0])
    assert knees.max() > 40 and np.median(knees) > 3
    # the puppet stays upright and about its own size: pelvis height within the puppet
    height = pose.world_from_segment[:, 0, 1, 3] - pose.world_from_segment[:, :, 1, 3].min(axis=1)
    assert 0.08 < np.median(height) < 0.2
    world_from_marker = pose.world_from_marker(rig)
    assert np.allclose(world_from_marker, pose.world_from_segment @ rig.segment_from_marker)


def test_bvh_and_asf_of_the_same_trial_give_the_same_angles(data_dir: Path) -> None:
    rig = load_rig("humanoid-10")
    bvh = load_motion(data_dir / "cmu/bvh/01_01.bvh").slice_frames(0, 401)
    amc = load_motion(data_dir / "cmu/asfamc/01_01.amc").slice_frames(0, 400)
    assert motion_mapping(rig, bvh).family == "cmu-bvh"
    q_bvh = joint_quaternions_from_motion(rig, bvh)[1:]  # BVH frame 0 is a reference pose
    q_amc = joint_quaternions_from_motion(rig, amc)
    err = np.degrees(quaternion_angle(q_bvh, q_amc))
    names = list(rig.names)
    limbs = [
        names.index(n) for n in ("forearm_l", "forearm_r", "thigh_l", "shin_l", "thigh_r", "shin_r")
    ]
    assert np.max(err[:, limbs]) < 1e-3
    assert np.max(err[:, 0]) < 1e-3
    # the chest and the upper arms differ by a constant 1.6 deg: BVH's chest bone starts at
    # LowerBack, ASF's at lowerback, and their neck ends differ slightly
    upper = [names.index(n) for n in ("chest", "upper_arm_l", "upper_arm_r")]
    assert np.max(err[:, upper]) < 2.0
    assert np.ptp(err[:, upper], axis=0).max() < 0.05


def test_t_pose_rest_of_cmu_and_mixamo_gives_level_arms(data_dir: Path) -> None:
    rig = load_rig("humanoid-10")
    _, xbot = load_gltf_skeleton(data_dir / "models/Xbot.glb")
    cmu = load_motion(data_dir / "cmu/bvh/10_04.bvh").skeleton
    for skeleton, family in ((xbot.skeleton, "mixamo"), (cmu, None)):
        motion = rest_motion(skeleton)
        if family is not None:
            assert detect_family(skeleton)[0].name == family
        pose = rig_pose_from_motion(rig, motion)
        for side in ("l", "r"):
            s = rig.index(f"upper_arm_{side}")
            direction = pose.world_from_segment[0, s, :3, :3] @ rig.segments[s].direction
            assert abs(direction[1]) < 0.15, direction  # level within ~9 deg
            assert np.degrees(pose.joint_angles[0, rig.index(f"forearm_{side}"), 0]) < 5


def test_rigs_and_skeletons_that_do_not_map(data_dir: Path) -> None:
    motion = load_motion(data_dir / "cmu/bvh/10_04.bvh").slice_frames(0, 2)
    with pytest.raises(MotionMappingError, match="rig 'lamp-4' cannot be posed from motion data"):
        joint_angles_from_motion(load_rig("lamp-4"), motion)
    _, robot = load_gltf_skeleton(data_dir / "models/RobotExpressive.glb")
    with pytest.raises(MotionMappingError, match="skeleton not recognised"):
        motion_mapping(load_rig("humanoid-10"), rest_motion(robot.skeleton))
