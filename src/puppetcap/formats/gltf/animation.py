"""glTF animations: reading one as a :class:`~puppetcap.skeleton.Motion`, appending one.

:func:`add_animation` appends one animation (rotation per joint, translation where the
motion moves a joint away from its rest offset) to a document; every existing object,
including all buffer bytes, is kept: the old buffers are copied verbatim into the new
binary chunk and the new data goes after them. Quaternions ``(w, x, y, z)`` in memory,
``(x, y, z, w)`` in the file.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from puppetcap.formats.errors import GltfError
from puppetcap.formats.gltf.container import GltfDocument, _merge_buffers, read_accessor
from puppetcap.formats.gltf.scene import _rotation_part, node_local_matrix
from puppetcap.formats.gltf.skin import GltfSkeleton, joint_node_locals
from puppetcap.skeleton.model import FloatArray, Motion
from puppetcap.skeleton.rotations import (
    quaternion_from_matrix,
    quaternion_multiply,
    quaternion_normalize,
    quaternion_slerp,
)

#: A joint whose translation differs from its rest offset by more than this (file units)
#: in some frame gets a translation channel.
TRANSLATION_EPS = 1e-6


def add_animation(
    doc: GltfDocument, rig: GltfSkeleton, motion: Motion, name: str = "puppetcap"
) -> GltfDocument:
    """Return a copy of ``doc`` with ``motion`` added as a new animation of ``rig``'s joints.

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
    """GlTF ``translation``/``rotation`` (x, y, z, w)/``scale`` of a 4x4 node matrix."""
    rot, _ = _rotation_part(matrix[:3, :3])
    scale = np.linalg.norm(matrix[:3, :3], axis=0)
    w, x, y, z = quaternion_from_matrix(rot)
    return {
        "translation": [float(v) for v in matrix[:3, 3]],
        "rotation": [float(x), float(y), float(z), float(w)],
        "scale": [float(v) for v in scale],
    }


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
