"""glTF 2.0 / GLB reading and writing: nodes, skins, meshes and animations.

What this module relies on and guarantees:

- glTF conventions: right-handed, +Y up, metres, quaternions stored ``(x, y, z, w)``; node
  matrices are column-major in the JSON. Inside puppetcap quaternions are ``(w, x, y, z)``
  and matrices act on column vectors (``v_parent = parent_from_node @ v_node``).
- :func:`skin_skeleton` turns a skin's joint hierarchy into a
  :class:`puppetcap.skeleton.Skeleton`. Its "file units" are the units of the skin root's
  parent node (centimetres for Mixamo exports, whose armature node scales by 0.01), and
  ``metres_per_unit`` converts them; its world axes are the glTF scene's axes. Joint
  rotations are taken from the node transforms with scale removed (polar decomposition),
  so joints with scale close to 1 keep their exact rest pose.
- :func:`add_animation` appends one animation (rotation per joint, translation where the
  motion moves a joint away from its rest offset) to a document; every existing object,
  including all buffer bytes, is kept: the old buffers are copied verbatim into the new
  binary chunk and the new data goes after them.
- :func:`write_gltf` writes ``.glb`` (one binary chunk) or ``.gltf`` (JSON plus a sibling
  ``.bin``) atomically (:mod:`puppetcap.io_utils`).
"""

from __future__ import annotations

import base64
import copy
import json
import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from puppetcap.errors import PuppetcapError
from puppetcap.io_utils import atomic_write_bytes, atomic_write_text
from puppetcap.paths import repo_root
from puppetcap.skeleton.model import FloatArray, IntArray, Motion, Skeleton
from puppetcap.skeleton.rotations import (
    matrix_from_quaternion,
    quaternion_from_matrix,
    quaternion_multiply,
    quaternion_normalize,
    quaternion_slerp,
)

GLB_MAGIC = 0x46546C67
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

_COMPONENT_DTYPES: dict[int, np.dtype] = {
    5120: np.dtype(np.int8),
    5121: np.dtype(np.uint8),
    5122: np.dtype(np.int16),
    5123: np.dtype(np.uint16),
    5125: np.dtype(np.uint32),
    5126: np.dtype(np.float32),
}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}

#: Fraction of joints whose offsets must agree between bind pose and node pose for the
#: bind pose to be used as the rest pose (see ``_bind_pose``).
BIND_POSE_AGREEMENT = 0.9

#: A joint whose translation differs from its rest offset by more than this (file units)
#: in some frame gets a translation channel.
TRANSLATION_EPS = 1e-6


class GltfError(PuppetcapError, ValueError):
    """A glTF/GLB file that cannot be read, or a request it cannot satisfy."""


@dataclass(eq=False)
class GltfDocument:
    """A parsed glTF asset: its JSON and the bytes of each buffer.

    Attributes
    ----------
    gltf : dict
        The JSON document.
    buffers : list of bytes
        The bytes of ``gltf["buffers"][i]`` (GLB chunk, data URI or external file).
    path : Path
        Where it was read from (used in error messages and to resolve image URIs).
    """

    gltf: dict[str, Any]
    buffers: list[bytes]
    path: Path

    @property
    def nodes(self) -> list[dict[str, Any]]:
        """The node list (empty if the file has none)."""
        nodes: list[dict[str, Any]] = self.gltf.get("nodes", [])
        return nodes

    def node_name(self, index: int) -> str:
        """The node's name, or ``node<index>`` if it has none."""
        return str(self.nodes[index].get("name", f"node{index}"))


