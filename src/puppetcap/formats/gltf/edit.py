"""Edits of a whole glTF document: choose and order its animations, pose it at a frame.

What this module relies on and guarantees (conventions of :mod:`puppetcap.formats.gltf`:
quaternions stored ``(x, y, z, w)`` in the JSON; it sits above ``container``, ``scene``):

- :func:`select_animations` keeps some animations in a given order; the accessors only
  the dropped ones used, and buffer views nothing uses any more, are removed and the
  binary chunk is rebuilt from the remaining views (each keeps its start offset modulo 8,
  so every accessor stays aligned). Data is pruned only when every extension the file
  uses is one whose accessor references this module knows; otherwise the dropped
  animations' data stays in the file, unused but valid.
- :func:`pose_at_animation_start` sets the rest transform of every node an animation
  moves to the animation's first key, which is what a viewer shows before it plays
  anything (and what an importer takes as the scene's pose).

Both return a new :class:`~puppetcap.formats.gltf.container.GltfDocument`; the input is unchanged.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from puppetcap.formats.errors import GltfError
from puppetcap.formats.gltf.container import GltfDocument, read_accessor
from puppetcap.formats.gltf.scene import node_local_matrix
from puppetcap.skeleton.rotations import quaternion_from_matrix

#: Extensions that refer to no accessor other than through the places
#: :func:`_accessor_references` visits; a file using others is not pruned.
PRUNE_SAFE_EXTENSIONS = frozenset(
    {
        "KHR_texture_transform",
        "KHR_lights_punctual",
        "KHR_mesh_quantization",
        "KHR_texture_basisu",
        "KHR_draco_mesh_compression",
        "EXT_texture_webp",
        "EXT_texture_avif",
        "EXT_mesh_gpu_instancing",
    }
)


def _prune_safe(gltf: dict[str, Any]) -> bool:
    used = set(gltf.get("extensionsUsed", []))
    return all(name in PRUNE_SAFE_EXTENSIONS or name.startswith("KHR_materials_") for name in used)


def _accessor_references(gltf: dict[str, Any]) -> Iterator[tuple[dict[str, Any], str]]:
    """Every place that holds an accessor index, as (container, key)."""
    for mesh in gltf.get("meshes", []):
        for prim in mesh.get("primitives", []):
            for key in prim.get("attributes", {}):
                yield prim["attributes"], key
            if "indices" in prim:
                yield prim, "indices"
            for target in prim.get("targets", []):
                for key in target:
                    yield target, key
    for skin in gltf.get("skins", []):
        if "inverseBindMatrices" in skin:
            yield skin, "inverseBindMatrices"
    for anim in gltf.get("animations", []):
        for sampler in anim.get("samplers", []):
            yield sampler, "input"
            yield sampler, "output"
    for node in gltf.get("nodes", []):
        instancing = node.get("extensions", {}).get("EXT_mesh_gpu_instancing", {})
        for key in instancing.get("attributes", {}):
            yield instancing["attributes"], key


def _buffer_view_references(value: Any) -> Iterator[dict[str, Any]]:
    """Every dict below ``value`` with a ``bufferView`` key (accessors, images, extensions)."""
    if isinstance(value, dict):
        if isinstance(value.get("bufferView"), int):
            yield value
        for item in value.values():
            yield from _buffer_view_references(item)
    elif isinstance(value, list):
        for item in value:
            yield from _buffer_view_references(item)


def _prune(gltf: dict[str, Any], blob: bytes) -> bytes:
    """Drop unreferenced accessors and buffer views of a one-buffer document, in place."""
    used_acc = sorted({int(c[k]) for c, k in _accessor_references(gltf)})
    acc_map = {old: new for new, old in enumerate(used_acc)}
    for container, key in _accessor_references(gltf):
        container[key] = acc_map[int(container[key])]
    gltf["accessors"] = [gltf["accessors"][i] for i in used_acc]
    views = gltf.get("bufferViews", [])
    holders = [
        h for key, v in gltf.items() if key != "bufferViews" for h in _buffer_view_references(v)
    ]
    used_views = sorted({int(h["bufferView"]) for h in holders})
    view_map = {old: new for new, old in enumerate(used_views)}
    for holder in holders:
        holder["bufferView"] = view_map[int(holder["bufferView"])]
    out = bytearray()
    kept = []
    for old in used_views:
        view = dict(views[old])
        start = int(view.get("byteOffset", 0))
        out += b"\0" * ((start - len(out)) % 8)
        view["byteOffset"] = len(out)
        out += blob[start : start + int(view["byteLength"])]
        kept.append(view)
    out += b"\0" * ((-len(out)) % 4)
    gltf["bufferViews"] = kept
    gltf["buffers"][0]["byteLength"] = len(out)
    return bytes(out)


def select_animations(doc: GltfDocument, order: Sequence[int]) -> GltfDocument:
    """Return a copy of ``doc`` with only ``animations[i]`` for ``i`` in ``order``, in order.

    Parameters
    ----------
    doc : GltfDocument
    order : sequence of int
        Animation indices, each at most once.

    Returns
    -------
    GltfDocument
        The data only the dropped animations used is removed when the file has one buffer
        and no extension outside :data:`PRUNE_SAFE_EXTENSIONS` (see the module docstring).

    Raises
    ------
    GltfError
        If an index is out of range or repeated.
    """
    animations = doc.gltf.get("animations", [])
    if len(set(order)) != len(order) or not all(0 <= i < len(animations) for i in order):
        raise GltfError(
            f"animation order {list(order)} does not fit {len(animations)} animation(s)",
            path=doc.path,
            token="animations",
        )
    gltf = copy.deepcopy(doc.gltf)
    gltf["animations"] = [gltf["animations"][i] for i in order]
    if not gltf["animations"]:
        del gltf["animations"]
    buffers = list(doc.buffers)
    if len(buffers) == 1 and len(gltf.get("buffers", [])) == 1 and _prune_safe(gltf):
        buffers = [_prune(gltf, buffers[0])]
    return GltfDocument(gltf, buffers, doc.path)


def _first_key(doc: GltfDocument, sampler: dict[str, Any]) -> np.ndarray:
    """Return a sampler's value at its first key time (a cubic spline's value, not tangent)."""
    cubic = sampler.get("interpolation") == "CUBICSPLINE"
    n_keys = len(read_accessor(doc, int(sampler["input"])).reshape(-1))
    if n_keys == 0:
        raise GltfError("an animation sampler has no keys", path=doc.path, token="samplers")
    values = read_accessor(doc, int(sampler["output"])).reshape(n_keys * (3 if cubic else 1), -1)
    return np.asarray(values[1] if cubic else values[0])


def pose_at_animation_start(doc: GltfDocument, animation: int = 0) -> GltfDocument:
    """Return a copy of ``doc`` whose nodes rest where ``animations[animation]`` starts.

    Parameters
    ----------
    doc : GltfDocument
    animation : int
        The animation index.

    Returns
    -------
    GltfDocument
        Every node with a translation, rotation or scale channel in the animation gets
        that channel's first key as its rest value (a node given as ``matrix`` is turned
        into TRS first); morph ``weights`` channels set the node's ``weights``.

    Raises
    ------
    GltfError
        If there is no such animation.
    """
    animations = doc.gltf.get("animations", [])
    if not 0 <= animation < len(animations):
        raise GltfError(
            f"no animation {animation} (the file has {len(animations)})",
            path=doc.path,
            token="animations",
        )
    gltf = copy.deepcopy(doc.gltf)
    anim = gltf["animations"][animation]
    for channel in anim.get("channels", []):
        target = channel.get("target", {})
        path = target.get("path")
        if "node" not in target or path not in ("translation", "rotation", "scale", "weights"):
            continue
        node = gltf["nodes"][int(target["node"])]
        if "matrix" in node:
            matrix = node_local_matrix(node)
            del node["matrix"]
            scale = np.linalg.norm(matrix[:3, :3], axis=0)
            w, x, y, z = quaternion_from_matrix(matrix[:3, :3] / scale[None, :])
            node["translation"] = [float(v) for v in matrix[:3, 3]]
            node["rotation"] = [float(x), float(y), float(z), float(w)]
            node["scale"] = [float(v) for v in scale]
        value = _first_key(doc, anim["samplers"][int(channel["sampler"])]).reshape(-1)
        if path == "rotation":
            value = value / np.linalg.norm(value)
        node[path] = [float(v) for v in value]
    return GltfDocument(gltf, list(doc.buffers), doc.path)
