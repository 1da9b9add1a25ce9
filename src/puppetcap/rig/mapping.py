"""Pose a rig from motion data: skeleton families, segment mapping, comparable joint angles.

A humanoid rig (segment names ``pelvis``, ``chest``, ``upper_arm_l``, ``forearm_l``,
``upper_arm_r``, ``forearm_r``, ``thigh_l``, ``shin_l``, ``thigh_r``, ``shin_r``; any rig
that uses these names, in any order, with any dimensions) is mapped to the joints of a
motion skeleton. The family is detected from the joint names:

=========  ===========================================  =====================================
family     chest (frame joint, composed from)           upper arm / forearm / thigh / shin
=========  ===========================================  =====================================
cmu-bvh    Spine1 (LowerBack * Spine * Spine1)          LeftArm (LeftShoulder * LeftArm),
                                                        LeftForeArm, LeftUpLeg (LHipJoint *
                                                        LeftUpLeg), LeftLeg
cmu-asf    thorax (lowerback * upperback * thorax)      lhumerus (lclavicle * lhumerus),
                                                        lradius, lfemur (lhipjoint * lfemur),
                                                        ltibia
bandai     Chest (Spine * Chest)                        UpperArm_L (Shoulder_L * UpperArm_L),
                                                        LowerArm_L, UpperLeg_L, LowerLeg_L
mixamo     Spine2 (Spine * Spine1 * Spine2)             LeftArm (LeftShoulder * LeftArm),
                                                        LeftForeArm, LeftUpLeg, LeftLeg
=========  ===========================================  =====================================

(right side likewise; Mixamo names may carry a ``mixamorig:`` style prefix; the pelvis is
``Hips`` / ``root``.) How bones are composed: a segment follows the **world rotation of its
frame joint**, which already contains every intermediate bone between the parent segment's
frame joint and it (forward kinematics multiplies them), so e.g. the chest's
``parent_from_child`` is ``LowerBack * Spine * Spine1`` (as rotations, with the BVH
offsets' rest rotations) and the upper arm's includes the clavicle.

Segment frames in the motion: ``world_from_segment(t) = world_from_joint(t) @
joint_from_segment`` with a constant ``joint_from_segment`` per segment, chosen so that
in the skeleton's **reference pose** the segment frame is the rig's rest frame bent along
the actual bone: its bone axis (``segment.direction``) points along the bone (frame joint
to end joint; the pelvis uses the body frame instead) and its forward axis ``z`` is the
body's forward direction made orthogonal to the bone. The body frame has ``y`` = the
file's up (+y), ``x`` = from the right to the left hip, ``z = x × y`` (forward). The
reference pose is the skeleton's rest (all local rotations zero: the T-pose for CMU BVH,
ASF and Mixamo). Bandai's rest pose is not a T-pose (its bones lie along each joint's
local x); there the reference is the clip's first frame and ``joint_from_segment`` is
rounded to the nearest signed axis permutation, which is exact for its axis-aligned joint
frames. Hinge segments (forearms, shins) take the twist of their relative rotation about
the rig's hinge axis (:func:`puppetcap.rig.kinematics.hinge_angle`), clamped to the hinge
limits, so a database elbow and a puppet elbow give the same kind of number.

The root (pelvis) position follows the motion's pelvis joint, converted to metres and
scaled by puppet leg length / actor leg length, so the puppet walks in proportion.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from puppetcap.rig.errors import MotionMappingError
from puppetcap.rig.kinematics import (
    constrain_rotations,
    forward_kinematics,
    joint_angles_from_rotations,
    joint_quaternions,
    joint_rotations_from_poses,
)
from puppetcap.rig.model import Rig
from puppetcap.skeleton.kinematics import WorldPose
from puppetcap.skeleton.kinematics import forward_kinematics as motion_forward_kinematics
from puppetcap.skeleton.model import FloatArray, Motion, Skeleton, rest_motion
from puppetcap.skeleton.rotations import matrix_from_quaternion

HUMANOID_SEGMENTS = (
    "pelvis",
    "chest",
    "upper_arm_l",
    "forearm_l",
    "upper_arm_r",
    "forearm_r",
    "thigh_l",
    "shin_l",
    "thigh_r",
    "shin_r",
)


@dataclass(frozen=True)
class SegmentJoints:
    """Where a rig segment sits in a motion skeleton.

    Attributes
    ----------
    frame : str
        The joint whose world rotation the segment follows.
    start : str
        The joint at the segment's rig joint (bone start).
    end : str or None
        The joint at the bone's end (None: the pelvis, which uses the body frame).
    """

    frame: str
    start: str
    end: str | None


@dataclass(frozen=True)
class SkeletonFamily:
    """Joint names of one family of motion skeletons.

    Attributes
    ----------
    name : str
    segments : dict of str to SegmentJoints
        Keyed by humanoid segment name.
    left_hip, right_hip : str
        Joints whose positions define the body's left-right axis.
    rounded : bool
        Reference pose is the clip's first frame and ``joint_from_segment`` is rounded to
        a signed axis permutation (for skeletons whose rest pose is not a T-pose).
    """

    name: str
    segments: dict[str, SegmentJoints]
    left_hip: str
    right_hip: str
    rounded: bool = False


def _limbs(
    arm: str, fore: str, hand: str, up: str, leg: str, foot: str
) -> dict[str, SegmentJoints]:
    out = {}
    for side, other in (("l", "Left"), ("r", "Right")):

        def n(t: str, side: str = side, other: str = other) -> str:
            return t.replace("{L}", other).replace("{l}", side).replace("{LU}", side.upper())

        out[f"upper_arm_{side}"] = SegmentJoints(n(arm), n(arm), n(fore))
        out[f"forearm_{side}"] = SegmentJoints(n(fore), n(fore), n(hand))
        out[f"thigh_{side}"] = SegmentJoints(n(up), n(up), n(leg))
        out[f"shin_{side}"] = SegmentJoints(n(leg), n(leg), n(foot))
    return out


FAMILIES: tuple[SkeletonFamily, ...] = (
    SkeletonFamily(
        "bandai",
        {
            "pelvis": SegmentJoints("Hips", "Hips", None),
            "chest": SegmentJoints("Chest", "Spine", "Neck"),
            **_limbs(
                "UpperArm_{LU}",
                "LowerArm_{LU}",
                "Hand_{LU}",
                "UpperLeg_{LU}",
                "LowerLeg_{LU}",
                "Foot_{LU}",
            ),
        },
        "UpperLeg_L",
        "UpperLeg_R",
        rounded=True,
    ),
    SkeletonFamily(
        "cmu-asf",
        {
            "pelvis": SegmentJoints("root", "root", None),
            "chest": SegmentJoints("thorax", "lowerback", "lowerneck"),
            **_limbs("{l}humerus", "{l}radius", "{l}wrist", "{l}femur", "{l}tibia", "{l}foot"),
        },
        "lfemur",
        "rfemur",
    ),
    SkeletonFamily(
        "cmu-bvh",
        {
            "pelvis": SegmentJoints("Hips", "Hips", None),
            "chest": SegmentJoints("Spine1", "LowerBack", "Neck"),
            **_limbs("{L}Arm", "{L}ForeArm", "{L}Hand", "{L}UpLeg", "{L}Leg", "{L}Foot"),
        },
        "LeftUpLeg",
        "RightUpLeg",
    ),
    SkeletonFamily(
        "mixamo",
        {
            "pelvis": SegmentJoints("Hips", "Hips", None),
            "chest": SegmentJoints("Spine2", "Spine", "Neck"),
            **_limbs("{L}Arm", "{L}ForeArm", "{L}Hand", "{L}UpLeg", "{L}Leg", "{L}Foot"),
        },
        "LeftUpLeg",
        "RightUpLeg",
    ),
)


def _strip_prefix(name: str) -> str:
    for sep in (":", "|"):
        if sep in name:
            name = name.rsplit(sep, 1)[1]
    return name[len("mixamorig") :].lstrip("_") if name.startswith("mixamorig") else name


def _needed(family: SkeletonFamily) -> set[str]:
    names = {family.left_hip, family.right_hip}
    for joints in family.segments.values():
        names.update(j for j in (joints.frame, joints.start, joints.end) if j is not None)
    return names


def detect_family(skeleton: Skeleton) -> tuple[SkeletonFamily, dict[str, int]]:
    """Find the skeleton family from joint names.

    Returns
    -------
    family : SkeletonFamily
    index : dict of str to int
        Joint index by the family's (prefix-free) joint name.

    Raises
    ------
    MotionMappingError
        If no family's joints are all present.
    """
    stripped = {_strip_prefix(n): i for i, n in enumerate(skeleton.names)}
    best = None
    for family in FAMILIES:
        if family.name == "cmu-bvh" and "LowerBack" not in stripped:
            continue
        if family.name == "mixamo" and "Spine2" not in stripped:
            continue
        missing = _needed(family) - stripped.keys()
        if not missing:
            return family, stripped
        if best is None or len(missing) < len(best[1]):
            best = (family.name, missing)
    hint = f" (closest: {best[0]}, missing {sorted(best[1])})" if best else ""
    raise MotionMappingError(
        "skeleton not recognised: expected CMU BVH, CMU ASF/AMC, Bandai Namco or Mixamo "
        f"joint names{hint}"
    )


def _signed_permutation(matrix: FloatArray) -> FloatArray:
    best, best_score = np.eye(3), -np.inf
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            cand = np.zeros((3, 3))
            cand[list(perm), range(3)] = signs
            if np.linalg.det(cand) < 0:
                continue
            score = float(np.sum(cand * matrix))
            if score > best_score:
                best, best_score = cand, score
    return best


def _frame_from_axes(
    primary_rig: FloatArray, primary: FloatArray, forward: FloatArray
) -> FloatArray:
    """World rotation mapping rig axis ``primary_rig`` to ``primary`` and z toward ``forward``."""
    p = primary / np.linalg.norm(primary)
    # Target images of the rig basis: build an orthonormal pair in both spaces and match.
    f = forward - (forward @ p) * p
    if np.linalg.norm(f) < 1e-6:
        f = np.array([0.0, 1.0, 0.0]) - p[1] * p
    f = f / np.linalg.norm(f)
    z_rig = np.array([0.0, 0.0, 1.0])
    pr = primary_rig / np.linalg.norm(primary_rig)
    fr = z_rig - (z_rig @ pr) * pr
    if np.linalg.norm(fr) < 1e-6:
        fr = np.array([0.0, 1.0, 0.0]) - pr[1] * pr
    fr = fr / np.linalg.norm(fr)
    world = np.stack([p, f, np.cross(p, f)], axis=-1)
    rig = np.stack([pr, fr, np.cross(pr, fr)], axis=-1)
    out: FloatArray = world @ rig.T
    return out


@dataclass(frozen=True, eq=False)
class MotionMapping:
    """How one motion skeleton drives one rig.

    Attributes
    ----------
    family : str
    frame_joints : ndarray, shape (n_segments,), int
        Motion joint each segment follows.
    joint_from_segment : ndarray, shape (n_segments, 3, 3)
        Constant rotation from the segment frame to its frame joint.
    root_scale : float
        Puppet metres per actor metre for the root position.
    metres_per_unit : float
    """

    family: str
    frame_joints: np.ndarray
    joint_from_segment: FloatArray
    root_scale: float
    metres_per_unit: float


def _body_frame(pos: FloatArray, left: int, right: int) -> FloatArray:
    lateral = pos[left] - pos[right]
    up = np.array([0.0, 1.0, 0.0])
    forward = np.cross(lateral, up)
    forward /= np.linalg.norm(forward)
    lateral = np.cross(up, forward)
    return np.stack([lateral, up, forward], axis=-1)


def motion_mapping(rig: Rig, motion: Motion) -> MotionMapping:
    """Work out how ``motion``'s skeleton drives ``rig`` (see the module docstring).

    Raises
    ------
    MotionMappingError
        If the rig is not a humanoid rig or the skeleton is not recognised.
    """
    missing = [n for n in HUMANOID_SEGMENTS if n not in rig.names]
    if missing or rig.n_segments != len(HUMANOID_SEGMENTS):
        raise MotionMappingError(
            f"rig {rig.name!r} cannot be posed from motion data: expected the humanoid "
            f"segments {', '.join(HUMANOID_SEGMENTS)}, missing {missing or 'none'}"
        )
    family, index = detect_family(motion.skeleton)
    reference = motion.slice_frames(0, 1) if family.rounded else rest_motion(motion.skeleton)
    ref = motion_forward_kinematics(reference)
    pos = ref.positions[0]
    rot = matrix_from_quaternion(ref.rotations[0])
    body = _body_frame(pos, index[family.left_hip], index[family.right_hip])
    forward = body[:, 2]
    frame_joints = np.empty(rig.n_segments, dtype=np.int64)
    joint_from_segment = np.empty((rig.n_segments, 3, 3))
    for s, seg in enumerate(rig.segments):
        joints = family.segments[seg.name]
        j = index[joints.frame]
        frame_joints[s] = j
        if joints.end is None:
            world_from_segment = body
        else:
            bone = pos[index[joints.end]] - pos[index[joints.start]]
            world_from_segment = _frame_from_axes(seg.direction, bone, forward)
        c = rot[j].T @ world_from_segment
        joint_from_segment[s] = _signed_permutation(c) if family.rounded else c
    actor_leg = (
        sum(
            float(
                np.linalg.norm(
                    pos[index[family.segments[n].end or ""]] - pos[index[family.segments[n].start]]
                )
            )
            for n in ("thigh_l", "shin_l")
        )
        * motion.skeleton.metres_per_unit
    )
    rig_leg = rig.segments[rig.index("thigh_l")].length + rig.segments[rig.index("shin_l")].length
    return MotionMapping(
        family.name,
        frame_joints,
        joint_from_segment,
        rig_leg / actor_leg if actor_leg > 0 else 1.0,
        motion.skeleton.metres_per_unit,
    )


@dataclass(frozen=True, eq=False)
class RigPose:
    """A rig posed over frames.

    Attributes
    ----------
    world_from_segment : ndarray, shape (n_frames, n_segments, 4, 4), metres
        In the motion's world frame (its axes, y up), positions scaled to the puppet.
    joint_rotations : ndarray, shape (n_frames, n_segments, 3, 3)
        ``parent_from_child`` (root: ``world_from_root``), hinges constrained.
    joint_angles : ndarray, shape (n_frames, n_segments, 3), radians
        Layout of :mod:`puppetcap.rig.kinematics` (YXZ Euler; hinges ``(angle, 0, 0)``).
    quaternions : ndarray, shape (n_frames, n_segments, 4), (w, x, y, z)
        Of ``joint_rotations``.
    fps : float
    """

    world_from_segment: FloatArray
    joint_rotations: FloatArray
    joint_angles: FloatArray
    quaternions: FloatArray
    fps: float

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.world_from_segment.shape[0])

    def world_from_marker(self, rig: Rig) -> FloatArray:
        """Marker poses, shape (n_frames, n_segments, 4, 4), metres.

        ``world_from_marker = world_from_segment @ segment_from_marker``.
        """
        out: FloatArray = self.world_from_segment @ rig.segment_from_marker
        return out


def rig_pose_from_motion(
    rig: Rig, motion: Motion, mapping: MotionMapping | None = None, pose: WorldPose | None = None
) -> RigPose:
    """Pose the puppet rig like a database motion, frame by frame.

    Parameters
    ----------
    rig : Rig
        A humanoid rig (see the module docstring).
    motion : Motion
        CMU BVH, CMU ASF/AMC, Bandai Namco or Mixamo-style skeleton.
    mapping : MotionMapping, optional
        Reuse a mapping from :func:`motion_mapping` (computed otherwise).
    pose : WorldPose, optional
        The motion's forward kinematics, if already computed.

    Returns
    -------
    RigPose
    """
    mapping = motion_mapping(rig, motion) if mapping is None else mapping
    pose = motion_forward_kinematics(motion) if pose is None else pose
    world_rot = matrix_from_quaternion(pose.rotations[:, mapping.frame_joints])
    world_from_segment_rot = world_rot @ mapping.joint_from_segment
    joint_rot = constrain_rotations(rig, joint_rotations_from_poses(rig, world_from_segment_rot))
    root = pose.positions[:, mapping.frame_joints[0]] * mapping.metres_per_unit * mapping.root_scale
    world_from_segment = forward_kinematics(rig, joint_rot, root)
    return RigPose(
        world_from_segment,
        joint_rot,
        joint_angles_from_rotations(rig, joint_rot),
        joint_quaternions(joint_rot),
        motion.fps,
    )


def joint_angles_from_motion(rig: Rig, motion: Motion) -> FloatArray:
    """Per-frame rig joint angles of a motion, comparable with puppet angles.

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 3), radians
        Layout of :mod:`puppetcap.rig.kinematics`: Euler YXZ of ``parent_from_child`` for
        3-DOF joints (root: ``world_from_root``), ``(hinge, 0, 0)`` for hinges.
    """
    return rig_pose_from_motion(rig, motion).joint_angles


def joint_quaternions_from_motion(rig: Rig, motion: Motion) -> FloatArray:
    """Per-frame ``parent_from_child`` quaternions (w, x, y, z), shape (n_frames, n_segments, 4)."""
    return rig_pose_from_motion(rig, motion).quaternions