def load_gltf(path: str | Path) -> GltfDocument:
    """Read a ``.glb`` or ``.gltf`` file (external and data-URI buffers are loaded).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    GltfDocument

    Raises
    ------
    GltfError
        If the file is not a valid glTF 2.0 asset.
    """
    path = Path(path)
    data = path.read_bytes()
    binary: bytes | None = None
    if len(data) >= 12 and struct.unpack_from("<I", data, 0)[0] == GLB_MAGIC:
        _magic, version, length = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise GltfError(f"GLB version {version}, expected 2", path=path, token="version")
        if length > len(data):
            raise GltfError(
                f"GLB header says {length} bytes, file has {len(data)}", path=path, token="length"
            )
        offset = 12
        text: bytes | None = None
        while offset + 8 <= length:
            chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
            chunk = data[offset + 8 : offset + 8 + chunk_len]
            if chunk_type == CHUNK_JSON and text is None:
                text = chunk
            elif chunk_type == CHUNK_BIN and binary is None:
                binary = chunk
            offset += 8 + chunk_len
        if text is None:
            raise GltfError("GLB has no JSON chunk", path=path, token="chunk")
    else:
        text = data
    try:
        gltf = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise GltfError(f"not valid glTF JSON: {exc}", path=path, line=line) from None
    if not isinstance(gltf, dict) or not str(gltf.get("asset", {}).get("version", "")).startswith(
        "2"
    ):
        raise GltfError("asset.version must be 2.x", path=path, token="asset.version")
    buffers = []
    for i, buf in enumerate(gltf.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            if binary is None:
                raise GltfError(
                    f"buffers[{i}] has no uri and the file has no binary chunk",
                    path=path,
                    token=f"buffers[{i}]",
                )
            buffers.append(binary)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            buffers.append((path.parent / uri).read_bytes())
        if len(buffers[-1]) < int(buf.get("byteLength", 0)):
            raise GltfError(
                f"buffers[{i}] holds {len(buffers[-1])} bytes, byteLength is {buf['byteLength']}",
                path=path,
                token=f"buffers[{i}].byteLength",
            )
    return GltfDocument(gltf, buffers, path)


def buffer_view_bytes(doc: GltfDocument, view_index: int) -> bytes:
    """The bytes of one buffer view."""
    view = doc.gltf["bufferViews"][view_index]
    start = int(view.get("byteOffset", 0))
    return doc.buffers[int(view["buffer"])][start : start + int(view["byteLength"])]


def read_accessor(doc: GltfDocument, index: int) -> FloatArray:
    """Decode an accessor to floats (normalised integers are scaled to [0, 1] / [-1, 1]).

    Parameters
    ----------
    doc : GltfDocument
    index : int

    Returns
    -------
    ndarray, shape (count, n_components) or (count,) for scalars, float64
    """
    acc = doc.gltf["accessors"][index]
    dtype = _COMPONENT_DTYPES.get(int(acc["componentType"]))
    n_comp = _TYPE_SIZES.get(str(acc["type"]))
    if dtype is None or n_comp is None:
        raise GltfError(
            f"accessors[{index}] has unsupported componentType/type", path=doc.path, token="type"
        )
    count = int(acc["count"])
    out: FloatArray = np.zeros((count, n_comp), dtype=np.float64)
    if "bufferView" in acc:
        view = doc.gltf["bufferViews"][acc["bufferView"]]
        raw = doc.buffers[int(view["buffer"])]
        base = int(view.get("byteOffset", 0)) + int(acc.get("byteOffset", 0))
        elem = dtype.itemsize * n_comp
        stride = int(view.get("byteStride", elem))
        if count and base + stride * (count - 1) + elem > len(raw):
            raise GltfError(
                f"accessors[{index}] reads past the end of its buffer",
                path=doc.path,
                token=f"accessors[{index}]",
            )
        strided = np.lib.stride_tricks.as_strided(
            np.frombuffer(raw, dtype=np.uint8, offset=base, count=len(raw) - base),
            shape=(count, elem),
            strides=(stride, 1),
        )
        out[:] = np.ascontiguousarray(strided).view(dtype).reshape(count, n_comp)
    sparse = acc.get("sparse")
    if sparse:
        n_sparse = int(sparse["count"])
        ind = sparse["indices"]
        idx_dtype = _COMPONENT_DTYPES[int(ind["componentType"])]
        idx = np.frombuffer(
            buffer_view_bytes(doc, ind["bufferView"]),
            dtype=idx_dtype,
            count=n_sparse,
            offset=int(ind.get("byteOffset", 0)),
        ).astype(np.int64)
        val = sparse["values"]
        vals = np.frombuffer(
            buffer_view_bytes(doc, val["bufferView"]),
            dtype=dtype,
            count=n_sparse * n_comp,
            offset=int(val.get("byteOffset", 0)),
        ).reshape(n_sparse, n_comp)
        out[idx] = vals
    if acc.get("normalized") and dtype.kind in "iu":
        out = out / float(np.iinfo(dtype).max)
        if dtype.kind == "i":
            out = np.maximum(out, -1.0)
    return out[:, 0] if n_comp == 1 else out


def node_local_matrix(node: dict[str, Any]) -> FloatArray:
    """``parent_from_node`` of one node, shape (4, 4), from its TRS or matrix."""
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T.copy()
    out = np.eye(4)
    x, y, z, w = node.get("rotation", [0.0, 0.0, 0.0, 1.0])
    scale = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64)
    out[:3, :3] = matrix_from_quaternion([w, x, y, z]) * scale[None, :]
    out[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    return out


def node_parents(doc: GltfDocument) -> IntArray:
    """Parent node index of every node (``-1`` for scene roots), shape (n_nodes,)."""
    parents = np.full(len(doc.nodes), -1, dtype=np.int64)
    for i, node in enumerate(doc.nodes):
        for c in node.get("children", []):
            if parents[c] >= 0:
                raise GltfError(
                    f"node {c} has two parents ({parents[c]} and {i})",
                    path=doc.path,
                    token=f"nodes[{i}].children",
                )
            parents[c] = i
    return parents


def node_order(doc: GltfDocument) -> list[int]:
    """All nodes, each after its parent (depth-first, children in file order).

    Depth-first order is also the order a BVH file lists joints in, so a skeleton built
    from it writes to BVH with its joints in the same order.
    """
    parents = node_parents(doc)
    order: list[int] = []
    stack = [i for i in range(len(doc.nodes)) if parents[i] < 0][::-1]
    while stack and len(order) <= len(doc.nodes):
        node = stack.pop()
        order.append(node)
        stack.extend(int(c) for c in reversed(doc.nodes[node].get("children", [])))
    if len(order) != len(doc.nodes):
        raise GltfError("the node hierarchy has a cycle", path=doc.path, token="nodes")
    return order


def node_world_matrices(doc: GltfDocument, local_matrices: FloatArray | None = None) -> FloatArray:
    """``world_from_node`` of every node.

    Parameters
    ----------
    doc : GltfDocument
    local_matrices : ndarray, shape (..., n_nodes, 4, 4), optional
        ``parent_from_node`` per node (with any leading batch shape, e.g. frames); the
        document's rest transforms if omitted.

    Returns
    -------
    ndarray, shape (..., n_nodes, 4, 4), glTF world units (metres)
    """
    if local_matrices is None:
        local_matrices = np.stack([node_local_matrix(n) for n in doc.nodes])
    parents = node_parents(doc)
    world = np.empty_like(local_matrices)
    for i in node_order(doc):
        p = parents[i]
        if p < 0:
            world[..., i, :, :] = local_matrices[..., i, :, :]
        else:
            world[..., i, :, :] = world[..., p, :, :] @ local_matrices[..., i, :, :]
    return world


def _rotation_part(matrix: FloatArray) -> tuple[FloatArray, float]:
    """Closest rotation to a 3x3 matrix (polar decomposition) and its mean scale."""
    u, s, vt = np.linalg.svd(matrix)
    rot = u @ vt
    if np.linalg.det(rot) < 0:
        raise ValueError("mirroring transform")
    return rot, float(np.cbrt(np.prod(s)))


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
    """The joint hierarchy of ``skins[skin]`` as a skeleton at its node rest pose.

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


def add_animation(
    doc: GltfDocument, rig: GltfSkeleton, motion: Motion, name: str = "puppetcap"
) -> GltfDocument:
    """A copy of ``doc`` with ``motion`` added as a new animation of ``rig``'s joints.

    Parameters
    ----------
    doc : GltfDocument
    rig : GltfSkeleton
        From :func:`skin_skeleton` on ``doc``.
    motion : Motion
        On ``rig.skeleton`` (same joints, same order).
    name : str
        The animation's name.

    Returns
    -------
    GltfDocument
        One buffer: the old buffers' bytes verbatim, then the new animation data.

    Raises
    ------
    GltfError
        If the motion is on another skeleton or holds non-finite values.
    """
    skel = rig.skeleton
    if motion.skeleton.names != skel.names:
        raise GltfError(
            "the motion is not on this model's skeleton", path=doc.path, token="animations"
        )
    if not (
        np.all(np.isfinite(motion.local_rotations))
        and np.all(np.isfinite(motion.local_translations))
    ):
        raise GltfError("the motion holds NaN or infinite values", path=doc.path, token=name)
    gltf = copy.deepcopy(doc.gltf)
    blob, view_remap = _merge_buffers(doc)
    for view in gltf.get("bufferViews", []):
        view["byteOffset"] = view_remap[int(view["buffer"])] + int(view.get("byteOffset", 0))
        view["buffer"] = 0
    gltf.setdefault("bufferViews", [])
    gltf.setdefault("accessors", [])
    # Animated nodes may not use "matrix" (glTF 2.0, 5.25): give them the same transform
    # as translation, rotation and scale.
    for node in rig.joint_nodes:
        if "matrix" in gltf["nodes"][node]:
            gltf["nodes"][node].update(_trs_from_matrix(node_local_matrix(gltf["nodes"][node])))
            del gltf["nodes"][node]["matrix"]
    rotations, translations = joint_node_locals(
        rig, motion.local_rotations, motion.local_translations
    )
    times = (np.arange(motion.n_frames) * motion.frame_time).astype(np.float32)

    def add_accessor(values: np.ndarray, kind: str, with_bounds: bool) -> int:
        nonlocal blob
        data = np.ascontiguousarray(values, dtype=np.float32)
        pad = (-len(blob)) % 4
        blob += b"\0" * pad
        gltf["bufferViews"].append(
            {"buffer": 0, "byteOffset": len(blob), "byteLength": int(data.nbytes)}
        )
        blob += data.tobytes()
        acc: dict[str, Any] = {
            "bufferView": len(gltf["bufferViews"]) - 1,
            "componentType": 5126,
            "count": int(data.shape[0]),
            "type": kind,
        }
        if with_bounds:
            flat = data.reshape(data.shape[0], -1)
            acc["min"] = [float(v) for v in flat.min(axis=0)]
            acc["max"] = [float(v) for v in flat.max(axis=0)]
        gltf["accessors"].append(acc)
        return len(gltf["accessors"]) - 1

    time_acc = add_accessor(times, "SCALAR", True)
    samplers: list[dict[str, Any]] = []
    channels: list[dict[str, Any]] = []
    rest_t = skel.offsets
    for j, node in enumerate(rig.joint_nodes):
        q = rotations[:, j]
        q = np.where((q[:, :1] < 0), -q, q)
        xyzw = np.concatenate([q[:, 1:], q[:, :1]], axis=1)
        xyzw /= np.linalg.norm(xyzw, axis=1, keepdims=True)
        samplers.append(
            {
                "input": time_acc,
                "output": add_accessor(xyzw, "VEC4", False),
                "interpolation": "LINEAR",
            }
        )
        channels.append(
            {"sampler": len(samplers) - 1, "target": {"node": node, "path": "rotation"}}
        )
        moved = np.max(np.abs(motion.local_translations[:, j] - rest_t[j])) > TRANSLATION_EPS
        if j == 0 or moved:
            samplers.append(
                {
                    "input": time_acc,
                    "output": add_accessor(translations[:, j], "VEC3", False),
                    "interpolation": "LINEAR",
                }
            )
            channels.append(
                {"sampler": len(samplers) - 1, "target": {"node": node, "path": "translation"}}
            )
    gltf.setdefault("animations", []).append(
        {"name": name, "samplers": samplers, "channels": channels}
    )
    blob += b"\0" * ((-len(blob)) % 4)
    gltf["buffers"] = [{"byteLength": len(blob)}]
    return GltfDocument(gltf, [bytes(blob)], doc.path)


def _trs_from_matrix(matrix: FloatArray) -> dict[str, list[float]]:
    """glTF ``translation``/``rotation`` (x, y, z, w)/``scale`` of a 4x4 node matrix."""
    rot, _ = _rotation_part(matrix[:3, :3])
    scale = np.linalg.norm(matrix[:3, :3], axis=0)
    w, x, y, z = quaternion_from_matrix(rot)
    return {
        "translation": [float(v) for v in matrix[:3, 3]],
        "rotation": [float(x), float(y), float(z), float(w)],
        "scale": [float(v) for v in scale],
    }


def _merge_buffers(doc: GltfDocument) -> tuple[bytearray, list[int]]:
    """All buffers concatenated (each 8-byte aligned) and each one's start offset."""
    blob = bytearray()
    starts = []
    for data in doc.buffers:
        blob += b"\0" * ((-len(blob)) % 8)
        starts.append(len(blob))
        blob += data
    return blob, starts


def write_gltf(doc: GltfDocument, path: str | Path) -> None:
    """Write a document with one buffer as ``.glb`` or ``.gltf`` (+ ``.bin``), atomically.

    Parameters
    ----------
    doc : GltfDocument
        As returned by :func:`add_animation` (exactly one buffer).
    path : str or Path
        Ends in ``.glb`` or ``.gltf``.

    Raises
    ------
    GltfError
        If the suffix is neither, or the document has more than one buffer.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".glb", ".gltf"):
        raise GltfError(f"output must end in .glb or .gltf, got {path.name}", path=path)
    if len(doc.buffers) > 1:
        raise GltfError("write_gltf needs a document with one buffer", path=path, token="buffers")
    gltf = copy.deepcopy(doc.gltf)
    gltf.setdefault("asset", {"version": "2.0"})
    blob = doc.buffers[0] if doc.buffers else b""
    if suffix == ".glb":
        if gltf.get("buffers"):
            gltf["buffers"][0].pop("uri", None)
        text = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
        text += b" " * ((-len(text)) % 4)
        body = struct.pack("<II", len(text), CHUNK_JSON) + text
        if blob:
            padded = blob + b"\0" * ((-len(blob)) % 4)
            body += struct.pack("<II", len(padded), CHUNK_BIN) + padded
        atomic_write_bytes(path, struct.pack("<III", GLB_MAGIC, 2, 12 + len(body)) + body)
        return
    if blob:
        bin_path = path.with_suffix(".bin")
        atomic_write_bytes(bin_path, blob)
        gltf["buffers"][0]["uri"] = bin_path.name
    atomic_write_text(path, json.dumps(gltf, indent=1))


@dataclass(frozen=True, eq=False)
class MeshPart:
    """One triangle primitive of a mesh, ready to draw.

    Attributes
    ----------
    node : int
        The node that instances the mesh.
    positions : ndarray, shape (n_vertices, 3), node units
    normals : ndarray, shape (n_vertices, 3)
    triangles : ndarray, shape (n_triangles, 3), int
    colors : ndarray, shape (n_vertices, 3), linear RGB in [0, 1]
        Base colour factor times the base colour texture sampled at the vertex.
    skin : int
        Skin index, ``-1`` for a rigid mesh that follows its node.
    joints : ndarray, shape (n_vertices, 4), int
        Indices into the skin's ``joints`` list.
    weights : ndarray, shape (n_vertices, 4)
    texture : int
        glTF texture index of the base colour texture, ``-1`` if none.
    uvs : ndarray, shape (n_vertices, 2) or None
        Its texture coordinates (0..1, v down), when the part has a texture.
    """

    node: int
    positions: FloatArray
    normals: FloatArray
    triangles: IntArray
    colors: FloatArray
    skin: int
    joints: IntArray
    weights: FloatArray
    texture: int = -1
    uvs: FloatArray | None = None


def _base_colors(doc: GltfDocument, prim: dict[str, Any], n_vertices: int) -> FloatArray:
    mats = doc.gltf.get("materials", [])
    colors: FloatArray = np.full((n_vertices, 3), 0.8)
    if "material" not in prim or prim["material"] >= len(mats):
        return colors
    pbr = mats[prim["material"]].get("pbrMetallicRoughness", {})
    factor = np.asarray(pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])[:3])
    colors = np.broadcast_to(factor, (n_vertices, 3)).copy()
    tex = pbr.get("baseColorTexture")
    uv_name = f"TEXCOORD_{tex.get('texCoord', 0)}" if tex else ""
    if tex and uv_name in prim["attributes"]:
        image = texture_image(doc, int(tex["index"]))
        if image is not None:
            uv = read_accessor(doc, prim["attributes"][uv_name])
            h, w = image.shape[:2]
            px = np.clip((np.mod(uv[:, 0], 1.0) * (w - 1)).astype(int), 0, w - 1)
            py = np.clip((np.mod(uv[:, 1], 1.0) * (h - 1)).astype(int), 0, h - 1)
            colors = colors * image[py, px]
    return colors


def _base_texture(doc: GltfDocument, prim: dict[str, Any]) -> tuple[int, FloatArray | None]:
    """The primitive's base colour texture index and UVs, or (-1, None)."""
    mats = doc.gltf.get("materials", [])
    if "material" not in prim or prim["material"] >= len(mats):
        return -1, None
    tex = mats[prim["material"]].get("pbrMetallicRoughness", {}).get("baseColorTexture")
    if not tex:
        return -1, None
    uv_name = f"TEXCOORD_{tex.get('texCoord', 0)}"
    if uv_name not in prim["attributes"]:
        return -1, None
    return int(tex["index"]), read_accessor(doc, prim["attributes"][uv_name])


def texture_image(doc: GltfDocument, texture: int) -> FloatArray | None:
    """A texture's image as linear RGB floats, shape (h, w, 3), or None if undecodable."""
    textures = doc.gltf.get("textures", [])
    if texture >= len(textures) or "source" not in textures[texture]:
        return None
    image_def = doc.gltf["images"][textures[texture]["source"]]
    if "bufferView" in image_def:
        raw = buffer_view_bytes(doc, int(image_def["bufferView"]))
    elif str(image_def.get("uri", "")).startswith("data:"):
        raw = base64.b64decode(image_def["uri"].split(",", 1)[1])
    elif "uri" in image_def:
        raw = (doc.path.parent / image_def["uri"]).read_bytes()
    else:
        return None
    decoded = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_COLOR)
    if decoded is None:
        return None
    srgb = decoded[:, :, ::-1].astype(np.float64) / 255.0
    linear: FloatArray = srgb**2.2
    return linear


