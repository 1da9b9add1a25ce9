"""The glTF container: GLB chunks, buffers, accessors, and writing ``.glb`` / ``.gltf``.

:func:`write_gltf` writes ``.glb`` (one binary chunk) or ``.gltf`` (JSON plus a sibling
``.bin``) atomically (:mod:`puppetcap.io_utils`); every buffer is kept byte for byte.
Conventions as in :mod:`puppetcap.formats.gltf`.
"""

from __future__ import annotations

import base64
import copy
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from puppetcap.formats.errors import GltfError
from puppetcap.io_utils import atomic_write_bytes, atomic_write_text
from puppetcap.skeleton.model import FloatArray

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
        """Return the node's name, or ``node<index>`` if it has none."""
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
    """Return the bytes of one buffer view."""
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
