"""The in-memory motion model shared by every stage.

A :class:`Skeleton` is a joint tree; a :class:`Motion` is a skeleton plus per-frame local
joint transforms. Conventions:

- Joints are topologically sorted: ``parents[j] < j``; the root has parent ``-1``
  (exactly one root, index 0).
- Lengths are in the file's units; ``metres_per_unit`` converts to metres.
- Joint ``j``'s frame relative to its parent's frame at frame ``f`` is
  ``parent_from_joint = (R, t)`` with
  ``R = rest_rotations[j] * local_rotations[f, j]`` (quaternion product) and
  ``t = local_translations[f, j]`` (in the parent's frame). For the root the parent frame
  is the world. ``offsets[j]`` is the rest translation; motions whose file has no
  position channels for a joint carry ``local_translations[:, j] == offsets[j]``.
- ``rest_rotations`` are identity for BVH; for ASF they hold each bone's ``axis``
  frame relative to its parent's.
- Quaternions are ``(w, x, y, z)``; the frame time is in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from puppetcap.skeleton.errors import SkeletonError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy at rest.

    Attributes
    ----------
    names : tuple of str
        Joint names, unique.
    parents : ndarray, shape (n_joints,), int
        Parent index per joint, ``-1`` for the root; ``parents[j] < j``.
    offsets : ndarray, shape (n_joints, 3), file units
        Rest translation of each joint in its parent's frame.
    rest_rotations : ndarray, shape (n_joints, 4), quaternion (w, x, y, z)
        Rest rotation ``parent_from_joint`` of each joint (identity for BVH).
    end_sites : dict of int to ndarray, shape (3,), file units
        Offsets of end effectors ("End Site" in BVH) from the joint they hang on.
    metres_per_unit : float
        Multiply file units by this to get metres.
    """

    names: tuple[str, ...]
    parents: IntArray
    offsets: FloatArray
    rest_rotations: FloatArray
    end_sites: dict[int, FloatArray] = field(default_factory=dict)
    metres_per_unit: float = 1.0

    def __post_init__(self) -> None:
        """Check the fields' shapes and values (an error naming the field otherwise)."""
        n = len(self.names)
        if len(set(self.names)) != n:
            raise SkeletonError("joint names must be unique")
        if self.parents.shape != (n,) or self.offsets.shape != (n, 3):
            raise SkeletonError("parents must have shape (n,) and offsets (n, 3)")
        if self.rest_rotations.shape != (n, 4):
            raise SkeletonError("rest_rotations must have shape (n, 4)")
        if n and self.parents[0] != -1:
            raise SkeletonError("joint 0 must be the root (parent -1)")
        if n > 1 and np.any(self.parents[1:] >= np.arange(1, n)):
            raise SkeletonError("joints must be topologically sorted (parents[j] < j)")
        if n > 1 and np.any(self.parents[1:] < 0):
            raise SkeletonError("only joint 0 may be a root")

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``.

        Raises
        ------
        KeyError
            If there is no such joint.
        """
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r}") from None

    def children(self, joint: int) -> list[int]:
        """Return the indices of the direct children of ``joint``."""
        return [int(c) for c in np.flatnonzero(self.parents == joint)]

    def chain_to_root(self, joint: int) -> list[int]:
        """``joint`` and its ancestors, ending at the root."""
        chain = [joint]
        while self.parents[chain[-1]] >= 0:
            chain.append(int(self.parents[chain[-1]]))
        return chain


@dataclass(eq=False)
class Motion:
    """A skeleton animated over frames.

    Attributes
    ----------
    skeleton : Skeleton
    local_rotations : ndarray, shape (n_frames, n_joints, 4), quaternion (w, x, y, z)
        Animated rotation of each joint, applied after its rest rotation.
    local_translations : ndarray, shape (n_frames, n_joints, 3), file units
        Translation of each joint in its parent's frame (the root's is its world position).
    frame_time : float, seconds
    name : str
        A label, usually the file stem.
    """

    skeleton: Skeleton
    local_rotations: FloatArray
    local_translations: FloatArray
    frame_time: float
    name: str = ""

    def __post_init__(self) -> None:
        """Check the fields' shapes and values (an error naming the field otherwise)."""
        n_j = self.skeleton.n_joints
        if self.local_rotations.ndim != 3 or self.local_rotations.shape[1:] != (n_j, 4):
            raise SkeletonError(
                f"local_rotations must have shape (n_frames, {n_j}, 4), "
                f"got {self.local_rotations.shape}"
            )
        if self.local_translations.shape != self.local_rotations.shape[:2] + (3,):
            raise SkeletonError(
                "local_translations must have shape (n_frames, n_joints, 3), "
                f"got {self.local_translations.shape}"
            )
        if not self.frame_time > 0:
            raise SkeletonError(f"frame_time must be positive, got {self.frame_time}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.local_rotations.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second."""
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Duration in seconds, ``n_frames * frame_time``."""
        return self.n_frames * self.frame_time

    @property
    def root_translation(self) -> FloatArray:
        """World position of the root per frame, shape (n_frames, 3), file units."""
        return self.local_translations[:, 0, :]

    def slice_frames(self, start: int, stop: int | None = None) -> Motion:
        """Return a copy holding frames ``start:stop``."""
        return Motion(
            self.skeleton,
            self.local_rotations[start:stop].copy(),
            self.local_translations[start:stop].copy(),
            self.frame_time,
            self.name,
        )


def rest_motion(skeleton: Skeleton, n_frames: int = 1, frame_time: float = 1 / 30) -> Motion:
    """Return a motion holding the skeleton's rest pose for ``n_frames`` frames."""
    rot = np.zeros((n_frames, skeleton.n_joints, 4))
    rot[..., 0] = 1.0
    trans = np.broadcast_to(skeleton.offsets, (n_frames, skeleton.n_joints, 3)).copy()
    return Motion(skeleton, rot, trans, frame_time, "rest")
