"""glTF 2.0 / GLB reading and writing: nodes, skins, meshes and animations.

The package's modules, bottom up (errors: :class:`~puppetcap.formats.errors.GltfError`):
:mod:`~puppetcap.formats.gltf.container` (GLB chunks, buffers, accessors, writing),
:mod:`~puppetcap.formats.gltf.scene` (node transforms), :mod:`~puppetcap.formats.gltf.skin`
(skins as skeletons), :mod:`~puppetcap.formats.gltf.animation` (reading and appending
animations) and :mod:`~puppetcap.formats.gltf.mesh` (meshes and textures for the preview).
Their public names are importable from this package.

What the package relies on and guarantees:

- glTF conventions: right-handed, +Y up, metres, quaternions stored ``(x, y, z, w)``; node
  matrices are column-major in the JSON. Inside puppetcap quaternions are ``(w, x, y, z)``
  and matrices act on column vectors (``v_parent = parent_from_node @ v_node``).
- :func:`skin_skeleton` turns a skin's joint hierarchy into a
  :class:`puppetcap.skeleton.Skeleton` (units and axes: :mod:`~puppetcap.formats.gltf.skin`).
- :func:`add_animation` appends one animation and keeps every existing object and byte.
- :func:`write_gltf` writes ``.glb`` or ``.gltf`` atomically (:mod:`puppetcap.io_utils`).
"""

from __future__ import annotations

from puppetcap.formats.errors import GltfError
from puppetcap.formats.gltf.animation import (
    add_animation,
    animation_names,
    find_animation,
    read_animation,
)
from puppetcap.formats.gltf.container import (
    GltfDocument,
    buffer_view_bytes,
    load_gltf,
    read_accessor,
    write_gltf,
)
from puppetcap.formats.gltf.mesh import MeshPart, load_mesh_parts, texture_image
from puppetcap.formats.gltf.scene import (
    node_local_matrix,
    node_order,
    node_parents,
    node_world_matrices,
)
from puppetcap.formats.gltf.skin import (
    GltfSkeleton,
    inverse_bind_matrices,
    joint_node_locals,
    load_gltf_skeleton,
    skin_skeleton,
)

__all__ = [
    "GltfDocument",
    "GltfError",
    "GltfSkeleton",
    "MeshPart",
    "add_animation",
    "animation_names",
    "buffer_view_bytes",
    "find_animation",
    "inverse_bind_matrices",
    "joint_node_locals",
    "load_gltf",
    "load_gltf_skeleton",
    "load_mesh_parts",
    "node_local_matrix",
    "node_order",
    "node_parents",
    "node_world_matrices",
    "read_accessor",
    "read_animation",
    "skin_skeleton",
    "texture_image",
    "write_gltf",
]
