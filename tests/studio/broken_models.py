"""Deliberately broken character models, one of each kind the studio must refuse.

Not glTF, no skin, a second root joint, an oversize file and a texture that will not
decode; each with the words its message must hold (``studio.characters``).
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path
from typing import Any


def _glb(gltf: dict[str, Any], binary: bytes = b"") -> bytes:
    """A GLB container of a JSON document and a binary chunk."""
    text = json.dumps(gltf).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<II", len(text), 0x4E4F534A) + text
    if binary:
        chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks


def _skinned(roots: int, image: bytes | None = None) -> bytes:
    """A tiny skinned GLB: a chain of joints under ``roots`` root joints, optionally a texture."""
    nodes: list[dict[str, Any]] = [{"name": "Body", "mesh": 0, "skin": 0}]
    joints = []
    for r in range(roots):
        root = len(nodes)
        nodes.append({"name": f"Hips{r or ''}", "children": [root + 1]})
        nodes.append({"name": f"Spine{r or ''}", "translation": [0, 0.2, 0]})
        joints += [root, root + 1]
    positions = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
    binary = positions
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": len(positions)}]
    gltf: dict[str, Any] = {
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0, *[j for j in joints if nodes[j]["name"].startswith("Hips")]]}],
        "nodes": nodes,
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "skins": [{"joints": joints}],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "VEC3",
                "min": [0, 0, 0],
                "max": [1, 1, 0],
            }
        ],
    }
    if image is not None:
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(image)})
        binary += image
        gltf["images"] = [{"name": "skin", "bufferView": 1, "mimeType": "image/png"}]
        gltf["textures"] = [{"source": 0}]
    gltf["bufferViews"] = views
    gltf["buffers"] = [{"byteLength": len(binary)}]
    return _glb(gltf, binary)


def _broken_png() -> bytes:
    """A PNG signature and header followed by a corrupt image stream."""
    header = struct.pack(">IIBBBBB", 4, 4, 8, 2, 0, 0, 0)
    ihdr = (
        struct.pack(">I", 13) + b"IHDR" + header + struct.pack(">I", zlib.crc32(b"IHDR" + header))
    )
    return b"\x89PNG\r\n\x1a\n" + ihdr + b"\0\0\0\x10IDAT" + b"\xde\xad" * 8 + b"\0\0\0\0"


def broken_models(folder: Path, data_dir: Path) -> dict[str, tuple[Path, str]]:
    """One broken model of each kind and the words its message must hold."""
    folder.mkdir(parents=True, exist_ok=True)
    robot = (data_dir / "models" / "RobotExpressive.glb").read_bytes()
    cases = {
        "not-gltf.glb": (b"PK\x03\x04 this is a zip file, not a model" * 4, "not a glTF 2.0 model"),
        "no-skin.glb": (
            _glb(
                {
                    "asset": {"version": "2.0"},
                    "nodes": [{"name": "box"}],
                    "scenes": [{"nodes": [0]}],
                }
            ),
            "has no skin",
        ),
        "two-roots.glb": (_skinned(2), "2 root joints"),
        "oversize.glb": (robot + b"\0" * (33 * 2**20), "over the limit of 32 MB"),
        "bad-texture.glb": (_skinned(1, _broken_png()), "does not decode"),
    }
    out = {}
    for name, (data, words) in cases.items():
        (folder / name).write_bytes(data)
        out[name] = (folder / name, words)
    return out
