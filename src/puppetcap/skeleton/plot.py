"""Plots of joint trajectories: height over time and a top view of the ground plane.

World frame: the motion file's axes, converted to metres with
``Motion.skeleton.metres_per_unit``; ``up_axis`` names the vertical axis (Y for BVH and
CMU ASF/AMC). Uses matplotlib's object API (no pyplot state), so it is safe in any
process; the PNG is written atomically.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from puppetcap.io_utils import atomic_path
from puppetcap.skeleton.errors import SkeletonError
from puppetcap.skeleton.kinematics import forward_kinematics
from puppetcap.skeleton.model import Motion, Skeleton

__all__ = ["default_plot_joints", "plot_trajectories"]

_EXTREMITY = re.compile(r"head|hand|foot", re.IGNORECASE)
_NOT_EXTREMITY = re.compile(r"index|finger|thumb|end|site|top", re.IGNORECASE)
_AXES = "XYZ"


def default_plot_joints(skeleton: Skeleton) -> list[int]:
    """Return the root plus the head, hands and feet, found by name.

    Names containing ``head``, ``hand`` or ``foot`` (any case) count, unless they also
    contain ``index``, ``finger``, ``thumb``, ``end``, ``site`` or ``top`` (CMU's
    ``LeftHandIndex1``, ...).

    Parameters
    ----------
    skeleton : Skeleton

    Returns
    -------
    list of int
        Joint indices, the root first.
    """
    chosen = [0]
    for j, name in enumerate(skeleton.names):
        if j and _EXTREMITY.search(name) and not _NOT_EXTREMITY.search(name):
            chosen.append(j)
    return chosen


def plot_trajectories(
    motion: Motion,
    path: str | Path,
    joints: Sequence[int] | None = None,
    up_axis: int = 1,
    title: str | None = None,
) -> Path:
    """Write a PNG of joint trajectories: height over time and a top view.

    Parameters
    ----------
    motion : Motion
    path : str or Path
        The PNG to write (atomically; its folder is created).
    joints : sequence of int, optional
        Joints to draw; default :func:`default_plot_joints`.
    up_axis : {0, 1, 2}
        The vertical axis of the motion's world frame (1 = Y).
    title : str, optional
        Default: the motion's name, frame count and rate.

    Returns
    -------
    Path
        ``path``.
    """
    if up_axis not in (0, 1, 2):
        raise SkeletonError(f"up_axis must be 0, 1 or 2, got {up_axis}")
    skeleton = motion.skeleton
    chosen = list(default_plot_joints(skeleton) if joints is None else joints)
    for j in chosen:
        if not 0 <= j < skeleton.n_joints:
            raise SkeletonError(f"joint index {j} out of range 0..{skeleton.n_joints - 1}")
    world_positions_m = forward_kinematics(motion).positions * skeleton.metres_per_unit
    time_s = np.arange(motion.n_frames) * motion.frame_time
    # Ground-plane axes, right-handed seen from above: for Y up, X to the right and Z down
    # the page, so the plot shows the floor as seen from above.
    ground = [a for a in range(3) if a != up_axis]

    figure = Figure(figsize=(11, 4.8), dpi=100, layout="constrained")
    FigureCanvasAgg(figure)
    height_ax, top_ax = figure.subplots(1, 2, width_ratios=[1.4, 1])
    colours = [f"C{i % 10}" for i in range(len(chosen))]
    for colour, j in zip(colours, chosen, strict=True):
        track = world_positions_m[:, j]
        height_ax.plot(time_s, track[:, up_axis], color=colour, lw=1.2, label=skeleton.names[j])
        top_ax.plot(track[:, ground[0]], track[:, ground[1]], color=colour, lw=1.0)
        if motion.n_frames:
            top_ax.plot(*track[0, ground], "o", color=colour, ms=4)
            top_ax.plot(*track[-1, ground], "s", color=colour, ms=4)
    height_ax.set_xlabel("time (s)")
    height_ax.set_ylabel(f"height, {_AXES[up_axis]} (m)")
    height_ax.grid(True, alpha=0.3)
    height_ax.legend(fontsize=8, loc="best")
    top_ax.set_xlabel(f"{_AXES[ground[0]]} (m)")
    top_ax.set_ylabel(f"{_AXES[ground[1]]} (m)")
    top_ax.set_title("top view (o start, \u25a0 end)", fontsize=10)
    top_ax.set_aspect("equal", adjustable="datalim")
    top_ax.grid(True, alpha=0.3)
    if up_axis == 1:
        top_ax.invert_yaxis()
    if title is None:
        title = f"{motion.name or 'motion'}: {motion.n_frames} frames at {motion.fps:.4g} fps"
    figure.suptitle(title)
    target = Path(path)
    with atomic_path(target) as tmp:
        figure.savefig(tmp, format="png")
    return target
