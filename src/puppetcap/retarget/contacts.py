"""Foot contacts and a two-bone IK fix that plants the target's feet.

Conventions: +Y up, metres, quaternions ``(w, x, y, z)``.

A source foot is in contact in a frame when its lowest point is within
:data:`CONTACT_HEIGHT` of the floor and its ankle moves slower than
:data:`CONTACT_SPEED`; contacts shorter than :data:`MIN_CONTACT_SECONDS` are dropped.
During each contact the target's ankle is held at one place: horizontally, where the
transferred motion puts it on average over the contact (so the target's own proportions,
e.g. a robot's wide hips, are respected); vertically, at the target's standing ankle height
plus the source ankle's lift above its own standing height, scaled (so a heel rising at
the end of a step still rises). Where a planted ankle is out of the leg's reach, the
whole body is lowered just enough (:data:`REACH`). The hip-knee-ankle chain reaches it
with an analytic two-bone IK that keeps the knee's bending plane; the foot keeps its
transferred world orientation, then is pitched about the ankle so its lowest point is as
high above the floor as the source's lowest foot point (scaled): on the floor when the
source's is. The fix fades in and out over :data:`BLEND_SECONDS` around each contact so
the legs do not jump.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from puppetcap.retarget.bone_map import SIDES
from puppetcap.retarget.transfer import (
    Transfer,
    WorldMotion,
    facing,
    foot_points,
    swing_between,
)
from puppetcap.skeleton.model import FloatArray, Skeleton
from puppetcap.skeleton.rotations import (
    quaternion_apply,
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_normalize,
)

BoolArray = NDArray[np.bool_]

#: Lowest foot point at most this high above the floor (metres, source scale) for contact.
CONTACT_HEIGHT = 0.06
#: Ankle speed below this (metres per second, source scale) for contact.
CONTACT_SPEED = 0.5
#: Contacts shorter than this (seconds) are ignored.
MIN_CONTACT_SECONDS = 0.06
#: A planted leg is stretched to at most this fraction of its length; beyond it the
#: body is lowered instead.
REACH = 0.995
#: Fade-in/out length of the IK fix around each contact, seconds.
BLEND_SECONDS = 0.12


@dataclass(frozen=True, eq=False)
class FootContacts:
    """Per-frame contact flags of the two feet.

    Attributes
    ----------
    left, right : ndarray, shape (n_frames,), bool
    """

    left: BoolArray
    right: BoolArray

    def side(self, side: str) -> BoolArray:
        """Return the flags of ``"left"`` or ``"right"``."""
        flags: BoolArray = self.left if side == "left" else self.right
        return flags


def detect_contacts(
    skeleton: Skeleton,
    world: WorldMotion,
    mapping: Mapping[str, int],
    ground: float,
    frame_time: float,
) -> FootContacts:
    """Find the frames in which each foot is planted.

    Parameters
    ----------
    skeleton : Skeleton
    world : WorldMotion
        Metres.
    mapping : mapping of str to int
    ground : float, metres
        Floor height.
    frame_time : float, seconds

    Returns
    -------
    FootContacts
    """
    flags = {}
    min_len = max(1, round(MIN_CONTACT_SECONDS / frame_time))
    for side in SIDES:
        points = foot_points(skeleton, world, mapping, side)
        low = points[..., 1].min(axis=1) - ground
        ankle = points[:, 0]
        speed = np.zeros(len(ankle))
        if len(ankle) > 1:
            step = np.linalg.norm(np.diff(ankle, axis=0), axis=1) / frame_time
            speed[1:] = step
            speed[0] = step[0]
            speed[:-1] = np.minimum(speed[:-1], step)
        contact = (low < CONTACT_HEIGHT) & (speed < CONTACT_SPEED)
        flags[side] = _drop_short(contact, min_len)
    return FootContacts(flags["left"], flags["right"])


def _drop_short(flags: BoolArray, min_len: int) -> BoolArray:
    out = flags.copy()
    for start, stop in contact_segments(flags):
        if stop - start < min_len:
            out[start:stop] = False
    return out


def contact_segments(flags: BoolArray) -> list[tuple[int, int]]:
    """``[start, stop)`` frame ranges where ``flags`` is true."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def two_bone_ik(
    hip: FloatArray,
    knee: FloatArray,
    ankle: FloatArray,
    goal: FloatArray,
    bend_hint: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Rotations that bring a hip-knee-ankle chain's ankle onto ``goal``.

    Parameters
    ----------
    hip, knee, ankle, goal : ndarray, shape (n, 3), metres
    bend_hint : ndarray, shape (n, 3)
        Direction the knee-to-ankle segment leans away from the thigh line when the leg is
        straight (the chain's current bending plane is kept otherwise).

    Returns
    -------
    upper : ndarray, shape (n, 4)
        World-space rotation to apply to the thigh (and everything below it).
    lower : ndarray, shape (n, 4)
        Additional world-space rotation to apply to the shin (and below), before ``upper``.
    """
    a = np.linalg.norm(knee - hip, axis=1)
    b = np.linalg.norm(ankle - knee, axis=1)
    u = (knee - hip) / a[:, None]
    shin = ankle - knee
    w = shin - np.sum(shin * u, axis=1, keepdims=True) * u
    w_norm = np.linalg.norm(w, axis=1)
    hint = bend_hint - np.sum(bend_hint * u, axis=1, keepdims=True) * u
    straight = w_norm < 1e-4 * b
    w = np.where(straight[:, None], hint, w)
    w /= np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)
    reach = np.linalg.norm(goal - hip, axis=1)
    c = np.clip(reach, np.abs(a - b) + 1e-6, a + b - 1e-6)
    cos_knee = np.clip((a * a + b * b - c * c) / (2 * a * b), -1.0, 1.0)
    phi = np.pi - np.arccos(cos_knee)
    new_shin = b[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w)
    lower = swing_between(shin, new_shin)
    new_ankle = knee + new_shin
    upper = swing_between(new_ankle - hip, goal - hip)
    return upper, lower


def plant_feet(
    source: Skeleton,
    target: Skeleton,
    target_map: Mapping[str, int],
    transfer: Transfer,
    contacts: FootContacts,
    source_map: Mapping[str, int],
    frame_time: float,
) -> tuple[WorldMotion, dict[str, FloatArray]]:
    """Return the target's world motion with its feet held where the source's feet are planted.

    Parameters
    ----------
    source, target : Skeleton
    target_map, source_map : mapping of str to int
    transfer : Transfer
        From :func:`puppetcap.retarget.transfer.transfer_rotations`.
    contacts : FootContacts
        Of the source.
    frame_time : float, seconds

    Returns
    -------
    WorldMotion
        Metres; only the legs' joints change.
    dict of str to ndarray, shape (n_frames,)
        Per side, how much of the IK fix is applied in each frame (0 to 1).
    """
    world = transfer.world
    pos, rot = world.positions.copy(), world.rotations.copy()
    n_f = pos.shape[0]
    src = transfer.source_world
    weights: dict[str, FloatArray] = {side: np.zeros(n_f) for side in SIDES}
    blend = max(1, round(BLEND_SECONDS / frame_time))
    goals: dict[str, FloatArray] = {}
    for side in SIDES:
        foot_t = target_map.get(f"{side}_foot")
        foot_s = source_map.get(f"{side}_foot")
        if foot_t is None or foot_s is None:
            continue
        goals[side], weights[side] = _ankle_goal(
            pos[:, foot_t], src.positions[:, foot_s], contacts.side(side), transfer, blend
        )
    # Where a planted foot is out of reach, lower the whole body just enough.
    drop: FloatArray = np.zeros(n_f)
    for side, goal in goals.items():
        hip_j, knee_j = target_map[f"{side}_upper_leg"], target_map[f"{side}_lower_leg"]
        foot_t = target_map[f"{side}_foot"]
        reach = REACH * (
            np.linalg.norm(pos[0, knee_j] - pos[0, hip_j])
            + np.linalg.norm(pos[0, foot_t] - pos[0, knee_j])
        )
        h = pos[:, hip_j] - goal
        flat = np.minimum(np.linalg.norm(h[:, [0, 2]], axis=1), reach)
        need = h[:, 1] - np.sqrt(reach**2 - flat**2)
        drop = np.maximum(drop, np.where(weights[side] > 0, need * weights[side], 0.0))
    drop = np.maximum(drop, 0.0)
    pos[:, :, 1] -= drop[:, None]
    for side, goal in goals.items():
        weight = weights[side]
        foot_t = target_map[f"{side}_foot"]
        hip_j, knee_j = target_map[f"{side}_upper_leg"], target_map[f"{side}_lower_leg"]
        idx = np.flatnonzero(weight > 0)
        if not len(idx):
            continue
        goal = weight[:, None] * goal + (1 - weight[:, None]) * pos[:, foot_t]
        # The knee bends forward, so the shin leans backwards: opposite the facing.
        forward = facing(WorldMotion(pos[idx], rot[idx]), target_map)
        upper, lower = two_bone_ik(
            pos[idx, hip_j], pos[idx, knee_j], pos[idx, foot_t], goal[idx], -forward
        )
        foot_rot = rot[idx, foot_t].copy()
        _rotate_subtree(target, target_map, pos, rot, idx, knee_j, lower, pos[idx, knee_j])
        _rotate_subtree(target, target_map, pos, rot, idx, hip_j, upper, pos[idx, hip_j])
        # Keep the foot's own world orientation; its children follow.
        fix = quaternion_multiply(foot_rot, quaternion_conjugate(rot[idx, foot_t]))
        _rotate_subtree(target, target_map, pos, rot, idx, foot_t, fix, pos[idx, foot_t])
        src_low = foot_points(source, src, source_map, side)[idx, :, 1].min(axis=1)
        low_height = transfer.target_ground + transfer.height_scale * np.maximum(
            src_low - transfer.source_ground, 0.0
        )
        n_points = foot_points(target, WorldMotion(pos[:1], rot[:1]), target_map, side).shape[1]
        _place_toes(target, target_map, side, pos, rot, idx, weight[idx], low_height, -1, False)
        if n_points > 2:
            _place_toes(target, target_map, side, pos, rot, idx, weight[idx], low_height, 1, True)
    return WorldMotion(pos, quaternion_normalize(rot)), weights


def _ankle_goal(
    ankle: FloatArray,
    source_ankle: FloatArray,
    flags: BoolArray,
    transfer: Transfer,
    blend: int,
) -> tuple[FloatArray, FloatArray]:
    """Where one ankle is held, and how strongly, in each frame.

    Parameters
    ----------
    ankle : ndarray, shape (n_frames, 3), metres
        The target ankle after the rotation transfer.
    source_ankle : ndarray, shape (n_frames, 3), metres
    flags : ndarray, shape (n_frames,), bool
        Source contacts of this foot.
    transfer : Transfer
    blend : int, frames
        Fade length around each contact.

    Returns
    -------
    goal : ndarray, shape (n_frames, 3), metres
    weight : ndarray, shape (n_frames,), in [0, 1]
    """
    n_f = len(ankle)
    # How far the source ankle is above its standing height, in target scale.
    lift = transfer.height_scale * (
        source_ankle[:, 1] - transfer.source_ground - transfer.source_ankle_height
    )
    goal = ankle.copy()
    weight = np.zeros(n_f)
    for start, stop in contact_segments(flags):
        planted = ankle[start:stop].mean(axis=0)
        lo, hi = max(0, start - blend), min(n_f, stop + blend)
        mapped = np.broadcast_to(planted, (hi - lo, 3)).copy()
        mapped[:, 1] = (
            transfer.target_ground + transfer.target_ankle_height + np.maximum(lift[lo:hi], 0.0)
        )
        ramp: FloatArray = np.ones(hi - lo)
        frames = np.arange(lo, hi)
        ramp = np.where(frames < start, (frames - lo + 1) / (start - lo + 1), ramp)
        ramp = np.where(frames >= stop, (hi - frames) / (hi - stop + 1), ramp)
        stronger = ramp > weight[lo:hi]
        goal[lo:hi][stronger] = mapped[stronger]
        weight[lo:hi] = np.maximum(weight[lo:hi], ramp)
    return goal, weight


def _place_toes(
    skeleton: Skeleton,
    mapping: Mapping[str, int],
    side: str,
    pos: FloatArray,
    rot: FloatArray,
    frames: np.ndarray,
    weight: FloatArray,
    height: FloatArray,
    point: int,
    only_up: bool,
) -> None:
    """Pitch a planted foot about its ankle so one of its points is at ``height`` (world y).

    The source's lowest foot point sets ``height``; the target's toe tip (``point=-1``) is
    put there, then its toe joint (``point=1``, ``only_up``) is raised to it if it went
    lower. Without this a foot whose ankle sits higher above its toes than the source's
    would hover (or dig in) although its direction copies the source's exactly.
    """
    foot = mapping[f"{side}_foot"]
    tips = foot_points(skeleton, WorldMotion(pos[frames], rot[frames]), mapping, side)[:, point]
    ankle = pos[frames, foot]
    v = tips - ankle
    tip_height = height if not only_up else np.maximum(height, tips[:, 1])
    length = np.linalg.norm(v, axis=1)
    flat = np.linalg.norm(v[:, [0, 2]], axis=1)
    want_y = np.clip(tip_height - ankle[:, 1], -0.95 * length, 0.95 * length)
    want_flat = np.sqrt(np.maximum(length**2 - want_y**2, 0.0))
    scale = want_flat / np.maximum(flat, 1e-9)
    goal = np.stack([v[:, 0] * scale, want_y, v[:, 2] * scale], axis=1)
    ok = (flat > 1e-6) & (weight > 0) & (np.abs(want_y - v[:, 1]) > 1e-9)
    if not np.any(ok):
        return
    turn = swing_between(v[ok], goal[ok])
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    w = weight[ok][:, None]
    turn = quaternion_normalize((1 - w) * identity + w * turn)
    _rotate_subtree(skeleton, mapping, pos, rot, frames[ok], foot, turn, ankle[ok])


def _leg_subtree(skeleton: Skeleton, mapping: Mapping[str, int], joint: int) -> list[int]:
    """``joint``, its descendants, and mapped joints detached from it (IK-rig feet)."""
    out = [j for j in range(skeleton.n_joints) if joint in skeleton.chain_to_root(j)]
    for part in ("foot", "toes"):
        for side in SIDES:
            j = mapping.get(f"{side}_{part}")
            if j is None or j in out:
                continue
            anchor = mapping[f"{side}_lower_leg"]
            if anchor in out and joint != j:
                out.extend(k for k in range(skeleton.n_joints) if j in skeleton.chain_to_root(k))
    return sorted(set(out))


def _rotate_subtree(
    skeleton: Skeleton,
    mapping: Mapping[str, int],
    pos: FloatArray,
    rot: FloatArray,
    frames: np.ndarray,
    joint: int,
    rotation: FloatArray,
    pivot: FloatArray,
) -> None:
    """Rotate a joint's subtree in world space about ``pivot``, in place."""
    for j in _leg_subtree(skeleton, mapping, joint):
        rot[frames, j] = quaternion_multiply(rotation, rot[frames, j])
        pos[frames, j] = pivot + quaternion_apply(rotation, pos[frames, j] - pivot)