def load_mesh_parts(doc: GltfDocument) -> list[MeshPart]:
    """Every triangle primitive instanced by a node of the default scene.

    Returns
    -------
    list of MeshPart
    """
    parts = []
    meshes = doc.gltf.get("meshes", [])
    for n, node in enumerate(doc.nodes):
        if "mesh" not in node:
            continue
        for prim in meshes[node["mesh"]]["primitives"]:
            if prim.get("mode", 4) != 4 or "POSITION" not in prim["attributes"]:
                continue
            attrs = prim["attributes"]
            pos = read_accessor(doc, attrs["POSITION"])
            n_v = len(pos)
            if "indices" in prim:
                tri = read_accessor(doc, prim["indices"]).astype(np.int64).reshape(-1, 3)
            else:
                tri = np.arange(n_v - n_v % 3, dtype=np.int64).reshape(-1, 3)
            nrm = read_accessor(doc, attrs["NORMAL"]) if "NORMAL" in attrs else np.zeros_like(pos)
            skin = int(node.get("skin", -1)) if "JOINTS_0" in attrs else -1
            if skin >= 0:
                jnt = read_accessor(doc, attrs["JOINTS_0"]).astype(np.int64)
                wgt = read_accessor(doc, attrs["WEIGHTS_0"])
                total = wgt.sum(axis=1, keepdims=True)
                wgt = wgt / np.where(total > 0, total, 1.0)
            else:
                jnt = np.zeros((n_v, 4), dtype=np.int64)
                wgt = np.zeros((n_v, 4))
            texture, uvs = _base_texture(doc, prim)
            parts.append(
                MeshPart(
                    n, pos, nrm, tri, _base_colors(doc, prim, n_v), skin, jnt, wgt, texture, uvs
                )
            )
    return parts


