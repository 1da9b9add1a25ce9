"""Retarget a motion onto another humanoid skeleton: mapping, transfer, foot planting.

See :mod:`puppetcap.retarget.transfer` (rest-pose-aware rotation transfer and root
scaling) and :mod:`puppetcap.retarget.contacts` (foot contacts and IK). +Y is up in both
worlds; positions in metres.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppetcap.retarget.bone_map import bone_map
from puppetcap.retarget.contacts import FootContacts, detect_contacts, plant_feet
from puppetcap.retarget.transfer import (
    Transfer,
    WorldMotion,
    motion_from_world,
    transfer_rotations,
)
from puppetcap.skeleton.model import FloatArray, Motion, Skeleton


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """A retargeted motion and what was learned on the way.

    Attributes
    ----------
    motion : Motion
        On the target skeleton, at the source's frame rate.
    world : WorldMotion
        The target's world transforms (metres) that ``motion`` produces.
    contacts : FootContacts
        Source frames in which each foot is planted.
    transfer : Transfer
        The world transfer before foot planting (scale, floors, source world motion).
    source_map, target_map : dict of str to int
        Canonical joint -> joint index.
    ik_weight : ndarray, shape (n_frames, 2)
        How much of the foot-planting fix is applied to the left and right leg per frame
        (0: the legs are exactly the transferred rotations).
    """

    motion: Motion
    world: WorldMotion
    contacts: FootContacts
    transfer: Transfer
    source_map: dict[str, int]
    target_map: dict[str, int]
    ik_weight: FloatArray


def retarget(
    source: Motion,
    target: Skeleton,
    *,
    source_overrides: Mapping[str, str] | None = None,
    target_overrides: Mapping[str, str] | None = None,
    plant: bool = True,
    source_path: str | Path | None = None,
    target_path: str | Path | None = None,
    map_path: str | Path | None = None,
) -> RetargetResult:
    """Retarget ``source`` onto ``target``.

    Parameters
    ----------
    source : Motion
    target : Skeleton
    source_overrides, target_overrides : mapping of str to str, optional
        Canonical joint -> bone name entries that replace the automatic mapping.
    plant : bool
        Plant the feet where the source's are planted (contact detection + IK).
    source_path, target_path, map_path : str or Path, optional
        Files, for error messages.

    Returns
    -------
    RetargetResult

    Raises
    ------
    RetargetError
        If either skeleton cannot be mapped.
    """
    source_map = bone_map(source.skeleton, source_overrides, source=source_path, map_path=map_path)
    target_map = bone_map(target, target_overrides, source=target_path, map_path=map_path)
    transfer = transfer_rotations(source, source_map, target, target_map)
    contacts = detect_contacts(
        source.skeleton,
        transfer.source_world,
        source_map,
        transfer.source_ground,
        source.frame_time,
    )
    world = transfer.world
    ik_weight: FloatArray = np.zeros((source.n_frames, 2))
    if plant:
        world, weights = plant_feet(
            source.skeleton, target, target_map, transfer, contacts, source_map, source.frame_time
        )
        ik_weight = np.stack([weights["left"], weights["right"]], axis=1)
    motion = motion_from_world(target, world, source.frame_time, source.name)
    return RetargetResult(motion, world, contacts, transfer, source_map, target_map, ik_weight)
