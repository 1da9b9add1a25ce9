"""The built-in mannequin: a skinned, shaded glTF character made from a humanoid skeleton.

The studio, the demo and a new user need a character without downloading one; this is it
(``puppetcap model mannequin -o OUT.glb``, ``puppetcap retarget ... --to mannequin``).

Conventions (glTF's, see :mod:`puppetcap.formats.gltf`): metres, +Y up, the character
faces +Z and its left is +X; quaternions ``(w, x, y, z)`` inside puppetcap and
``(x, y, z, w)`` in the file. The rest pose is a T-pose and every bone's rest rotation is
the identity, so a bone's local rotation is its rotation relative to its parent in
world-aligned axes.

The skeleton has one joint per canonical humanoid joint of
:mod:`puppetcap.retarget.bone_map` (``Hips``, ``Spine``, ``Chest``, ``Neck``, ``Head``,
``LeftShoulder``, ``LeftUpperArm``, ``LeftLowerArm``, ``LeftHand``, ``LeftUpperLeg``,
``LeftLowerLeg``, ``LeftFoot``, ``LeftToes`` and the right side), so the automatic bone
mapping finds every joint by name. Its proportions come from :data:`PROPORTIONS` (joint
positions as fractions of the standing height).

The body is built from the skeleton, segment by segment: each bone gets an ellipsoid
spanning the bone (its length is the bone's, its thickness a fraction of the height from
:data:`THICKNESS`), each ball joint a sphere, and the head, hands and feet their own
shapes; every vertex is bound to one bone (weight 1), a wooden artist's mannequin. Two
metallic-roughness materials (body and joints) and per-vertex normals give it shading.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from puppetcap.formats.gltf import GltfDocument
from puppetcap.retarget.errors import RetargetError
from puppetcap.skeleton.model import FloatArray, IntArray, Skeleton

#: The name ``--to`` accepts for the built-in character.
MANNEQUIN = "mannequin"
#: Default standing height, metres.
DEFAULT_HEIGHT_M = 1.75

#: Bone name -> (parent bone name or None, canonical joint of bone_map).
BONES: dict[str, tuple[str | None, str]] = {
    "Hips": (None, "hips"),
    "Spine": ("Hips", "spine"),
    "Chest": ("Spine", "chest"),
    "Neck": ("Chest", "neck"),
    "Head": ("Neck", "head"),
    **{
        f"{side.title()}{part}": (
            f"{side.title()}{parent}" if parent else default_parent,
            f"{side}_{canonical}",
        )
        for side in ("left", "right")
        for part, parent, default_parent, canonical in (
            ("Shoulder", "", "Chest", "shoulder"),
            ("UpperArm", "Shoulder", "", "upper_arm"),
            ("LowerArm", "UpperArm", "", "lower_arm"),
            ("Hand", "LowerArm", "", "hand"),
            ("UpperLeg", "", "Hips", "upper_leg"),
            ("LowerLeg", "UpperLeg", "", "lower_leg"),
            ("Foot", "LowerLeg", "", "foot"),
            ("Toes", "Foot", "", "toes"),
        )
    },
}

#: Rest positions of the joints (and the ends of the leaf bones) in the world, as
#: fractions of the standing height; the left side (+X), the right is its mirror image.
#: Roughly the proportions of an adult (hips at 0.53 of the height, arms spanning the
#: height, T-pose).
PROPORTIONS: dict[str, tuple[float, float, float]] = {
    "Hips": (0.0, 0.53, 0.0),
    "Spine": (0.0, 0.59, 0.0),
    "Chest": (0.0, 0.70, 0.0),
    "Neck": (0.0, 0.835, 0.0),
    "Head": (0.0, 0.885, 0.0),
    "HeadEnd": (0.0, 1.0, 0.0),
    "LeftShoulder": (0.02, 0.81, 0.0),
    "LeftUpperArm": (0.11, 0.81, 0.0),
    "LeftLowerArm": (0.27, 0.81, 0.0),
    "LeftHand": (0.42, 0.81, 0.0),
    "LeftHandEnd": (0.52, 0.81, 0.0),
    "LeftUpperLeg": (0.055, 0.50, 0.0),
    "LeftLowerLeg": (0.055, 0.28, 0.0),
    "LeftFoot": (0.055, 0.045, 0.0),
    "LeftToes": (0.055, 0.016, 0.085),
    "LeftToesEnd": (0.055, 0.016, 0.125),
}

#: Half-thickness of each bone's shape, as a fraction of the height: (x or across, z or
#: front-to-back) radii of the ellipsoid around the bone.
THICKNESS: dict[str, tuple[float, float]] = {
    "Hips": (0.095, 0.07),
    "Spine": (0.085, 0.06),
    "Chest": (0.105, 0.065),
    "Neck": (0.026, 0.026),
    "Head": (0.052, 0.062),
    "Shoulder": (0.028, 0.028),
    "UpperArm": (0.032, 0.032),
    "LowerArm": (0.026, 0.026),
    "Hand": (0.028, 0.012),
    "UpperLeg": (0.048, 0.048),
    "LowerLeg": (0.036, 0.036),
    "Foot": (0.028, 0.022),
    "Toes": (0.026, 0.014),
}
#: Radius of the ball joints' spheres, as a fraction of the height.
JOINT_RADIUS: dict[str, float] = {
    "UpperArm": 0.03,
    "LowerArm": 0.026,
    "Hand": 0.021,
    "UpperLeg": 0.043,
    "LowerLeg": 0.035,
    "Foot": 0.027,
    "Neck": 0.028,
}
#: Base colours (linear RGB) of the two materials.
BODY_COLOUR = (0.72, 0.52, 0.32)
JOINT_COLOUR = (0.16, 0.17, 0.2)


@dataclass(frozen=True, eq=False)
class MannequinSkeleton:
    """The mannequin's joints at rest.

    Attributes
    ----------
    skeleton : Skeleton
        Joints in :data:`BONES` order, metres, identity rest rotations.
    ends : dict of str to ndarray, shape (3,), metres
        World rest positions of the leaf bones' ends (``HeadEnd``, ``LeftHandEnd``, ...).
    height : float, metres
    """

    skeleton: Skeleton
    ends: dict[str, FloatArray]
    height: float

    def world_positions(self) -> FloatArray:
        """World rest position of every joint, shape (n_joints, 3), metres."""
        skel = self.skeleton
        out = np.zeros((skel.n_joints, 3))
        for j in range(skel.n_joints):
            p = int(skel.parents[j])
            out[j] = skel.offsets[j] + (out[p] if p >= 0 else 0.0)
        return out


def _mirror(name: str) -> str:
    return name.replace("Left", "Right")


def _skeleton_from_points(points: dict[str, FloatArray], height: float) -> MannequinSkeleton:
    names = tuple(BONES)
    index = {name: j for j, name in enumerate(names)}
    parents = np.array(
        [index[p] if (p := BONES[n][0]) is not None else -1 for n in names], dtype=np.int64
    )
    offsets = np.zeros((len(names), 3))
    for j, name in enumerate(names):
        parent = BONES[name][0]
        offsets[j] = points[name] - (points[parent] if parent is not None else 0.0)
    rest = np.tile([1.0, 0.0, 0.0, 0.0], (len(names), 1))
    ends = {name: points[name] for name in points if name.endswith("End")}
    end_sites = {
        index[name[: -len("End")]]: points[name] - points[name[: -len("End")]] for name in ends
    }
    skeleton = Skeleton(names, parents, offsets, rest, end_sites, 1.0)
    return MannequinSkeleton(skeleton, ends, height)


def _full_points(fractions: dict[str, tuple[float, float, float]], height: float) -> dict:
    points: dict[str, FloatArray] = {}
    for name, xyz in fractions.items():
        p = np.array(xyz, dtype=np.float64) * height
        points[name] = p
        if name.startswith("Left"):
            points[_mirror(name)] = p * np.array([-1.0, 1.0, 1.0])
    return points


def mannequin_skeleton(height: float = DEFAULT_HEIGHT_M) -> MannequinSkeleton:
    """Return the mannequin's skeleton with the :data:`PROPORTIONS` of a person ``height`` tall.

    Parameters
    ----------
    height : float, metres
        Standing height (> 0).

    Raises
    ------
    RetargetError
        If ``height`` is not positive.
    """
    if not np.isfinite(height) or height <= 0:
        raise RetargetError(f"mannequin height must be positive, got {height}", token="height")
    return _skeleton_from_points(_full_points(PROPORTIONS, height), float(height))


# --- geometry -----------------------------------------------------------------------------


def _frame_along(direction: FloatArray, across: FloatArray) -> FloatArray:
    """Rotation (3, 3) whose y column is ``direction`` and x column is near ``across``."""
    y = direction / np.linalg.norm(direction)
    x = across - (across @ y) * y
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(y, np.array([0.0, 0.0, 1.0]))
        if np.linalg.norm(x) < 1e-6:
            x = np.cross(y, np.array([1.0, 0.0, 0.0]))
    x = x / np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _unit_sphere(rings: int, sectors: int) -> tuple[FloatArray, IntArray]:
    """Make a UV sphere of radius 1: vertices (n, 3), counter-clockwise triangles (m, 3)."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, sectors + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    vertices = np.stack([np.sin(t) * np.cos(p), np.cos(t), -np.sin(t) * np.sin(p)], axis=-1)
    vertices = vertices.reshape(-1, 3)
    faces = []
    width = sectors + 1
    for r in range(rings):
        for s in range(sectors):
            a, b = r * width + s, r * width + s + 1
            c, d = (r + 1) * width + s, (r + 1) * width + s + 1
            if r > 0:
                faces.append((a, c, b))
            if r < rings - 1:
                faces.append((b, c, d))
    return vertices, np.array(faces, dtype=np.int64)