def inverse_bind_matrices(doc: GltfDocument, skin: int) -> FloatArray:
    """``joint_from_bind`` matrices of a skin, shape (n_skin_joints, 4, 4) (identity if absent)."""
    s = doc.gltf["skins"][skin]
    n = len(s["joints"])
    if "inverseBindMatrices" not in s:
        return np.tile(np.eye(4), (n, 1, 1))
    flat = read_accessor(doc, s["inverseBindMatrices"])
    return flat.reshape(n, 4, 4).transpose(0, 2, 1).copy()


def animation_names(doc: GltfDocument) -> list[str]:
    """Names of the document's animations (``animation<i>`` for unnamed ones)."""
    return [
        str(a.get("name", f"animation{i}")) for i, a in enumerate(doc.gltf.get("animations", []))
    ]


def find_animation(doc: GltfDocument, which: str | int | None = None) -> int:
    """Index of an animation by name or index; the last one if ``which`` is None.

    Raises
    ------
    GltfError
        If the file has no animations or none matches.
    """
    names = animation_names(doc)
    if not names:
        raise GltfError("the file has no animations", path=doc.path, token="animations")
    if which is None:
        return len(names) - 1
    if isinstance(which, int) or str(which).isdigit():
        index = int(which)
        if 0 <= index < len(names):
            return index
    elif which in names:
        return names.index(str(which))
    raise GltfError(
        f"no animation {which!r}; the file has: {', '.join(names)}",
        path=doc.path,
        token="animations",
    )


