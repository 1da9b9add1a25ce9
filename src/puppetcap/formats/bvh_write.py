"""Writing BVH: a :class:`~puppetcap.skeleton.Motion` as a BVH hierarchy and frames.

:func:`bvh_from_motion` chooses each joint's channels and Euler order, :func:`format_bvh`
prints a :class:`~puppetcap.formats.bvh.BvhFile` (shortest round-tripping numbers, or a
fixed precision) and :func:`write_bvh` writes it atomically. Angles in the file are
degrees, positions file units, as :mod:`puppetcap.formats.bvh` reads them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from puppetcap.formats.bvh import POSITION_CHANNELS, BvhFile, BvhJoint
from puppetcap.io_utils import atomic_write_text
from puppetcap.skeleton.model import FloatArray, Motion, Skeleton
from puppetcap.skeleton.rotations import (
    euler_from_quaternion,
    quaternion_multiply,
)


def bvh_from_motion(
    motion: Motion,
    rotation_orders: str | Sequence[str] | Mapping[str, str] = "ZYX",
    position_channels: str = "auto",
    tolerance: float = 1e-9,
) -> BvhFile:
    """Express a :class:`Motion` as BVH channels.

    Rest rotations (ASF axes) are folded into the BVH joint rotations, so world positions
    and orientations of the joints are unchanged. Euler angles of each channel are
    unwrapped over frames (no 360 degree jumps), which does not change the rotations.

    Parameters
    ----------
    motion : Motion
    rotation_orders : str, sequence of str or mapping of str to str
        Euler order per joint: one order for all joints (``"ZYX"``, the CMU BVH order),
        one per joint, or a mapping from joint name to order (joints not in it: ``"ZYX"``).
    position_channels : {"auto", "root", "all"}
        Which joints get ``Xposition Yposition Zposition`` channels: the root only,
        every joint, or (``"auto"``) the root and every joint whose translation departs
        from its offset by more than ``tolerance`` file units in some frame.
    tolerance : float, file units

    Returns
    -------
    BvhFile
        ``OFFSET`` values are the skeleton's offsets; channel values in degrees and the
        motion's file units.

    Raises
    ------
    ValueError
        If an order is not a permutation of ``XYZ`` or ``position_channels`` is unknown.
    """
    skeleton = motion.skeleton
    n_j = skeleton.n_joints
    orders = _orders_per_joint(skeleton, rotation_orders)
    if position_channels not in ("auto", "root", "all"):
        raise ValueError(f"position_channels must be auto, root or all, got {position_channels!r}")
    bvh_rotations = quaternion_multiply(skeleton.rest_rotations[None], motion.local_rotations)
    joints: list[BvhJoint] = []
    blocks: list[FloatArray] = []
    for j in range(n_j):
        translation = motion.local_translations[:, j]
        has_position = (
            j == 0
            or position_channels == "all"
            or (
                position_channels == "auto"
                and bool(np.any(np.abs(translation - skeleton.offsets[j]) > tolerance))
            )
        )
        channels: tuple[str, ...] = tuple(f"{axis}rotation" for axis in orders[j])
        angles_deg = np.rad2deg(euler_from_quaternion(bvh_rotations[:, j], orders[j]))
        angles_deg = np.unwrap(angles_deg, period=360.0, axis=0) if len(angles_deg) else angles_deg
        block = angles_deg
        if has_position:
            channels = POSITION_CHANNELS + channels
            block = np.concatenate([translation, angles_deg], axis=1)
        end_site = skeleton.end_sites.get(j)
        joints.append(
            BvhJoint(
                skeleton.names[j],
                int(skeleton.parents[j]),
                skeleton.offsets[j].copy(),
                channels,
                None if end_site is None else np.asarray(end_site, dtype=np.float64).copy(),
            )
        )
        blocks.append(block)
    values = np.concatenate(blocks, axis=1) if blocks else np.zeros((motion.n_frames, 0))
    return BvhFile(tuple(joints), motion.frame_time, values)


def _orders_per_joint(
    skeleton: Skeleton, rotation_orders: str | Sequence[str] | Mapping[str, str]
) -> list[str]:
    from puppetcap.skeleton.rotations import check_euler_order

    n = skeleton.n_joints
    if isinstance(rotation_orders, str):
        orders = [rotation_orders] * n
    elif isinstance(rotation_orders, Mapping):
        unknown = set(rotation_orders) - set(skeleton.names)
        if unknown:
            raise ValueError(f"rotation_orders names unknown joints: {sorted(unknown)}")
        orders = [rotation_orders.get(name, "ZYX") for name in skeleton.names]
    else:
        orders = list(rotation_orders)
        if len(orders) != n:
            raise ValueError(f"rotation_orders needs {n} orders, got {len(orders)}")
    for order in orders:
        check_euler_order(order)
    return [order.upper() for order in orders]


def _format_number(value: float) -> str:
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def format_bvh(bvh: BvhFile, precision: int | None = None) -> str:
    """Return the BVH text of ``bvh`` (see :func:`write_bvh`)."""
    out: list[str] = ["HIERARCHY"]
    children: dict[int, list[int]] = {}
    for i, joint in enumerate(bvh.joints):
        children.setdefault(joint.parent, []).append(i)

    def offset_text(offset: FloatArray) -> str:
        return " ".join(_format_number(float(v)) for v in offset)

    # Iterative depth-first walk: ("open", joint) writes the header, ("close", joint)
    # writes the End Site and the closing brace. The MOTION columns follow the order in
    # which the walk opens the joints, which is the order a reader assigns them.
    work: list[tuple[str, int]] = [("open", i) for i in reversed(children.get(-1, []))]
    depth: dict[int, int] = {}
    written: list[int] = []
    while work:
        action, i = work.pop()
        joint = bvh.joints[i]
        level = 0 if joint.parent < 0 else depth[joint.parent] + 1
        pad = "\t" * level
        if action == "open":
            depth[i] = level
            written.append(i)
            keyword = "ROOT" if joint.parent < 0 else "JOINT"
            out.append(f"{pad}{keyword} {joint.name}")
            out.append(f"{pad}{{")
            out.append(f"{pad}\tOFFSET {offset_text(joint.offset)}")
            out.append(f"{pad}\tCHANNELS {len(joint.channels)} {' '.join(joint.channels)}".rstrip())
            work.append(("close", i))
            work.extend(("open", c) for c in reversed(children.get(i, [])))
        else:
            if joint.end_site is not None:
                out.append(f"{pad}\tEnd Site")
                out.append(f"{pad}\t{{")
                out.append(f"{pad}\t\tOFFSET {offset_text(joint.end_site)}")
                out.append(f"{pad}\t}}")
            out.append(f"{pad}}}")
    out.append("MOTION")
    out.append(f"Frames: {bvh.n_frames}")
    out.append(f"Frame Time: {_format_number(float(bvh.frame_time))}")
    values = bvh.values
    if written != sorted(written):
        columns = [np.arange(bvh.columns(j).start, bvh.columns(j).stop) for j in written]
        values = values[:, np.concatenate(columns)] if columns else values
    rows = values.tolist()
    if precision is None:
        # Python's float repr is the shortest text that reads back as the same float64;
        # the list repr applies it in C, far faster than a call per value.
        if rows and bvh.n_channels:
            body = repr(rows)[2:-2].replace("], [", "\n").replace(", ", " ")
            out.append(body)
        else:
            out.extend("" for _ in rows)
    else:
        if precision < 0:
            raise ValueError(f"precision must be >= 0, got {precision}")
        template = " ".join([f"%.{precision}f"] * bvh.n_channels)
        out.extend(template % tuple(row) for row in rows)
    return "\n".join(out) + "\n"


def write_bvh(path: str | Path, data: BvhFile | Motion, precision: int | None = None) -> None:
    """Write a BVH file atomically (temporary name, then rename).

    Parameters
    ----------
    path : str or Path
    data : BvhFile or Motion
        A Motion is converted with :func:`bvh_from_motion` defaults.
    precision : int, optional
        Decimal places for channel values. ``None`` (default) writes each value in the
        shortest form that reads back as the same float64, so ``read_bvh`` of the
        written file gives bit-identical values. With ``precision=n`` values read back
        as ``float(f"{v:.{n}f}")`` exactly, and writing those again changes nothing.
        ``OFFSET`` and ``Frame Time`` always use the exact shortest form.
    """
    bvh = bvh_from_motion(data) if isinstance(data, Motion) else data
    atomic_write_text(path, format_bvh(bvh, precision))