_SPHERE = _unit_sphere(12, 20)


@dataclass
class _Part:
    positions: FloatArray
    normals: FloatArray
    triangles: IntArray
    joint: int
    material: int


def _ellipsoid(
    centre: FloatArray, rotation: FloatArray, radii: FloatArray, joint: int, material: int
) -> _Part:
    """Make an ellipsoid with semi-axes ``radii`` along ``rotation``'s columns."""
    unit, faces = _SPHERE
    positions = centre + (unit * radii) @ rotation.T
    normals = (unit / radii) @ rotation.T
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return _Part(positions, normals, faces.copy(), joint, material)


def _bone_parts(man: MannequinSkeleton) -> list[_Part]:
    skel = man.skeleton
    world = man.world_positions()
    h = man.height
    index = {name: j for j, name in enumerate(skel.names)}
    x_axis = np.array([1.0, 0.0, 0.0])
    z_axis = np.array([0.0, 0.0, 1.0])
    parts: list[_Part] = []

    def end_of(name: str) -> FloatArray:
        if f"{name}End" in man.ends:
            return man.ends[f"{name}End"]
        children = [c for c, (p, _) in BONES.items() if p == name]
        if name == "Hips":
            return world[index["Spine"]]
        if name == "Chest":
            return world[index["Neck"]]
        return world[index[children[0]]]

    for name, j in index.items():
        kind = name.replace("Left", "").replace("Right", "")
        start, end = world[j], end_of(name)
        radii_xz = np.array(THICKNESS[kind]) * h
        if kind == "Hips":
            centre = np.array([0.0, world[j][1] - 0.01 * h, 0.0])
            rotation = np.eye(3)
            radii = np.array([radii_xz[0], 0.055 * h, radii_xz[1]])
        elif kind in ("Foot", "Toes"):
            centre = 0.5 * (start + end)
            direction = end - start
            rotation = _frame_along(direction, x_axis)
            half = 0.5 * float(np.linalg.norm(direction)) + 0.01 * h
            radii = np.array([radii_xz[0], half, radii_xz[1]])
        elif kind == "Head":
            centre = start + 0.45 * (end - start) + np.array([0.0, 0.0, 0.006 * h])
            rotation = np.eye(3)
            radii = np.array([radii_xz[0], 0.6 * float(np.linalg.norm(end - start)), radii_xz[1]])
        else:
            direction = end - start
            length = float(np.linalg.norm(direction))
            across = z_axis if abs(direction[1]) < 0.5 * length else x_axis
            rotation = _frame_along(direction, across)
            centre = 0.5 * (start + end)
            overlap = 0.08 * length if kind in ("Spine", "Chest", "Neck") else 0.0
            radii = np.array([radii_xz[0], 0.5 * length + overlap, radii_xz[1]])
            if kind in ("UpperArm", "LowerArm", "UpperLeg", "LowerLeg", "Shoulder"):
                radii = np.array([radii_xz[0], 0.5 * length, radii_xz[1]])
                if across is z_axis:
                    radii = radii[[2, 1, 0]]
        parts.append(_ellipsoid(centre, rotation, radii, j, 0))
        if kind in JOINT_RADIUS:
            r = JOINT_RADIUS[kind] * h
            parts.append(_ellipsoid(start, np.eye(3), np.array([r, r, r]), j, 1))
    return parts


