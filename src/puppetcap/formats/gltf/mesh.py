"""glTF meshes for the preview renderer: primitives, base colours and textures.

Colours are linear RGB in [0, 1]; textures are float RGB(A) arrays, shape (h, w, c).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from puppetcap.formats.gltf.container import GltfDocument, buffer_view_bytes, read_accessor
from puppetcap.skeleton.model import FloatArray, IntArray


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
    """Return the primitive's base colour texture index and UVs, or (-1, None)."""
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
    """Return a texture's image as linear RGB floats, shape (h, w, 3), or None if undecodable."""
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
