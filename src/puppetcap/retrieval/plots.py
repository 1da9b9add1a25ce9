"""PNG plot of a query against its best match (``puppetcap search --plot``).

Angles are plotted in degrees (a user-interface boundary); arrays stay in radians.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from puppetcap.io_utils import atomic_path


def plot_match(
    path: str | Path,
    query_angles: np.ndarray,
    query_known: np.ndarray,
    match_angles: np.ndarray,
    warping_path: np.ndarray,
    joint_names: Sequence[str],
    joints: Sequence[int],
    title: str,
) -> None:
    """Per-joint angle curves of the query (warped onto the match) and the match, and the path.

    Parameters
    ----------
    path : str or Path
        PNG to write.
    query_angles : ndarray, shape (n, n_joints, 3), radians
    query_known : ndarray, shape (n, n_joints), bool
    match_angles : ndarray, shape (m, n_joints, 3), radians
        The matched segment of the best clip.
    warping_path : ndarray, shape (path_length, 2), int
        (query frame, match frame) pairs.
    joint_names : sequence of str
    joints : sequence of int
        Joints to draw (at most 8 are drawn).
    title : str
    """
    shown = list(joints)[:8]
    fig = plt.figure(figsize=(12, 2.0 * max(len(shown), 2) + 1))
    grid = fig.add_gridspec(max(len(shown), 2), 2, width_ratios=[3, 1])
    colours = ("tab:red", "tab:green", "tab:blue")
    for row, j in enumerate(shown):
        ax = fig.add_subplot(grid[row, 0])
        for d in range(3):
            series = np.degrees(match_angles[:, j, d])
            if np.ptp(series) < 1e-6 and abs(series[0]) < 1e-6:
                continue
            ax.plot(series, color=colours[d], lw=1.2, label=f"match {'YXZ'[d]}")
            qi, mj = warping_path[:, 0], warping_path[:, 1]
            ok = query_known[qi, j]
            ax.plot(
                mj[ok],
                np.degrees(query_angles[qi[ok], j, d]),
                "o",
                ms=3,
                color=colours[d],
                alpha=0.6,
                label=f"query {'YXZ'[d]}",
            )
        ax.set_ylabel(f"{joint_names[j]}\n(deg)")
        if row == 0:
            ax.set_title(title)
            ax.legend(fontsize=6, ncol=6, loc="upper right")
    ax_path = fig.add_subplot(grid[:, 1])
    ax_path.plot(warping_path[:, 1], warping_path[:, 0], "k.-", ms=3)
    ax_path.set_xlabel("match frame")
    ax_path.set_ylabel("query frame")
    ax_path.set_title("DTW warping path")
    ax_path.invert_yaxis()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
