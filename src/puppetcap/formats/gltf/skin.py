"""glTF skins as skeletons: the joint hierarchy, its rest (bind) pose, node locals.

:func:`skin_skeleton` turns a skin's joint hierarchy into a
:class:`puppetcap.skeleton.Skeleton`. Its "file units" are the units of the skin root's
parent node (centimetres for Mixamo exports, whose armature node scales by 0.01), and
``metres_per_unit`` converts them; its world axes are the glTF scene's axes. Joint
rotations are taken from the node transforms with scale removed (polar decomposition),
so joints with scale close to 1 keep their exact rest pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppetcap.formats.errors import GltfError
from puppetcap.formats.gltf.container import GltfDocument, load_gltf, read_accessor
from puppetcap.formats.gltf.scene import (
    _rotation_part,
    node_local_matrix,
    node_order,
    node_parents,
    node_world_matrices,
)
from puppetcap.skeleton.model import FloatArray, IntArray, Skeleton
from puppetcap.skeleton.rotations import (
    quaternion_from_matrix,
    quaternion_multiply,
)

#: Fraction of joints whose offsets must agree between bind pose and node pose for the
#: bind pose to be used as the rest pose (see ``_bind_pose``).
BIND_POSE_AGREEMENT = 0.9


@dataclass(frozen=True, eq=False)
class GltfSkeleton:
    """A skin's joints as a :class:`Skeleton`, with what is needed to write them back.

    Attributes
    ----------
    skeleton : Skeleton
        Joints in topological order; file units are those of the skin root's parent node.
    joint_nodes : tuple of int
        The glTF node index of each skeleton joint.
    node_parent_from_skeleton_parent : ndarray, shape (n_joints, 4, 4), file units
        Fixed transform from the joint's skeleton parent frame (the parent joint's frame, or
        the world for the root) to its glTF parent node's frame; identity when the parent
        node is the parent joint.
    skin : int
        The skin index.
    rest_scales : ndarray, shape (n_joints, 3)
        Each joint node's own rest scale (kept when the node is animated).
    """

    skeleton: Skeleton
    joint_nodes: tuple[int, ...]
    node_parent_from_skeleton_parent: FloatArray
    skin: int
    rest_scales: FloatArray


def skin_skeleton(doc: GltfDocument, skin: int = 0) -> GltfSkeleton:
    """Return the joint hierarchy of ``skins[skin]`` as a skeleton at its node rest pose.

    Parameters
    ----------
    doc : GltfDocument
    skin : int

    Returns
    -------
    GltfSkeleton

    Raises
    ------
    GltfError
        If there is no such skin, the joints have several roots, or a transform mirrors.
    """
    skins = doc.gltf.get("skins", [])
    if not 0 <= skin < len(skins):
        raise GltfError(f"no skin {skin} (the file has {len(skins)})", path=doc.path, token="skins")
    joints = [int(j) for j in skins[skin]["joints"]]
    joint_set = set(joints)
    node_par = node_parents(doc)

    def parent_joint(node: int) -> int:
        p = int(node_par[node])
        while p >= 0 and p not in joint_set:
            p = int(node_par[p])
        return p

    order = [n for n in node_order(doc) if n in joint_set]
    roots = [n for n in order if parent_joint(n) < 0]
    if len(roots) != 1:
        raise GltfError(
            f"skin {skin} has {len(roots)} root joints "
            f"({', '.join(doc.node_name(r) for r in roots)}); expected one",
            path=doc.path,
            token=f"skins[{skin}].joints",
        )
    world = node_world_matrices(doc)
    root = roots[0]
    root_parent = int(node_par[root])
    if root_parent >= 0:
        _, unit_scale = _rotation_part(world[root_parent, :3, :3])
    else:
        unit_scale = 1.0
    index_of = {n: k for k, n in enumerate(order)}
    n_j = len(order)
    rot_w = np.empty((n_j, 3, 3))
    pos_w = np.empty((n_j, 3))
    scales = np.ones((n_j, 3))
    for k, n in enumerate(order):
        try:
            rot_w[k], _ = _rotation_part(world[n, :3, :3])
        except ValueError:
            raise GltfError(
                f"joint {doc.node_name(n)} has a mirroring transform",
                path=doc.path,
                token=f"nodes[{n}]",
            ) from None
        pos_w[k] = world[n, :3, 3] / unit_scale
        if "matrix" in doc.nodes[n]:
            scales[k] = np.linalg.norm(node_local_matrix(doc.nodes[n])[:3, :3], axis=0)
        else:
            scales[k] = doc.nodes[n].get("scale", [1.0, 1.0, 1.0])
    parents = np.array([index_of.get(parent_joint(n), -1) for n in order], dtype=np.int64)
    bind = _bind_pose(doc, skin, order, parents, world, unit_scale, rot_w, pos_w)
    rest_rot_w, rest_pos_w = (rot_w, pos_w) if bind is None else bind
    rest_rot = np.empty((n_j, 4))
    offsets = np.empty((n_j, 3))
    anchor = np.tile(np.eye(4), (n_j, 1, 1))
    for k, n in enumerate(order):
        p = parents[k]
        if p < 0:
            rest_rot[k] = quaternion_from_matrix(rest_rot_w[k])
            offsets[k] = rest_pos_w[k]
            if root_parent >= 0:
                rp, _ = _rotation_part(world[root_parent, :3, :3])
                skel_from_node_parent = np.eye(4)
                skel_from_node_parent[:3, :3] = rp
                skel_from_node_parent[:3, 3] = world[root_parent, :3, 3] / unit_scale
                anchor[k] = np.linalg.inv(skel_from_node_parent)
        else:
            rest_rot[k] = quaternion_from_matrix(rest_rot_w[p].T @ rest_rot_w[k])
            offsets[k] = rot_w[p].T @ (pos_w[k] - pos_w[p])
            if int(node_par[n]) != order[p]:
                np_node = int(node_par[n])
                rn, _ = _rotation_part(world[np_node, :3, :3])
                parent_from_np = np.eye(4)
                parent_from_np[:3, :3] = rot_w[p].T @ rn
                parent_from_np[:3, 3] = rot_w[p].T @ (world[np_node, :3, 3] / unit_scale - pos_w[p])
                anchor[k] = np.linalg.inv(parent_from_np)
    end_sites: dict[int, FloatArray] = {}
    for k, n in enumerate(order):
        if np.any(parents == k):
            continue
        for c in doc.nodes[n].get("children", []):
            if (
                c not in joint_set
                and "mesh" not in doc.nodes[c]
                and not doc.nodes[c].get("children")
            ):
                end_sites[k] = rot_w[k].T @ (world[c, :3, 3] / unit_scale - pos_w[k])
                break
    names = _unique_names([doc.node_name(n) for n in order])
    skeleton = Skeleton(
        names=tuple(names),
        parents=parents,
        offsets=offsets,
        rest_rotations=rest_rot,
        end_sites=end_sites,
        metres_per_unit=unit_scale,
    )
    return GltfSkeleton(skeleton, tuple(order), anchor, skin, scales)


def _bind_pose(
    doc: GltfDocument,
    skin: int,
    order: list[int],
    parents: IntArray,
    world: FloatArray,
    unit_scale: float,
    node_rot: FloatArray,
    node_pos: FloatArray,
) -> tuple[FloatArray, FloatArray] | None:
    """World rotations and positions of the joints in the skin's bind pose, if usable.

    The bind pose (inverse of ``inverseBindMatrices``) is the pose the mesh was modelled
    in, the right rest pose; a file's node transforms may hold some other pose (the
    three.js robot's default node pose has its head turned backwards). The spec puts the
    bind matrices in world space; some exporters put them in the skinned mesh node's
    space, so both readings are tried. A reading is used only if it keeps the offsets of
    :data:`BIND_POSE_AGREEMENT` of the joints in their parent's frame (the skeleton's
    shape) within 0.1 % of the node transforms' (IK targets such as pole vectors may sit
    elsewhere). Only rotations are taken from it: offsets stay the node translations,
    which is what a glTF viewer plays back.

    Returns
    -------
    (ndarray shape (n_joints, 3, 3), ndarray shape (n_joints, 3)) or None
        ``world_from_joint`` rotations and positions (file units), in ``order``.
    """
    s = doc.gltf["skins"][skin]
    if "inverseBindMatrices" not in s:
        return None
    joints = [int(j) for j in s["joints"]]
    ibm = inverse_bind_matrices(doc, skin)
    try:
        bind = np.linalg.inv(ibm[[joints.index(n) for n in order]])
    except np.linalg.LinAlgError:
        return None
    candidates = [bind]
    mesh_nodes = [i for i, node in enumerate(doc.nodes) if node.get("skin") == skin]
    if mesh_nodes:
        candidates.append(world[mesh_nodes[0]] @ bind)
    children = np.flatnonzero(parents >= 0)
    node_offsets = np.einsum(
        "kba,kb->ka", node_rot[parents[children]], node_pos[children] - node_pos[parents[children]]
    )
    size = float(np.abs(node_offsets).max()) if len(children) else 1.0
    for cand in candidates:
        try:
            rot = np.stack([_rotation_part(m[:3, :3])[0] for m in cand])
        except ValueError:
            continue
        pos = np.asarray(cand[:, :3, 3] / unit_scale, dtype=np.float64)
        offs = np.einsum(
            "kba,kb->ka", rot[parents[children]], pos[children] - pos[parents[children]]
        )
        close = np.abs(offs - node_offsets).max(axis=1) < 1e-3 * size
        if len(close) and close.mean() >= BIND_POSE_AGREEMENT:
            # The same pose as the nodes' (float32 bind matrices): keep the exact nodes.
            same = (
                np.abs(rot - node_rot).max() < 1e-5 and np.abs(pos - node_pos).max() < 1e-3 * size
            )
            return None if same else (rot, pos)
    return None


def _unique_names(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for name in names:
        if name in seen:
            seen[name] += 1
            out.append(f"{name}#{seen[name]}")
        else:
            seen[name] = 0
            out.append(name)
    return out


def load_gltf_skeleton(path: str | Path, skin: int = 0) -> tuple[GltfDocument, GltfSkeleton]:
    """Read a glTF/GLB file and the skeleton of one of its skins.

    Raises
    ------
    GltfError
        If the file has no skins.
    """
    doc = load_gltf(path)
    if not doc.gltf.get("skins"):
        raise GltfError("the model has no skin (no rigged character)", path=path, token="skins")
    return doc, skin_skeleton(doc, skin)


def joint_node_locals(
    rig: GltfSkeleton, local_rotations: FloatArray, local_translations: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Node-local rotations and translations (glTF node units) for skeleton-local poses.

    Parameters
    ----------
    rig : GltfSkeleton
    local_rotations : ndarray, shape (n_frames, n_joints, 4), quaternion (w, x, y, z)
        Animated rotations, applied after each joint's rest rotation.
    local_translations : ndarray, shape (n_frames, n_joints, 3), file units

    Returns
    -------
    rotations : ndarray, shape (n_frames, n_joints, 4), quaternion (w, x, y, z)
        ``node_parent_from_node`` rotation, what a glTF rotation channel holds.
    translations : ndarray, shape (n_frames, n_joints, 3)
        ``node_parent_from_node`` translation, in the parent node's units.
    """
    skel = rig.skeleton
    parent_from_joint = quaternion_multiply(skel.rest_rotations[None], local_rotations)
    anchor_rot = quaternion_from_matrix(rig.node_parent_from_skeleton_parent[:, :3, :3])
    rotations = quaternion_multiply(anchor_rot[None], parent_from_joint)
    translations = (
        np.einsum(
            "jab,fjb->fja", rig.node_parent_from_skeleton_parent[:, :3, :3], local_translations
        )
        + rig.node_parent_from_skeleton_parent[None, :, :3, 3]
    )
    return rotations, translations


def inverse_bind_matrices(doc: GltfDocument, skin: int) -> FloatArray:
    """``joint_from_bind`` matrices of a skin, shape (n_skin_joints, 4, 4) (identity if absent)."""
    s = doc.gltf["skins"][skin]
    n = len(s["joints"])
    if "inverseBindMatrices" not in s:
        return np.tile(np.eye(4), (n, 1, 1))
    flat = read_accessor(doc, s["inverseBindMatrices"])
    return flat.reshape(n, 4, 4).transpose(0, 2, 1).copy()
