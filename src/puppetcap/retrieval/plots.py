"""PNG plots: a query against its best match, and retrieval accuracy beside the paper's.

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
from puppetcap.retrieval.evaluate import EvalRow, paper_figure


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
    with atomic_path(path, (".png",), what="a PNG plot") as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)


def plot_accuracy(path: str | Path, rows: Sequence[EvalRow], title: str) -> None:
    """Bars of top-1 and top-3 accuracy per class: one panel per variant (row) and setting
    (column: mode and hidden markers); the paper's figures as black ticks (solid top-1,
    dashed top-3)."""
    variants = list(dict.fromkeys(r.variant for r in rows))
    settings = sorted({(r.mode, r.occlude) for r in rows}, key=lambda t: (t[0] != "keyframe", t))
    labels = list(dict.fromkeys(r.label for r in rows))
    width = max(3.2, 0.55 * len(labels) + 1.2)
    fig, axes = plt.subplots(
        len(variants),
        len(settings),
        figsize=(width * len(settings), 2.4 * len(variants)),
        squeeze=False,
        sharey=True,
    )
    for vi, variant in enumerate(variants):
        for si, (mode, occlude) in enumerate(settings):
            ax = axes[vi, si]
            cell = {
                r.label: r
                for r in rows
                if (r.mode, r.occlude, r.variant) == (mode, occlude, variant)
            }
            x = np.arange(len(labels))
            top1 = [cell[lb].top1 if lb in cell else 0.0 for lb in labels]
            top3 = [cell[lb].top3 if lb in cell else 0.0 for lb in labels]
            ax.bar(x - 0.2, top1, 0.4, label="top-1", color="tab:blue")
            ax.bar(x + 0.2, top3, 0.4, label="top-3", color="tab:orange")
            for k, lb in enumerate(labels):
                paper = paper_figure(lb, mode, occlude)
                if paper is not None:
                    ax.plot([k - 0.4, k], [paper[0]] * 2, "k-", lw=2)
                    if paper[1] is not None:
                        ax.plot([k, k + 0.4], [paper[1]] * 2, "k--", lw=1.5)
                n = cell[lb].n if lb in cell else 0
                ax.text(k, 1.03, f"n={n}", ha="center", fontsize=6)
            ax.set_xticks(x, labels, fontsize=7, rotation=30)
            ax.set_ylim(0, 1.12)
            if si == 0:
                ax.set_ylabel(f"{variant}\naccuracy")
            if vi == 0:
                ax.set_title(f"{mode}, {occlude} hidden", fontsize=9)
    axes[0, -1].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{title} (black: the paper's figures)")
    fig.tight_layout()
    with atomic_path(path, (".png",), what="a PNG plot") as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
