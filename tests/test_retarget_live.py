"""Live retargeting: rig joint rotations -> a character's node rotations, frame by frame.

Checked against a plain forward-kinematics version of the same transfer, against known
poses (rest, a bent elbow), and against the offline retargeter on a real CMU motion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppetcap.formats.gltf import GltfSkeleton, load_gltf, skin_skeleton
from puppetcap.formats.io import load_motion
from puppetcap.retarget.core import retarget
from puppetcap.retarget.live import LiveRetargeter
from puppetcap.retarget.mannequin import mannequin_document
from puppetcap.retarget.sources import drop_reference_frame
from puppetcap.retrieval.features import LEVEL_CAMERA_FROM_WORLD
from puppetcap.rig import load_rig
from puppetcap.rig.mapping import joint_quaternions_from_motion
from puppetcap.skeleton.kinematics import resample
from puppetcap.skeleton.rotations import (
    quaternion_apply,
    quaternion_conjugate,
    quaternion_from_axis_angle,
    quaternion_from_matrix,
    quaternion_multiply,
    quaternion_normalize,
)

RIG = load_rig("humanoid-10")
#: The puppet standing upright, facing the camera: camera_from_root = diag(1, -1, -1).
FACING_CAMERA = np.array([0.0, 1.0, 0.0, 0.0])


def characters(data_dir: Path) -> dict[str, GltfSkeleton]:
    out = {"mannequin": skin_skeleton(mannequin_document())}
    for name in ("Xbot", "RobotExpressive", "Michelle"):
        out[name] = skin_skeleton(load_gltf(data_dir / "models" / f"{name}.glb"))
    return out


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def test_fast_path_equals_forward_kinematics(data_dir: Path) -> None:
    rng = np.random.default_rng(7)
    for name, character in characters(data_dir).items():
        live = LiveRetargeter(RIG, character.skeleton, character)
        anchor = quaternion_from_matrix(character.node_parent_from_skeleton_parent[:, :3, :3])
        parents = character.skeleton.parents
        for _ in range(5):
            q = quaternion_normalize(rng.normal(size=(RIG.n_segments, 4)))
            q[rng.integers(1, RIG.n_segments)] = np.nan  # an unknown joint
            fast = live.node_rotations(q)
            world = live.world_rotations(q)
            parent_world = np.where(
                (parents >= 0)[:, None], world[np.maximum(parents, 0)], [1.0, 0.0, 0.0, 0.0]
            )
            slow = quaternion_normalize(
                quaternion_multiply(
                    anchor, quaternion_multiply(quaternion_conjugate(parent_world), world)
                )
            )
            dot = np.abs(np.sum(fast * slow, axis=1))
            assert np.allclose(dot, 1.0, atol=1e-9), name
            bones = live.bone_rotations(q)
            assert list(bones) == list(character.skeleton.names)
            xyzw = np.array(list(bones.values()))
            assert np.allclose(np.abs(np.sum(xyzw[:, [3, 0, 1, 2]] * fast, axis=1)), 1, atol=1e-4)


def test_rest_pose_and_a_bent_elbow_on_the_mannequin() -> None:
    character = skin_skeleton(mannequin_document())
    live = LiveRetargeter(RIG, character.skeleton, character)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (RIG.n_segments, 1))
    q[0] = FACING_CAMERA
    rest = live.node_rotations(q)
    assert np.allclose(rest, [1.0, 0.0, 0.0, 0.0], atol=1e-9)
    # flex the left elbow 90 degrees about the rig's hinge axis: the forearm points forward
    elbow = RIG.index("forearm_l")
    q[elbow] = quaternion_from_axis_angle(RIG.segments[elbow].axis, np.pi / 2)
    world = live.world_rotations(q)
    forearm = character.skeleton.index("LeftLowerArm")
    direction = quaternion_apply(world[forearm], np.array([1.0, 0.0, 0.0]))
    assert np.allclose(direction, [0.0, 0.0, 1.0], atol=1e-9)
    # unknown joints count as rest
    q[3:] = np.nan
    assert np.allclose(live.node_rotations(q), rest, atol=1e-9)


def test_wrong_shape_is_refused() -> None:
    character = skin_skeleton(mannequin_document())
    live = LiveRetargeter(RIG, character.skeleton, character)
    with pytest.raises(ValueError, match="shape"):
        live.node_rotations(np.zeros((3, 4)))


@pytest.mark.parametrize("model", ["mannequin", "Xbot"])
def test_bones_point_where_the_offline_retarget_points_them(data_dir: Path, model: str) -> None:
    """A CMU kick as rig rotations, live, vs the whole motion retargeted offline."""
    character = characters(data_dir)[model]
    motion = resample(drop_reference_frame(load_motion(data_dir / "cmu/bvh/10_01.bvh")), 30.0)
    rig_q = joint_quaternions_from_motion(RIG, motion)
    # the rig's root relative to the world -> relative to a level camera facing the puppet
    camera = quaternion_from_matrix(LEVEL_CAMERA_FROM_WORLD)
    rig_q[:, 0] = quaternion_multiply(camera, rig_q[:, 0])
    live = LiveRetargeter(RIG, character.skeleton, character)
    offline = retarget(motion, character.skeleton, plant=False)
    skel = character.skeleton
    names = {
        "upper arm": ("LeftUpperArm", "LeftLowerArm", "LeftArm", "LeftForeArm"),
        "thigh": ("RightUpperLeg", "RightLowerLeg", "RightUpLeg", "RightLeg"),
        "shin": ("LeftLowerLeg", "LeftFoot", "LeftLeg", "LeftFoot"),
    }
    prefix = "mixamorig:" if model == "Xbot" else ""
    hips = skel.index(f"{prefix}Hips")
    errors: dict[str, list[float]] = {part: [] for part in names}
    for f in range(0, motion.n_frames, 5):
        world = live.world_rotations(rig_q[f])
        for part, (a, b, xa, xb) in names.items():
            ja = skel.index(prefix + (xa if model == "Xbot" else a))
            jb = skel.index(prefix + (xb if model == "Xbot" else b))
            offset = skel.offsets[jb] * skel.metres_per_unit
            live_dir = quaternion_apply(
                quaternion_conjugate(world[hips]), quaternion_apply(world[ja], offset)
            )
            p = offline.world.positions[f]
            off_dir = quaternion_apply(
                quaternion_conjugate(offline.world.rotations[f, hips]), p[jb] - p[ja]
            )
            errors[part].append(float(angle_deg(live_dir, off_dir)))
    for part, values in errors.items():
        assert np.median(values) < 6.0 and np.percentile(values, 95) < 15.0, (part, values)
