"""Pose a glTF character with a motion: node transforms and linear blend skinning.

Conventions: glTF world (+Y up, metres); matrices act on column vectors;
``world_from_node`` per node. Skinned vertices follow the glTF rule
``v_world = sum_k w_k * world_from_joint_k @ inverse_bind_k @ v`` (the mesh node's own
transform is ignored); rigid meshes follow their node. Normals are transformed by the
same blended matrix and renormalised (exact for rotations and uniform scales).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from puppetcap.formats.gltf import (
    GltfDocument,
    GltfSkeleton,
    MeshPart,
    inverse_bind_matrices,
    joint_node_locals,
    load_mesh_parts,
    node_local_matrix,
    node_world_matrices,
    texture_image,
)
from puppetcap.render.raster import Mesh, merge_meshes
from puppetcap.skeleton.model import FloatArray, Motion
from puppetcap.skeleton.rotations import matrix_from_quaternion


@dataclass(frozen=True, eq=False)
class Character:
    """A glTF character ready to be posed.

    Attributes
    ----------
    doc : GltfDocument
    rig : GltfSkeleton
    parts : list of MeshPart
    inverse_bind : dict of int to ndarray, shape (n_skin_joints, 4, 4)
        Per skin index.
    rest_locals : ndarray, shape (n_nodes, 4, 4)
        ``parent_from_node`` of every node at rest.
    texture : ndarray, shape (h, w, 3), float32 linear RGB, or None
        The base colour texture, when all textured parts share one (the rasterizer draws
        one texture); otherwise parts use their vertex colours (texture sampled at the
        vertices).
    texture_index : int
        Its glTF texture index (``-1`` if none).
    """

    doc: GltfDocument
    rig: GltfSkeleton
    parts: list[MeshPart]
    inverse_bind: dict[int, FloatArray]
    rest_locals: FloatArray
    texture: NDArray[np.float32] | None
    texture_index: int


def load_character(doc: GltfDocument, rig: GltfSkeleton) -> Character:
    """Gather the meshes and skins of a glTF document for :func:`pose_mesh`."""
    parts = load_mesh_parts(doc)
    skins = {p.skin for p in parts if p.skin >= 0}
    ibm = {s: inverse_bind_matrices(doc, s) for s in skins}
    rest = np.stack([node_local_matrix(n) for n in doc.nodes])
    used = {p.texture for p in parts if p.texture >= 0}
    image = texture_image(doc, used.pop()) if len(used) == 1 else None
    index = next((p.texture for p in parts if p.texture >= 0), -1) if image is not None else -1
    texture = None if image is None else np.ascontiguousarray(image, dtype=np.float32)
    return Character(doc, rig, parts, ibm, rest, texture, index)


def node_world_for_motion(character: Character, motion: Motion, frames: np.ndarray) -> FloatArray:
    """``world_from_node`` of every node for some frames of a motion on the character's rig.

    Parameters
    ----------
    character : Character
    motion : Motion
        On ``character.rig.skeleton``.
    frames : ndarray, shape (n,), int

    Returns
    -------
    ndarray, shape (n, n_nodes, 4, 4), metres
    """
    rig = character.rig
    rot, trans = joint_node_locals(
        rig, motion.local_rotations[frames], motion.local_translations[frames]
    )
    locals_ = np.broadcast_to(character.rest_locals, (len(frames),) + character.rest_locals.shape)
    locals_ = locals_.copy()
    for j, node in enumerate(rig.joint_nodes):
        m = matrix_from_quaternion(rot[:, j]) * rig.rest_scales[j][None, None, :]
        locals_[:, node, :3, :3] = m
        locals_[:, node, :3, 3] = trans[:, j]
    return node_world_matrices(character.doc, locals_)


def pose_mesh(character: Character, node_world: FloatArray) -> Mesh:
    """Return the character's triangles in world space for one frame.

    Parameters
    ----------
    character : Character
    node_world : ndarray, shape (n_nodes, 4, 4)
        ``world_from_node`` (one frame of :func:`node_world_for_motion`).

    Returns
    -------
    Mesh
        All parts merged; vertex colours from the materials.
    """
    meshes = []
    for part in character.parts:
        if part.skin >= 0:
            joints = character.doc.gltf["skins"][part.skin]["joints"]
            joint_mats = node_world[joints] @ character.inverse_bind[part.skin]
            blend = np.einsum("vk,vkab->vab", part.weights, joint_mats[part.joints])
        else:
            blend = np.broadcast_to(node_world[part.node], (len(part.positions), 4, 4))
        pos = np.einsum("vab,vb->va", blend[:, :3, :3], part.positions) + blend[:, :3, 3]
        nrm = np.einsum("vab,vb->va", blend[:, :3, :3], part.normals)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        if character.texture is not None and part.texture == character.texture_index:
            h, w = character.texture.shape[:2]
            uv = part.uvs if part.uvs is not None else np.zeros((len(pos), 2))
            pixels = np.mod(uv, 1.0) * np.array([w, h]) - 0.5
            textured = np.ones(len(part.triangles), dtype=bool)
            meshes.append(Mesh(pos, nrm, part.colors, part.triangles, pixels, textured))
        else:
            meshes.append(Mesh(pos, nrm, part.colors, part.triangles))
    return merge_meshes(meshes)
