"""Draw a rig: bones, joints and markers in a front and a side view (matplotlib, Agg).

Conventions: see :mod:`puppetcap.rig.model` (metres; humanoids: x left, y up, z forward).
The front view looks at the puppet from the camera side (its left on the right).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from puppetcap.io_utils import atomic_path
from puppetcap.rig.kinematics import rest_pose, segment_points
from puppetcap.rig.model import Rig


def plot_rig(rig: Rig, path: str | Path, world_from_segment: ArrayLike | None = None) -> None:
    """Write a PNG of ``rig`` posed by ``world_from_segment`` (default: the rest pose).

    Parameters
    ----------
    rig : Rig
    path : str or Path
        Output ``.png`` (written atomically).
    world_from_segment : array_like, shape (n_segments, 4, 4), metres, optional
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    poses = rest_pose(rig) if world_from_segment is None else np.asarray(world_from_segment)
    joints, ends = segment_points(rig, poses)
    markers = poses[rig.marker_segments] @ rig.all_segment_from_marker
    fig, axes = plt.subplots(1, 2, figsize=(9, 5), gridspec_kw={"width_ratios": (2, 1)})
    for ax, (h, sign, label) in zip(
        axes, ((0, 1.0, "x (left)"), (2, 1.0, "z (forward)")), strict=True
    ):
        for s, seg in enumerate(rig.segments):
            if seg.parent >= 0:
                ax.plot(*_xy(np.stack([joints[seg.parent], joints[s]]), h, sign), color="0.7", lw=1)
            ax.plot(*_xy(np.stack([joints[s], ends[s]]), h, sign), color="k", lw=2)
        for k, (_, marker) in enumerate(rig.markers):
            corners = (
                0.5
                * marker.size
                * np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], [-1, -1, 0]])
            )
            world = markers[k, :3, 3] + corners @ markers[k, :3, :3].T
            ax.fill(*_xy(world, h, sign), color="tab:blue", alpha=0.5)
            centre = (sign * float(markers[k, h, 3]), float(markers[k, 1, 3]))
            ax.annotate(str(marker.marker_id), centre, fontsize=8, ha="center", va="center")
        ax.plot(*_xy(joints, h, sign), "o", color="tab:red", ms=4)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{label}, m")
        ax.set_ylabel("y (up), m")
    span = float(np.ptp(np.concatenate([joints, ends])[:, 1])) or 0.1
    mid = float(np.mean(joints[:, 2]))
    axes[1].set_xlim(mid - 0.4 * span, mid + 0.4 * span)
    half = max(0.3 * span, float(np.max(np.abs(np.concatenate([joints, ends])[:, 0]))) + 0.02)
    axes[0].set_xlim(-half, half)
    axes[0].set_title(f"{rig.name}: front")
    axes[1].set_title("side (markers blue, ids in the squares)")
    fig.tight_layout()
    with atomic_path(path, (".png",), what="a PNG plot") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def _xy(points: np.ndarray, h: int, sign: float) -> tuple[np.ndarray, np.ndarray]:
    return sign * points[:, h], points[:, 1]