def _sample_channel(
    times: FloatArray, values: FloatArray, interpolation: str, at: FloatArray, rotation: bool
) -> FloatArray:
    """Sample a LINEAR/STEP/CUBICSPLINE channel at times ``at`` (cubic: its key values)."""
    if interpolation == "CUBICSPLINE":
        values = values.reshape(len(times), 3, -1)[:, 1]
    if len(times) == 1:
        return np.broadcast_to(values[0], (len(at), values.shape[1])).copy()
    i1 = np.clip(np.searchsorted(times, at, side="right"), 1, len(times) - 1)
    i0 = i1 - 1
    span = np.maximum(times[i1] - times[i0], 1e-12)
    w: FloatArray = np.clip((at - times[i0]) / span, 0.0, 1.0)
    if interpolation == "STEP":
        w = np.where(at >= times[i1], 1.0, 0.0)
    if rotation:
        out: FloatArray = quaternion_slerp(values[i0], values[i1], w)
        return out
    out = (1.0 - w)[:, None] * values[i0] + w[:, None] * values[i1]
    return out


def read_animation(
    doc: GltfDocument, rig: GltfSkeleton, which: str | int | None = None, fps: float | None = None
) -> Motion:
    """One animation of the document as a :class:`Motion` on ``rig.skeleton``.

    Parameters
    ----------
    doc : GltfDocument
    rig : GltfSkeleton
    which : str or int, optional
        Animation name or index (default: the last one).
    fps : float, optional
        Sampling rate; default the rate of the animation's keys (at most 120).

    Returns
    -------
    Motion
        Joints without channels keep their node's rest transform; channels on other nodes
        (not skin joints) are ignored.
    """
    index = find_animation(doc, which)
    anim = doc.gltf["animations"][index]
    name = animation_names(doc)[index]
    node_joint = {n: j for j, n in enumerate(rig.joint_nodes)}
    channels: dict[tuple[int, str], tuple[FloatArray, FloatArray, str]] = {}
    end = 0.0
    steps = []
    for ch in anim.get("channels", []):
        node = ch.get("target", {}).get("node")
        path = ch.get("target", {}).get("path")
        if node not in node_joint or path not in ("rotation", "translation"):
            continue
        sampler = anim["samplers"][ch["sampler"]]
        times = read_accessor(doc, sampler["input"]).reshape(-1)
        values = read_accessor(doc, sampler["output"])
        channels[(node_joint[node], path)] = (
            times,
            values,
            str(sampler.get("interpolation", "LINEAR")),
        )
        end = max(end, float(times[-1]))
        if len(times) > 1:
            steps.append(float(np.median(np.diff(times))))
    if fps is None:
        fps = min(120.0, 1.0 / min(steps)) if steps and min(steps) > 0 else 30.0
    n_frames = int(np.floor(end * fps + 1e-3)) + 1
    at = np.arange(n_frames) / fps
    skel = rig.skeleton
    node_rot = np.empty((n_frames, skel.n_joints, 4))
    node_t = np.empty((n_frames, skel.n_joints, 3))
    for j, node in enumerate(rig.joint_nodes):
        rest = doc.nodes[node]
        if "matrix" in rest:
            m = node_local_matrix(rest)
            rot3 = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0, keepdims=True)
            node_rot[:, j] = quaternion_from_matrix(rot3)
            node_t[:, j] = m[:3, 3]
        else:
            x, y, z, w = rest.get("rotation", [0.0, 0.0, 0.0, 1.0])
            node_rot[:, j] = [w, x, y, z]
            node_t[:, j] = rest.get("translation", [0.0, 0.0, 0.0])
        if (j, "rotation") in channels:
            key_times, key_values, interp = channels[(j, "rotation")]
            wxyz = np.concatenate([key_values[..., 3:4], key_values[..., :3]], axis=-1)
            node_rot[:, j] = _sample_channel(key_times, wxyz, interp, at, rotation=True)
        if (j, "translation") in channels:
            key_times, key_values, interp = channels[(j, "translation")]
            node_t[:, j] = _sample_channel(key_times, key_values, interp, at, rotation=False)
    anchor_inv = np.linalg.inv(rig.node_parent_from_skeleton_parent)
    anchor_rot = quaternion_from_matrix(anchor_inv[:, :3, :3])
    parent_from_joint = quaternion_multiply(anchor_rot[None], node_rot)
    local_t = np.einsum("jab,fjb->fja", anchor_inv[:, :3, :3], node_t) + anchor_inv[None, :, :3, 3]
    rest_inv = skel.rest_rotations * np.array([1.0, -1.0, -1.0, -1.0])
    local_rot = quaternion_multiply(rest_inv[None], parent_from_joint)
    return Motion(skel, quaternion_normalize(local_rot), local_t, 1.0 / fps, name)


def validator_script() -> Path:
    """The node script that runs the Khronos glTF validator (``tools/gltf-validator``)."""
    return repo_root() / "tools" / "gltf-validator" / "validate.js"


def khronos_validate(path: str | Path) -> dict[str, Any]:
    """Validate a file with the Khronos glTF validator (npm ``gltf-validator``, via node).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        The validator's JSON report (``report["issues"]["numErrors"]`` etc.).

    Raises
    ------
    GltfError
        If node or the validator is not installed (``npm ci --prefix tools/gltf-validator``)
        or the validator cannot read the file.
    """
    script = validator_script()
    node = shutil.which("node")
    if node is None or not (script.parent / "node_modules" / "gltf-validator").is_dir():
        raise GltfError(
            "the Khronos validator is not installed: needs node and "
            "'npm ci --prefix tools/gltf-validator'",
            path=path,
        )
    done = subprocess.run(
        [node, str(script), str(path)], capture_output=True, text=True, check=False, timeout=300
    )
    if done.returncode not in (0, 1):
        raise GltfError(f"validator failed: {done.stderr.strip()}", path=path)
    report: dict[str, Any] = json.loads(done.stdout)
    return report
