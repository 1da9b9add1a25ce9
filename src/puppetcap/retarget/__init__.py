"""Retargeting (stage 8 of the data flow): a motion onto a user's rigged character.

:func:`retarget` maps both skeletons to a canonical humanoid
(:mod:`puppetcap.retarget.bone_map`), transfers world-space rotations relative to each
rest pose (:mod:`puppetcap.retarget.transfer`), scales the root motion and plants the
feet (:mod:`puppetcap.retarget.contacts`). :mod:`puppetcap.retarget.timewarp` re-times a
motion to a puppet track.
"""

from puppetcap.retarget.bone_map import (
    CANONICAL_JOINTS,
    REQUIRED_JOINTS,
    automatic_bone_map,
    bone_map,
    load_map_file,
)
from puppetcap.retarget.core import RetargetResult, retarget
from puppetcap.retarget.errors import RetargetError

__all__ = [
    "CANONICAL_JOINTS",
    "REQUIRED_JOINTS",
    "RetargetError",
    "RetargetResult",
    "automatic_bone_map",
    "bone_map",
    "load_map_file",
    "retarget",
]
