"""Retargeting (stage 8 of the data flow): a motion onto a user's rigged character.

:func:`retarget` maps both skeletons to a canonical humanoid
(:mod:`puppetcap.retarget.bone_map`), transfers world-space rotations relative to each
rest pose (:mod:`puppetcap.retarget.transfer`), scales the root motion and plants the
feet (:mod:`puppetcap.retarget.contacts`). :mod:`puppetcap.retarget.timewarp` re-times a
motion to a puppet track.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.lazy import lazy_attributes

if TYPE_CHECKING:
    from puppetcap.retarget.bone_map import (
        CANONICAL_JOINTS,
        REQUIRED_JOINTS,
        automatic_bone_map,
        bone_map,
        load_map_file,
    )
    from puppetcap.retarget.core import RetargetResult, retarget
    from puppetcap.retarget.errors import RetargetError

#: Module of each public name, imported on first use (importing a submodule stays cheap).
_HOMES = {
    "CANONICAL_JOINTS": "puppetcap.retarget.bone_map",
    "REQUIRED_JOINTS": "puppetcap.retarget.bone_map",
    "automatic_bone_map": "puppetcap.retarget.bone_map",
    "bone_map": "puppetcap.retarget.bone_map",
    "load_map_file": "puppetcap.retarget.bone_map",
    "RetargetResult": "puppetcap.retarget.core",
    "retarget": "puppetcap.retarget.core",
    "RetargetError": "puppetcap.retarget.errors",
}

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


__getattr__ = lazy_attributes(__name__, _HOMES)
