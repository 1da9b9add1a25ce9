"""``puppetcap eval occlusion``: occlusion recovery against ground truth from motions."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from puppetcap.options import int_option, seed_option
from puppetcap.progress import Progress

if TYPE_CHECKING:
    from puppetcap.pose.evaluate import OcclusionRow
    from puppetcap.pose.synthetic import MarkerNoise


def register(commands: argparse._SubParsersAction, groups: object) -> None:
    """Add ``eval occlusion`` to the shared ``eval`` group."""
    group = groups.group("eval")  # type: ignore[attr-defined]
    p = group.add_parser(
        "occlusion",
        help="joint angle errors with hidden markers, paper's closed forms vs general solver",
        description=(
            "Pose the rig like frames of database motions, observe its markers with a virtual "
            "camera in front of it (with noise), hide 0, 1, 2 and 3 markers (all sets for 1 "
            "and 2, a random sample for 3) and report median and 95th-percentile joint angle "
            "errors by method and joint state."
        ),
    )
    p.add_argument("--motions", nargs="+", required=True, metavar="PATH",
                   help="motion files or folders (searched recursively)")  # fmt: skip
    p.add_argument("--rig", default="humanoid-10", help="built-in rig name or rig YAML")
    p.add_argument("--noise", default="1,1", metavar="MM,DEG",
                   help="marker noise at frontal view: position mm, rotation deg (default 1,1;"
                   " grows as 1/cos of the viewing angle, at most 5x; 0 for none)")  # fmt: skip
    p.add_argument("--seed", type=seed_option, default=0,
                   help="random seed (noise, sampled triples)")  # fmt: skip
    p.add_argument("--frames", type=int_option(1, 10000), default=20, metavar="N",
                   help="frames per motion, evenly spaced (default 20)")  # fmt: skip
    p.add_argument("--triples", type=int_option(1, 10000), default=20, metavar="N",
                   help="random hidden triples per frame (default 20)")  # fmt: skip
    p.add_argument("--continuous", action="store_true",
                   help="consecutive frames through the tracker (prior from recent frames, "
                   "predicted joints) instead of independent keyframes")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--plot", metavar="PNG", default=None, type=Path,
                   help="also draw median / 95th percentile per hidden count")  # fmt: skip
    p.set_defaults(handler=_occlusion)


def parse_noise(text: str) -> MarkerNoise:
    """``"MM,DEG"`` (or ``"0"``) to a :class:`MarkerNoise`; PoseError naming the option."""
    import numpy as np

    from puppetcap.pose.solver import PoseError
    from puppetcap.pose.synthetic import MarkerNoise

    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) == 1 and values[0] == 0:
        values = [0.0, 0.0]
    if len(values) != 2 or any(not np.isfinite(v) or v < 0 for v in values):
        raise PoseError(f"--noise: expected MM,DEG (two non-negative numbers), found {text!r}")
    return MarkerNoise(values[0] * 1e-3, float(np.radians(values[1])))


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _plot(rows: list[OcclusionRow], path: str) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from puppetcap.io_utils import atomic_path

    fig, ax = plt.subplots(figsize=(7, 4))
    for method, colour in (("paper", "tab:orange"), ("general", "tab:blue")):
        sub = [r for r in rows if r.method == method and r.state == "inferred" and r.median_deg]
        if not sub:
            continue
        x = np.array([r.hidden for r in sub]) + (0.15 if method == "general" else -0.15)
        ax.bar(x, [float(r.p95_deg or 0.0) for r in sub], width=0.3, color=colour, alpha=0.35)
        ax.bar(x, [float(r.median_deg or 0.0) for r in sub], width=0.3, color=colour, label=method)
    seen = [r for r in rows if r.method == "general" and r.state == "observed" and r.median_deg]
    if seen:
        x = np.array([r.hidden for r in seen]) - 0.45
        ax.bar(x, [float(r.p95_deg or 0.0) for r in seen], width=0.12, color="0.5", alpha=0.35)
        ax.bar(x, [float(r.median_deg or 0.0) for r in seen], width=0.12, color="0.5",
               label="observed joints")  # fmt: skip
    ax.set_xlabel("hidden markers")
    ax.set_ylabel("joint angle error, deg")
    ax.set_title("inferred joints by method (solid: median, light: 95th percentile)")
    ax.set_xticks(sorted({r.hidden for r in rows}))
    ax.legend()
    fig.tight_layout()
    with atomic_path(path, (".png",), what="a PNG plot") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def _occlusion(args: argparse.Namespace) -> int:
    from puppetcap.formats.io import find_motion_files, load_motion, require_frames
    from puppetcap.pose.evaluate import evaluate_occlusion
    from puppetcap.pose.solver import PoseError
    from puppetcap.rig.model import load_rig

    noise = parse_noise(args.noise)
    if args.plot is not None:
        from puppetcap.io_utils import check_output_suffix, prepare_output

        check_output_suffix(args.plot, (".png",), "a PNG plot")
        prepare_output(args.plot)
    if args.frames < 1 or args.triples < 1:
        raise PoseError("--frames and --triples: expected positive integers")
    rig = load_rig(args.rig)
    files = find_motion_files([Path(p) for p in args.motions])
    if not files:
        raise PoseError(f"--motions: no motion files found in {' '.join(args.motions)}")
    err = Console(file=sys.stderr)
    with Progress(console=err, transient=True) as progress:
        task = progress.add_task("loading motions", total=len(files))
        motions = []
        for f in files:
            motions.append(require_frames(load_motion(f), f, 1, "to pose the rig"))
            progress.advance(task)
        solve = progress.add_task("solving", total=len(motions))
        rows = evaluate_occlusion(
            rig, motions, noise, seed=args.seed, frames_per_motion=args.frames,
            triples_per_frame=args.triples, progress=lambda: progress.advance(solve),
            continuous=args.continuous,
        )  # fmt: skip
    if args.plot:
        _plot(rows, args.plot)
    if args.json:
        sys.stdout.write(json.dumps({"rows": [r.as_dict() for r in rows]}, indent=1) + "\n")
        return 0
    table = Table(
        title=f"occlusion recovery ({'continuous' if args.continuous else 'keyframes'}), rig "
        f"{rig.name}, {len(motions)} motions x {args.frames} frames; noise: {noise.describe()}"
    )
    for col in ("hidden", "method", "state", "count", "median deg", "p95 deg"):
        table.add_column(
            col, justify="right" if col in ("count", "median deg", "p95 deg") else "left"
        )
    for r in rows:
        table.add_row(
            str(r.hidden), r.method, r.state, str(r.count), _fmt(r.median_deg), _fmt(r.p95_deg)
        )
    Console(file=sys.stdout).print(table)
    return 0
