"""Rest-pose-aware motion transfer between two humanoid skeletons.

Conventions this module relies on (see :mod:`puppetcap`): +Y is up in both the source and
the target world (BVH and glTF both use it); quaternions ``(w, x, y, z)``; world
positions in metres inside this module (each skeleton's ``metres_per_unit`` converts).

Method, for every canonical joint ``c`` mapped in both skeletons
(:mod:`puppetcap.retarget.bone_map`):

1. The source world is turned about +Y so that its rest pose faces the way the target's
   rest pose faces (facing = ``cross(left_hip - right_hip, up)``).
2. ``align[c]`` is the smallest rotation that turns the target's rest bone direction
   (joint to its canonical child) onto the source's rest bone direction; it makes the
   target's rest pose look like the source's (A-pose arms become T-pose arms). For the
   hips it is the rotation between the two pelvis frames (up the spine, towards the left
   hip), so a rest pose lying along one axis is stood up too.
3. The target's world orientation is
   ``world[c] = source_world[c] * source_rest_world[c]^-1 * align[c] * target_rest_world[c]``:
   the source's world-space change from its rest pose, applied to the aligned target rest.
   So bone directions match the source's whatever the two rest poses are.
4. Target joints not mapped keep their rest rotation relative to their parent; mapped
   joints that do not hang below their canonical parent (an IK rig's feet parented to the
   root) are also moved to where their canonical parent's chain puts them.
5. The hips move like the source's hips, scaled by the ratio of leg lengths, over the
   target's ground; then :mod:`puppetcap.retarget.contacts` plants the feet.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from puppetcap.retarget.bone_map import CANONICAL_PARENT, SIDES
from puppetcap.retarget.errors import RetargetError
from puppetcap.skeleton.kinematics import forward_kinematics
from puppetcap.skeleton.model import FloatArray, Motion, Skeleton, rest_motion
from puppetcap.skeleton.rotations import (
    quaternion_apply,
    quaternion_conjugate,
    quaternion_from_axis_angle,
    quaternion_from_matrix,
    quaternion_multiply,
    quaternion_normalize,
)

UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True, eq=False)
class WorldMotion:
    """World transforms of a skeleton's joints over frames, in metres.

    Attributes
    ----------
    positions : ndarray, shape (n_frames, n_joints, 3), metres
    rotations : ndarray, shape (n_frames, n_joints, 4), quaternion (w, x, y, z)
        ``world_from_joint``.
    """

    positions: FloatArray
    rotations: FloatArray


def world_motion(motion: Motion) -> WorldMotion:
    """Forward kinematics of ``motion`` with positions in metres."""
    pose = forward_kinematics(motion)
    return WorldMotion(pose.positions * motion.skeleton.metres_per_unit, pose.rotations)


def rest_world(skeleton: Skeleton) -> WorldMotion:
    """World transforms of the rest pose (one frame), metres."""
    return world_motion(rest_motion(skeleton))


def is_upright(world: WorldMotion, mapping: Mapping[str, int], frame: int = 0) -> bool:
    """Whether a pose stands upright: spine up and both thighs down, within 45 degrees."""
    p = world.positions[frame]
    top = mapping.get("chest", mapping.get("spine"))
    checks = []
    if top is not None:
        checks.append((p[top] - p[mapping["hips"]], UP))
    for side in SIDES:
        checks.append((p[mapping[f"{side}_lower_leg"]] - p[mapping[f"{side}_upper_leg"]], -UP))
    for vec, want in checks:
        norm = float(np.linalg.norm(vec))
        if norm < 1e-9 or float(vec @ want) / norm < np.cos(np.radians(45.0)):
            return False
    return True


def reference_world(
    motion: Motion, mapping: Mapping[str, int], world: WorldMotion | None = None
) -> WorldMotion:
    """Return the pose rotations are measured from: the rest pose, or frame 0 if not upright.

    Some files (the Bandai Namco BVH files) have a rest pose with every bone along +X; the
    change from such a pose says nothing useful about twist, so their first frame (a
    standing pose in those clips) serves as the reference instead.

    Returns
    -------
    WorldMotion
        One frame, metres.
    """
    rest = rest_world(motion.skeleton)
    if is_upright(rest, mapping):
        return rest
    world = world_motion(motion) if world is None else world
    return WorldMotion(world.positions[:1].copy(), world.rotations[:1].copy())


def swing_between(a: FloatArray, b: FloatArray) -> FloatArray:
    """Return the smallest rotation turning direction ``a`` onto direction ``b``.

    Parameters
    ----------
    a, b : ndarray, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 4), quaternion (w, x, y, z)
    """
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis, axis=-1)
    cos = np.sum(a * b, axis=-1)
    # Opposite directions: any axis perpendicular to a.
    helper = np.where(
        np.abs(a[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    )
    perp = np.cross(a, helper)
    axis = np.where((sin < 1e-9)[..., None] & (cos < 0)[..., None], perp, axis)
    return quaternion_from_axis_angle(axis, np.arctan2(sin, cos))


def bone_end(
    skeleton: Skeleton,
    joint: int,
    positions: FloatArray,
    rotations: FloatArray,
    canonical_child: int | None,
) -> FloatArray | None:
    """Where the bone starting at ``joint`` ends: its canonical child, else its children.

    Parameters
    ----------
    skeleton : Skeleton
    joint : int
    positions : ndarray, shape (n_frames, n_joints, 3), metres
    rotations : ndarray, shape (n_frames, n_joints, 4)
    canonical_child : int or None
        The joint of the mapped canonical child, if any.

    Returns
    -------
    ndarray, shape (n_frames, 3), metres, or None if the joint is a leaf with no end site
    """
    if canonical_child is not None:
        return positions[:, canonical_child]
    children = skeleton.children(joint)
    if children:
        return positions[:, children].mean(axis=1)
    if joint in skeleton.end_sites:
        offset = skeleton.end_sites[joint] * skeleton.metres_per_unit
        return positions[:, joint] + quaternion_apply(rotations[:, joint], offset)
    return None


def body_frame(world: WorldMotion, mapping: Mapping[str, int]) -> FloatArray:
    """Return the pelvis frame of the first frame: y from the hips up the spine, x to the left hip.

    Returns
    -------
    ndarray, shape (3, 3)
        Columns x (towards the left hip), y (up the spine), z = x cross y (forward).
    """
    p = world.positions[0]
    top = mapping.get("chest", mapping.get("spine", mapping.get("neck")))
    if top is None:
        up = UP.copy()
    else:
        up = p[top] - p[mapping["hips"]]
        up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-9 else UP.copy()
    lateral = p[mapping["left_upper_leg"]] - p[mapping["right_upper_leg"]]
    x = lateral - (lateral @ up) * up
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(up, np.array([0.0, 0.0, 1.0]))
    x = x / np.linalg.norm(x)
    return np.stack([x, up, np.cross(x, up)], axis=1)


def canonical_children(mapping: Mapping[str, int]) -> dict[str, str]:
    """For each mapped canonical joint, its first mapped canonical child (if any)."""
    out: dict[str, str] = {}
    for child, parent in CANONICAL_PARENT.items():
        if parent is not None and parent in mapping and child in mapping and parent not in out:
            out[parent] = child
    out.pop("hips", None)
    return out


def facing(world: WorldMotion, mapping: Mapping[str, int]) -> FloatArray:
    """Horizontal facing direction per frame, ``cross(left_hip - right_hip, up)``.

    Returns
    -------
    ndarray, shape (n_frames, 3), unit
    """
    left = world.positions[:, mapping["left_upper_leg"]]
    right = world.positions[:, mapping["right_upper_leg"]]
    lateral = left - right
    lateral[:, 1] = 0.0
    fwd = np.cross(lateral, UP)
    norm = np.linalg.norm(fwd, axis=1, keepdims=True)
    return fwd / np.where(norm > 1e-9, norm, 1.0)


def leg_length(world: WorldMotion, mapping: Mapping[str, int]) -> float:
    """Mean hip-to-ankle length (sum of the two segments) of the first frame, metres."""
    lengths = []
    for side in SIDES:
        hip, knee = mapping[f"{side}_upper_leg"], mapping[f"{side}_lower_leg"]
        p = world.positions[0]
        total = float(np.linalg.norm(p[knee] - p[hip]))
        foot = mapping.get(f"{side}_foot")
        if foot is not None:
            total += float(np.linalg.norm(p[foot] - p[knee]))
        else:
            total *= 2.0
        lengths.append(total)
    return float(np.mean(lengths))


def foot_points(
    skeleton: Skeleton, world: WorldMotion, mapping: Mapping[str, int], side: str
) -> FloatArray:
    """World positions of the points of a foot that can touch the ground.

    The ankle, the toe joint and the toes' end (when the skeleton has them).

    Returns
    -------
    ndarray, shape (n_frames, n_points, 3), metres
    """
    points = []
    for part in ("foot", "toes"):
        j = mapping.get(f"{side}_{part}")
        if j is None:
            continue
        points.append(world.positions[:, j])
    last = mapping.get(f"{side}_toes", mapping.get(f"{side}_foot"))
    if last is not None:
        end = bone_end(skeleton, last, world.positions, world.rotations, None)
        if end is not None:
            points.append(end)
    if not points:
        points.append(world.positions[:, mapping[f"{side}_lower_leg"]])
    return np.stack(points, axis=1)


def standing_ankle_height(world: WorldMotion, mapping: Mapping[str, int], ground: float) -> float:
    """How high the ankles are above the floor when standing, metres.

    The 5th percentile over frames of the ankles' height (in a rest pose: its value).
    """
    ankles = [mapping.get(f"{side}_foot", mapping[f"{side}_lower_leg"]) for side in SIDES]
    heights = world.positions[:, ankles, 1] - ground
    return float(np.percentile(heights, 5.0))


def standing_hips_height(world: WorldMotion, mapping: Mapping[str, int], ankle: float) -> float:
    """Hips height above the floor with straight legs: hips-to-hip-joints + legs + ankle.

    Computed from the first frame's proportions, so a rest pose with pointed feet or a
    standing pose with bent knees give the same answer.
    """
    p = world.positions[0]
    hip_joints = np.mean([p[mapping[f"{side}_upper_leg"], 1] for side in SIDES])
    return float(p[mapping["hips"], 1] - hip_joints) + leg_length(world, mapping) + ankle


def _lowest_foot_point(skeleton: Skeleton, world: WorldMotion, mapping: Mapping[str, int]) -> float:
    """Height of the lowest foot point in the first frame, metres."""
    return float(min(foot_points(skeleton, world, mapping, side)[0, :, 1].min() for side in SIDES))


def ground_height(skeleton: Skeleton, world: WorldMotion, mapping: Mapping[str, int]) -> float:
    """Return the floor height of a motion: the 2nd percentile of its lowest foot point, metres."""
    lows = np.minimum(
        foot_points(skeleton, world, mapping, "left")[..., 1].min(axis=1),
        foot_points(skeleton, world, mapping, "right")[..., 1].min(axis=1),
    )
    return float(np.percentile(lows, 2.0))


@dataclass(frozen=True, eq=False)
class Transfer:
    """The result of :func:`transfer_rotations` (before foot planting).

    Attributes
    ----------
    world : WorldMotion
        Target joints' world transforms, metres.
    source_world : WorldMotion
        The source's world transforms after the facing turn, metres.
    scale : float
        Target leg length over source leg length.
    source_ground, target_ground : float, metres
        Floor heights.
    yaw : ndarray, shape (4,)
        The facing turn applied to the source.
    source_reference : WorldMotion
        The source pose rotations are measured from (one frame, after the facing turn).
    height_scale : float
        Target hips height over source hips height (standing), for vertical root motion.
    source_ankle_height, target_ankle_height : float, metres
        Standing ankle heights above the floor.
    """

    world: WorldMotion
    source_world: WorldMotion
    scale: float
    source_ground: float
    target_ground: float
    yaw: FloatArray
    source_reference: WorldMotion
    height_scale: float
    source_ankle_height: float
    target_ankle_height: float


def transfer_rotations(
    source: Motion,
    source_map: Mapping[str, int],
    target: Skeleton,
    target_map: Mapping[str, int],
) -> Transfer:
    """World-space transfer of the source's motion onto the target's skeleton.

    Parameters
    ----------
    source : Motion
    source_map, target_map : mapping of str to int
        Canonical joint -> joint index (:func:`puppetcap.retarget.bone_map.bone_map`).
    target : Skeleton

    Returns
    -------
    Transfer
    """
    src_skel = source.skeleton
    src_world = world_motion(source)
    src_rest = reference_world(source, source_map, src_world)
    tgt_rest = rest_world(target)
    shared = [c for c in target_map if c in source_map]
    # 1. Facing: turn the source so its rest pose faces like the target's.
    f_src, f_tgt = facing(src_rest, source_map)[0], facing(tgt_rest, target_map)[0]
    yaw = swing_between(f_src, f_tgt) if np.linalg.norm(f_src) > 0 else np.array([1.0, 0, 0, 0])
    src_world = WorldMotion(
        quaternion_apply(yaw, src_world.positions), quaternion_multiply(yaw, src_world.rotations)
    )
    src_rest = WorldMotion(
        quaternion_apply(yaw, src_rest.positions), quaternion_multiply(yaw, src_rest.rotations)
    )
    children_src = canonical_children(source_map)
    children_tgt = canonical_children(target_map)
    n_f, n_j = source.n_frames, target.n_joints
    world_rot = np.empty((n_f, n_j, 4))
    world_pos = np.empty((n_f, n_j, 3))
    # 2.-3. Orientation of every mapped joint.
    wanted: dict[int, FloatArray] = {}
    for c in shared:
        js, jt = source_map[c], target_map[c]
        child = children_tgt.get(c) if children_tgt.get(c) == children_src.get(c) else None
        # A child at the joint itself (CMU's Neck sits on Spine1) gives no direction: use
        # the next canonical joint down instead, in both skeletons.
        while (
            child is not None
            and np.linalg.norm(src_rest.positions[0, source_map[child]] - src_rest.positions[0, js])
            < 1e-3
        ):
            nxt = children_tgt.get(child)
            child = nxt if nxt is not None and nxt == children_src.get(child) else None
        align = np.array([1.0, 0.0, 0.0, 0.0])
        end_s = bone_end(
            src_skel,
            js,
            src_rest.positions,
            src_rest.rotations,
            source_map[child] if child else None,
        )
        end_t = bone_end(
            target, jt, tgt_rest.positions, tgt_rest.rotations, target_map[child] if child else None
        )
        if c == "hips":
            align = quaternion_from_matrix(
                body_frame(src_rest, source_map) @ body_frame(tgt_rest, target_map).T
            )
        elif end_s is not None and end_t is not None:
            d_s = end_s[0] - src_rest.positions[0, js]
            d_t = end_t[0] - tgt_rest.positions[0, jt]
            if np.linalg.norm(d_s) > 1e-9 and np.linalg.norm(d_t) > 1e-9:
                align = swing_between(d_t, d_s)
        delta = quaternion_multiply(
            src_world.rotations[:, js], quaternion_conjugate(src_rest.rotations[0, js])
        )
        world_c = quaternion_multiply(delta, quaternion_multiply(align, tgt_rest.rotations[0, jt]))
        if child is not None and end_s is not None and c != "hips":
            # Source joints between c and its child may move on their own (CMU's Neck1):
            # turn the bone onto the source's actual direction.
            d_now = src_world.positions[:, source_map[child]] - src_world.positions[:, js]
            d_rest = quaternion_apply(delta, end_s[0] - src_rest.positions[0, js])
            ok = (np.linalg.norm(d_now, axis=1) > 1e-6) & (np.linalg.norm(d_rest, axis=1) > 1e-6)
            if np.any(ok):
                world_c[ok] = quaternion_multiply(swing_between(d_rest[ok], d_now[ok]), world_c[ok])
        wanted[jt] = world_c
    # 4. Forward kinematics on the target with the wanted orientations.
    metres = target.metres_per_unit
    detached = _detached_joints(target, target_map)
    for j in range(n_j):
        p = int(target.parents[j])
        if j in wanted:
            world_rot[:, j] = wanted[j]
        elif p < 0:
            world_rot[:, j] = tgt_rest.rotations[0, j]
        else:
            world_rot[:, j] = quaternion_multiply(world_rot[:, p], target.rest_rotations[j])
        if p < 0:
            world_pos[:, j] = tgt_rest.positions[0, j]
        else:
            world_pos[:, j] = world_pos[:, p] + quaternion_apply(
                world_rot[:, p], target.offsets[j] * metres
            )
    for j, (anchor, offset) in sorted(detached.items(), key=lambda item: item[1][0]):
        shift = world_pos[:, anchor] + quaternion_apply(world_rot[:, anchor], offset)
        shift -= world_pos[:, j]
        for k in range(j, n_j):
            if _below(target, k, j):
                world_pos[:, k] += shift
    # 5. Root motion: the hips follow the source's hips, scaled, over the target's floor.
    # Proportions come from the target's rest pose, or, if that does not stand upright
    # (all bones along one axis, as in the Bandai files), from its first retargeted frame
    # over the floor y = 0.
    if is_upright(tgt_rest, target_map):
        tgt_ref = tgt_rest
        tgt_ground = ground_height(target, tgt_rest, target_map)
    else:
        tgt_ref = WorldMotion(world_pos[:1].copy(), world_rot[:1].copy())
        tgt_ground = 0.0
    scale = leg_length(tgt_ref, target_map) / leg_length(src_rest, source_map)
    src_ground = ground_height(src_skel, src_world, source_map)
    hips_s, hips_t = source_map["hips"], target_map["hips"]
    src_hips = src_world.positions[:, hips_s]
    hips_pos = np.empty((n_f, 3))
    hips_pos[:, [0, 2]] = tgt_rest.positions[0, hips_t, [0, 2]] + scale * (
        src_hips[:, [0, 2]] - src_hips[0, [0, 2]]
    )
    src_ankle = standing_ankle_height(src_world, source_map, src_ground)
    tgt_ankle = standing_ankle_height(
        tgt_ref, target_map, _lowest_foot_point(target, tgt_ref, target_map)
    )
    height_scale = standing_hips_height(tgt_ref, target_map, tgt_ankle) / standing_hips_height(
        src_rest, source_map, src_ankle
    )
    hips_pos[:, 1] = tgt_ground + height_scale * (src_hips[:, 1] - src_ground)
    world_pos += (hips_pos - world_pos[:, hips_t])[:, None, :]
    return Transfer(
        WorldMotion(world_pos, quaternion_normalize(world_rot)),
        src_world,
        scale,
        src_ground,
        tgt_ground,
        yaw,
        src_rest,
        float(height_scale),
        src_ankle,
        tgt_ankle,
    )


def _below(skeleton: Skeleton, joint: int, ancestor: int) -> bool:
    return ancestor in skeleton.chain_to_root(joint)


def _detached_joints(
    skeleton: Skeleton, mapping: Mapping[str, int]
) -> dict[int, tuple[int, FloatArray]]:
    """Return mapped joints not below their canonical parent's joint (IK-rig feet).

    Returns
    -------
    dict of int to (int, ndarray shape (3,))
        Joint -> (its canonical parent's joint, its rest offset in that joint's frame, metres).
    """
    rest = rest_world(skeleton)
    out: dict[int, tuple[int, FloatArray]] = {}
    for c, j in mapping.items():
        parent = CANONICAL_PARENT.get(c)
        if parent is None or parent not in mapping:
            continue
        anchor = mapping[parent]
        if _below(skeleton, j, anchor):
            continue
        offset = quaternion_apply(
            quaternion_conjugate(rest.rotations[0, anchor]),
            rest.positions[0, j] - rest.positions[0, anchor],
        )
        out[j] = (anchor, offset)
    return out


def motion_from_world(
    skeleton: Skeleton, world: WorldMotion, frame_time: float, name: str = ""
) -> Motion:
    """Return the local joint transforms that produce given world transforms.

    Translations are the skeleton's offsets except for the root and joints whose world
    position is not where their parent puts them (IK-rig feet), which get animated
    translations.

    Parameters
    ----------
    skeleton : Skeleton
    world : WorldMotion
        Metres.
    frame_time : float, seconds
    name : str

    Returns
    -------
    Motion
    """
    n_f = world.rotations.shape[0]
    metres = skeleton.metres_per_unit
    local_rot = np.empty((n_f, skeleton.n_joints, 4))
    local_t = np.empty((n_f, skeleton.n_joints, 3))
    for j in range(skeleton.n_joints):
        p = int(skeleton.parents[j])
        if p < 0:
            parent_from_joint = world.rotations[:, j]
            local_t[:, j] = world.positions[:, j] / metres
        else:
            inv_p = quaternion_conjugate(world.rotations[:, p])
            parent_from_joint = quaternion_multiply(inv_p, world.rotations[:, j])
            t = quaternion_apply(inv_p, world.positions[:, j] - world.positions[:, p]) / metres
            same = np.max(np.abs(t - skeleton.offsets[j])) < 1e-6 * max(
                1.0, float(np.abs(skeleton.offsets).max())
            )
            local_t[:, j] = skeleton.offsets[j] if same else t
        local_rot[:, j] = quaternion_multiply(
            quaternion_conjugate(skeleton.rest_rotations[j]), parent_from_joint
        )
    if not (np.all(np.isfinite(local_rot)) and np.all(np.isfinite(local_t))):
        raise RetargetError("the retargeted motion holds NaN values (degenerate skeleton?)")
    return Motion(skeleton, quaternion_normalize(local_rot), local_t, frame_time, name)
