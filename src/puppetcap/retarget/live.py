"""Live retargeting: the puppet's joint rotations, frame by frame, onto a character's bones.

The studio sends a character's local bone rotations for every camera frame, so the
browser only applies them. :class:`LiveRetargeter` does the work of
:func:`puppetcap.retarget.transfer.transfer_rotations` for a rig as the source, with
everything that does not change from frame to frame (bone mapping, rest poses, the
alignment of each bone) computed once, so a frame costs a few quaternion products.

Conventions (see :mod:`puppetcap`): quaternions ``(w, x, y, z)`` in arrays; the bone
rotations handed to a browser are three.js / glTF ``(x, y, z, w)``. Rig joint rotations
are ``parent_from_child`` (:mod:`puppetcap.rig.kinematics`); the root's is
``camera_from_root`` as the pose stage gives it (OpenCV camera: x right, y down, z
forward), turned into ``world_from_root`` (y up) by ``camera_from_world`` (default a
level camera facing the puppet, :data:`puppetcap.retrieval.features.
LEVEL_CAMERA_FROM_WORLD`, the assumption the search makes too). The humanoid rig's rest
pose has every segment frame aligned with the world (x the puppet's left, y up, z
forward) and its segments' ``direction`` give the rest bone directions.

Per canonical joint ``c`` that both the rig (:data:`RIG_CANONICAL`) and the character
(:func:`puppetcap.retarget.bone_map.bone_map`) have, the character's world rotation is
``world[c] = yaw * rig_world[c] * yaw^-1 * align[c] * character_rest_world[c]``
(``yaw`` turns the rig's facing, +Z, onto the character's; ``align`` turns the
character's rest bone onto the rig's rest bone, the body frames for the hips). The
character's joints between its hips and chest (the spine) share the turn from the hips to
the chest evenly; every other joint keeps its rest rotation relative to its parent. A
node's local rotation is then ``parent_world^-1 * world`` (and, for glTF models whose
joints hang under other nodes, the fixed transform to the node's parent, as
:func:`puppetcap.formats.gltf.joint_node_locals` applies it).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from puppetcap.formats.gltf import GltfSkeleton
from puppetcap.retarget.bone_map import bone_map
from puppetcap.retarget.errors import RetargetError
from puppetcap.retarget.transfer import (
    body_frame,
    bone_end,
    canonical_children,
    facing,
    rest_world,
    swing_between,
)
from puppetcap.retrieval.features import LEVEL_CAMERA_FROM_WORLD
from puppetcap.rig.model import Rig
from puppetcap.skeleton.model import FloatArray, Skeleton
from puppetcap.skeleton.rotations import (
    quaternion_apply,
    quaternion_conjugate,
    quaternion_from_matrix,
    quaternion_multiply,
    quaternion_normalize,
    quaternion_slerp,
)

#: Humanoid rig segment -> canonical joint of :mod:`puppetcap.retarget.bone_map`.
RIG_CANONICAL: dict[str, str] = {
    "pelvis": "hips",
    "chest": "chest",
    "upper_arm_l": "left_upper_arm",
    "forearm_l": "left_lower_arm",
    "upper_arm_r": "right_upper_arm",
    "forearm_r": "right_lower_arm",
    "thigh_l": "left_upper_leg",
    "shin_l": "left_lower_leg",
    "thigh_r": "right_upper_leg",
    "shin_r": "right_lower_leg",
}

_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
_FORWARD = np.array([0.0, 0.0, 1.0])


class LiveRetargeter:
    """Rig joint rotations -> a character's local bone rotations, one frame at a time.

    Parameters
    ----------
    rig : Rig
        A humanoid rig (segment names of :data:`RIG_CANONICAL`; others are ignored).
    character : Skeleton
        The character's skeleton (a glTF skin's, a BVH's, the mannequin's).
    gltf_rig : GltfSkeleton, optional
        When the character is a glTF skin: node rotations then include the fixed turn to
        each joint node's parent node.
    camera_from_world : ndarray, shape (3, 3), optional
        The camera's orientation; default a level camera facing the puppet.
    target_overrides : mapping of str to str, optional
        Canonical joint -> character bone entries over the automatic bone map.

    Raises
    ------
    RetargetError
        If the rig has no pelvis or the character cannot be mapped to a humanoid.
    """

    def __init__(
        self,
        rig: Rig,
        character: Skeleton,
        gltf_rig: GltfSkeleton | None = None,
        camera_from_world: FloatArray | None = None,
        target_overrides: Mapping[str, str] | None = None,
    ) -> None:
        if "pelvis" not in rig.names:
            raise RetargetError(f"rig {rig.name!r} has no pelvis segment", token=rig.name)
        self.rig = rig
        self.character = character
        self.bone_names = character.names
        camera = LEVEL_CAMERA_FROM_WORLD if camera_from_world is None else camera_from_world
        self._world_from_camera = quaternion_from_matrix(np.asarray(camera, np.float64).T)
        target_map = bone_map(character, target_overrides)
        tgt_rest = rest_world(character)
        self._rest_world = tgt_rest.rotations[0]
        f_tgt = facing(tgt_rest, target_map)[0]
        yaw = swing_between(_FORWARD, f_tgt) if np.linalg.norm(f_tgt) > 0 else _IDENTITY
        self._yaw, self._yaw_inv = yaw, quaternion_conjugate(yaw)
        children = canonical_children(target_map)
        #: rig segment index -> (character joint, align quaternion)
        self._mapped: list[tuple[int, int, FloatArray]] = []
        for s, seg in enumerate(rig.segments):
            canonical = RIG_CANONICAL.get(seg.name)
            if canonical is None or canonical not in target_map:
                continue
            jt = target_map[canonical]
            if canonical == "hips":
                src_frame = np.asarray([quaternion_apply(yaw, axis) for axis in np.eye(3)]).T
                align = quaternion_from_matrix(src_frame @ body_frame(tgt_rest, target_map).T)
            else:
                child = children.get(canonical)
                end = bone_end(
                    character,
                    jt,
                    tgt_rest.positions,
                    tgt_rest.rotations,
                    target_map[child] if child else None,
                )
                align = _IDENTITY
                if end is not None:
                    d_t = end[0] - tgt_rest.positions[0, jt]
                    d_s = quaternion_apply(yaw, seg.direction)
                    if np.linalg.norm(d_t) > 1e-9:
                        align = swing_between(d_t, d_s)
            self._mapped.append((s, jt, quaternion_multiply(align, self._rest_world[jt])))
        # the spine: joints strictly between the hips and the chest
        self._spine: list[tuple[int, float]] = []
        self._hips = target_map["hips"]
        self._chest = target_map.get("chest")
        if self._chest is not None and any(jt == self._chest for _, jt, _ in self._mapped):
            chain = character.chain_to_root(self._chest)
            if self._hips in chain:
                between = chain[1 : chain.index(self._hips)][::-1]
                n = len(between)
                self._spine = [(j, (k + 1) / (n + 1)) for k, j in enumerate(between)]
        self._parents = character.parents
        self._rest_local = character.rest_rotations
        if gltf_rig is not None:
            self._anchor = quaternion_from_matrix(
                gltf_rig.node_parent_from_skeleton_parent[:, :3, :3]
            )
        else:
            self._anchor = np.tile(_IDENTITY, (character.n_joints, 1))
        self._prepare_fast_path()

    def _prepare_fast_path(self) -> None:
        """Constants of :meth:`node_rotations`.

        Only the mapped joints and the spine ("driven" joints) change their local
        rotation; every other joint keeps its rest rotation relative to its parent. So a
        driven joint's parent's world rotation is its nearest driven ancestor's times a
        constant product of rest rotations (or a constant rest world rotation when it has
        no driven ancestor).
        """
        self._segments = np.array([s for s, _, _ in self._mapped], dtype=np.intp)
        self._mapped_joints = np.array([jt for _, jt, _ in self._mapped], dtype=np.intp)
        self._aligned_rest = np.array([q for _, _, q in self._mapped]).reshape(-1, 4)
        spine = [j for j, _ in self._spine]
        self._spine_joints = np.array(spine, dtype=np.intp)
        self._spine_fractions = np.array([f for _, f in self._spine])
        driven = list(self._mapped_joints) + spine
        self._driven = np.array(driven, dtype=np.intp)
        slot = {int(j): k for k, j in enumerate(driven)}
        anchor_slot = np.full(len(driven), -1, dtype=np.intp)
        parent_from_anchor = np.tile(_IDENTITY, (len(driven), 1))
        for k, j in enumerate(driven):
            p = int(self._parents[j])
            product = _IDENTITY
            while p >= 0 and p not in slot:
                product = quaternion_multiply(self._rest_local[p], product)
                p = int(self._parents[p])
            if p >= 0:
                anchor_slot[k] = slot[p]
            parent_from_anchor[k] = product
        # world[parent(j)] = world[anchor] * product, with world[-1] = identity
        self._anchor_slot = anchor_slot
        self._parent_world_inv_rest = quaternion_conjugate(parent_from_anchor)
        self._base_nodes = quaternion_multiply(self._anchor, self._rest_local)
        if self._spine and self._chest is not None:
            self._hips_slot = slot[int(self._hips)]
            self._chest_slot = slot[int(self._chest)]
            rest_h_inv = quaternion_conjugate(self._rest_world[self._hips])
            self._spine_rest = quaternion_multiply(rest_h_inv, self._rest_world[self._spine_joints])
            self._chest_rest_inv = quaternion_conjugate(
                quaternion_multiply(rest_h_inv, self._rest_world[self._chest])
            )

    def world_rotations(self, joint_quaternions: FloatArray) -> FloatArray:
        """Return the character's world joint rotations for one puppet pose.

        Parameters
        ----------
        joint_quaternions : ndarray, shape (n_segments, 4), (w, x, y, z)
            The rig's ``parent_from_child`` rotations, index 0 ``camera_from_root``; a row
            that is not finite counts as the identity (rest) for that joint.

        Returns
        -------
        ndarray, shape (n_joints, 4), (w, x, y, z)
            ``world_from_joint`` of every character joint.
        """
        rig_world = self._rig_world(joint_quaternions)
        n = self.character.n_joints
        world = np.empty((n, 4))
        wanted: dict[int, FloatArray] = {}
        for s, jt, aligned_rest in self._mapped:
            turned = quaternion_multiply(
                self._yaw, quaternion_multiply(rig_world[s], self._yaw_inv)
            )
            wanted[jt] = quaternion_multiply(turned, aligned_rest)
        for j in range(n):
            p = int(self._parents[j])
            if j in wanted:
                world[j] = wanted[j]
            elif p < 0:
                world[j] = self._rest_world[j]
            else:
                world[j] = quaternion_multiply(world[p], self._rest_local[j])
        if self._spine:
            hips_w = world[self._hips]
            rest_h_inv = quaternion_conjugate(self._rest_world[self._hips])
            turn = quaternion_multiply(
                quaternion_multiply(quaternion_conjugate(hips_w), world[self._chest]),
                quaternion_conjugate(
                    quaternion_multiply(rest_h_inv, self._rest_world[self._chest])
                ),
            )
            for j, fraction in self._spine:
                part = quaternion_slerp(_IDENTITY, turn, fraction)
                world[j] = quaternion_multiply(
                    hips_w,
                    quaternion_multiply(part, quaternion_multiply(rest_h_inv, self._rest_world[j])),
                )
            # joints below the spine that are not mapped follow their (moved) parents
            spine_joints = {j for j, _ in self._spine}
            for j in range(n):
                p = int(self._parents[j])
                if j not in wanted and j not in spine_joints and p >= 0:
                    world[j] = quaternion_multiply(world[p], self._rest_local[j])
        return quaternion_normalize(world)

    def node_rotations(self, joint_quaternions: FloatArray) -> FloatArray:
        """Return the character's node-local rotations (what a glTF node or three.js bone holds).

        Same result as the local rotations of :meth:`world_rotations`, computed only for
        the joints that move (see :meth:`_prepare_fast_path`).

        Parameters
        ----------
        joint_quaternions : ndarray, shape (n_segments, 4), (w, x, y, z)
            As for :meth:`world_rotations`.

        Returns
        -------
        ndarray, shape (n_joints, 4), (w, x, y, z), ``w >= 0``
        """
        rig_world = self._rig_world(joint_quaternions)
        turned = quaternion_multiply(
            self._yaw, quaternion_multiply(rig_world[self._segments], self._yaw_inv)
        )
        driven_world = quaternion_multiply(turned, self._aligned_rest)
        if self._spine:
            hips_w = driven_world[self._hips_slot]
            chest_w = driven_world[self._chest_slot]
            turn = quaternion_multiply(
                quaternion_multiply(quaternion_conjugate(hips_w), chest_w), self._chest_rest_inv
            )
            parts = quaternion_slerp(
                np.broadcast_to(_IDENTITY, (len(self._spine), 4)),
                np.broadcast_to(turn, (len(self._spine), 4)),
                self._spine_fractions,
            )
            spine_w = quaternion_multiply(hips_w, quaternion_multiply(parts, self._spine_rest))
            driven_world = np.concatenate([driven_world, spine_w])
        anchor_world = np.where(
            (self._anchor_slot >= 0)[:, None],
            driven_world[np.maximum(self._anchor_slot, 0)],
            _IDENTITY,
        )
        local = quaternion_multiply(
            self._parent_world_inv_rest,
            quaternion_multiply(quaternion_conjugate(anchor_world), driven_world),
        )
        out = self._base_nodes.copy()
        out[self._driven] = quaternion_multiply(self._anchor[self._driven], local)
        out /= np.linalg.norm(out, axis=1, keepdims=True)
        return np.where((out[:, :1] < 0), -out, out)

    def _rig_world(self, joint_quaternions: FloatArray) -> FloatArray:
        """``world_from_segment`` rotations (n_segments, 4) of the rig; bad rows = identity."""
        q = np.asarray(joint_quaternions, dtype=np.float64)
        if q.shape != (self.rig.n_segments, 4):
            raise RetargetError(
                f"joint quaternions of shape ({self.rig.n_segments}, 4) expected, got {q.shape}",
                token="joint_quaternions",
            )
        q = np.where(np.all(np.isfinite(q), axis=1, keepdims=True), q, _IDENTITY)
        rig_world = np.empty_like(q)
        for s, seg in enumerate(self.rig.segments):
            parent = rig_world[seg.parent] if seg.parent >= 0 else self._world_from_camera
            rig_world[s] = _multiply_one(parent, q[s])
        return rig_world

    def bone_rotations(self, joint_quaternions: FloatArray) -> dict[str, list[float]]:
        """:meth:`node_rotations` by bone name, three.js order ``[x, y, z, w]``."""
        q = self.node_rotations(joint_quaternions)
        xyzw = np.round(q[:, [1, 2, 3, 0]], 5).tolist()
        return dict(zip(self.bone_names, xyzw, strict=True))


def xyzw(quaternions: FloatArray) -> FloatArray:
    """Quaternions ``(..., 4)`` from (w, x, y, z) to three.js / glTF (x, y, z, w) order."""
    q = np.asarray(quaternions, dtype=np.float64)
    return q[..., [1, 2, 3, 0]]


def _multiply_one(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton product of two single quaternions (4,), in plain floats (fast for one)."""
    aw, ax, ay, az = a.tolist()
    bw, bx, by, bz = b.tolist()
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )
