"""PNG plot of retrieval accuracy beside the paper's (``puppetcap eval retrieval --plot``).

Accuracy in per cent.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from puppetcap.evaluation.retrieval import EvalRow, paper_figure
from puppetcap.io_utils import atomic_path


def plot_accuracy(path: str | Path, rows: Sequence[EvalRow], title: str) -> None:
    """Draw bars of top-1 and top-3 accuracy per class to a PNG.

    One panel per variant (row) and setting (column: mode and hidden markers); the paper's
    figures as black ticks (solid top-1, dashed top-3).
    """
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
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