# --- the glTF document --------------------------------------------------------------------


class _Blob:
    """The binary chunk and its buffer views / accessors."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def add(
        self,
        values: np.ndarray,
        component: int,
        kind: str,
        target: int | None = None,
        bounds: bool = False,
    ) -> int:
        self.data += b"\0" * ((-len(self.data)) % 4)
        raw = np.ascontiguousarray(values).tobytes()
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.data += raw
        accessor: dict[str, Any] = {
            "bufferView": len(self.views) - 1,
            "componentType": component,
            "count": int(values.shape[0]),
            "type": kind,
        }
        if bounds:
            flat = np.asarray(values, dtype=np.float64).reshape(values.shape[0], -1)
            accessor["min"] = [float(v) for v in flat.min(axis=0)]
            accessor["max"] = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1


_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def mannequin_document(
    man: MannequinSkeleton | None = None, path: str | Path = "mannequin.glb"
) -> GltfDocument:
    """Build the mannequin as a glTF document (one skinned mesh, one skin, no animation).

    Parameters
    ----------
    man : MannequinSkeleton, optional
        Default: :func:`mannequin_skeleton` at :data:`DEFAULT_HEIGHT_M`.
    path : str or Path
        Recorded as the document's path (for messages); nothing is read or written.

    Returns
    -------
    GltfDocument
        Write it with :func:`puppetcap.formats.gltf.write_gltf`.
    """
    man = mannequin_skeleton() if man is None else man
    skel = man.skeleton
    world = man.world_positions()
    parts = _bone_parts(man)
    blob = _Blob()
    primitives = []
    for material in (0, 1):
        chosen = [p for p in parts if p.material == material]
        positions = np.concatenate([p.positions for p in chosen]).astype(np.float32)
        normals = np.concatenate([p.normals for p in chosen]).astype(np.float32)
        starts = np.cumsum([0] + [len(p.positions) for p in chosen[:-1]])
        triangles = np.concatenate(
            [p.triangles + s for p, s in zip(chosen, starts, strict=True)]
        ).astype(np.uint32)
        joints = np.zeros((len(positions), 4), dtype=np.uint16)
        joints[:, 0] = np.concatenate([np.full(len(p.positions), p.joint) for p in chosen])
        weights = np.zeros((len(positions), 4), dtype=np.float32)
        weights[:, 0] = 1.0
        attributes = {
            "POSITION": blob.add(positions, _FLOAT, "VEC3", _ARRAY_BUFFER, bounds=True),
            "NORMAL": blob.add(normals, _FLOAT, "VEC3", _ARRAY_BUFFER),
            "JOINTS_0": blob.add(joints, _USHORT, "VEC4", _ARRAY_BUFFER),
            "WEIGHTS_0": blob.add(weights, _FLOAT, "VEC4", _ARRAY_BUFFER),
        }
        indices = blob.add(triangles.reshape(-1), _UINT, "SCALAR", _ELEMENT_ARRAY_BUFFER)
        primitives.append(
            {"attributes": attributes, "indices": indices, "material": material, "mode": 4}
        )
    # inverse bind matrices: the joints' world frames are pure translations at rest
    inverse_bind = np.tile(np.eye(4), (skel.n_joints, 1, 1))
    inverse_bind[:, :3, 3] = -world
    ibm = blob.add(
        np.ascontiguousarray(np.transpose(inverse_bind, (0, 2, 1)))
        .reshape(-1, 16)
        .astype(np.float32),
        _FLOAT,
        "MAT4",
    )
    nodes: list[dict[str, Any]] = []
    for j, name in enumerate(skel.names):
        node: dict[str, Any] = {"name": name, "translation": [float(v) for v in skel.offsets[j]]}
        children = skel.children(j)
        if children:
            node["children"] = children
        nodes.append(node)
    mesh_node = len(nodes)
    nodes.append({"name": "MannequinBody", "mesh": 0, "skin": 0})
    materials = [
        {
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [*colour, 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": roughness,
            },
        }
        for name, colour, roughness in (
            ("MannequinBody", BODY_COLOUR, 0.55),
            ("MannequinJoints", JOINT_COLOUR, 0.4),
        )
    ]
    blob.data += b"\0" * ((-len(blob.data)) % 4)
    gltf: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "puppetcap mannequin"},
        "scene": 0,
        "scenes": [{"name": "Mannequin", "nodes": [0, mesh_node]}],
        "nodes": nodes,
        "meshes": [{"name": "MannequinBody", "primitives": primitives}],
        "materials": materials,
        "skins": [
            {
                "name": "MannequinSkin",
                "joints": list(range(skel.n_joints)),
                "skeleton": 0,
                "inverseBindMatrices": ibm,
            }
        ],
        "accessors": blob.accessors,
        "bufferViews": blob.views,
        "buffers": [{"byteLength": len(blob.data)}],
    }
    return GltfDocument(gltf, [bytes(blob.data)], Path(path))
