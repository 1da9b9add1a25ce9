"""The glTF scene graph: node transforms, parents, order and world matrices.

Matrices act on column vectors, ``parent_from_node`` (the JSON stores them column-major).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from puppetcap.formats.errors import GltfError
from puppetcap.formats.gltf.container import GltfDocument
from puppetcap.skeleton.model import FloatArray, IntArray
from puppetcap.skeleton.rotations import (
    matrix_from_quaternion,
)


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
