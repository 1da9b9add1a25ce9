"""The ``eval`` command group: every measuring harness against ground truth.

``eval occlusion`` (:mod:`puppetcap.evaluation.occlusion`), ``eval tracking``
(:mod:`puppetcap.evaluation.tracking`) and ``eval retrieval``
(:mod:`puppetcap.evaluation.retrieval`). Building the parser stays cheap: the harnesses (the
virtual studio, the compiled kernels) are imported inside the handlers.

``eval retrieval --db DB [--classes walk,kick,throw] [--mode M] [--occlude 0|2]
[--via direct|studio] [--seed N] [--variant NAMES] [--repeats R] [--json] [--plot OUT.png]``:
leave-one-out accuracy; without ``--mode`` or ``--occlude`` both modes and both 0 and 2
hidden markers are measured.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from puppetcap.evaluation.classes import database_classes
from puppetcap.evaluation.cli_multiview import register as register_multiview
from puppetcap.evaluation.errors import EvaluationError
from puppetcap.options import int_option, seed_option
from puppetcap.progress import Progress, counted_progress

if TYPE_CHECKING:
    from puppetcap.commands import CommandGroups
    from puppetcap.evaluation.occlusion import OcclusionRow
    from puppetcap.evaluation.retrieval import EvalRow
    from puppetcap.evaluation.synthetic import MarkerNoise

_err = Console(stderr=True)

DEFAULT_CLASSES = "walk,kick,throw"


def register(commands: argparse._SubParsersAction, groups: CommandGroups) -> None:
    """Add ``eval occlusion``, ``tracking``, ``retrieval``, ``coverage`` and ``multiview``."""
    register_multiview(commands, groups)
    group = groups.group("eval")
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

    evaluate = group.add_parser(
        "tracking",
        help="tracking accuracy on virtual-studio renders",
        description="Detection rate, false detections and joint angle error against ground "
        "truth, with 0 and 2 hidden markers.",
    )
    evaluate.add_argument(
        "clips",
        nargs="*",
        type=Path,
        metavar="CLIP",
        help="BVH/AMC clips (default: walk, kick and throw from the shared data)",
    )
    evaluate.add_argument(
        "--rig",
        default="humanoid-10",
        help="rig name or YAML, or several comma-separated (e.g. "
        "humanoid-10,wooden-mannequin-30cm): each filmed with the same clips, frames, seed "
        "and hidden markers, in one table",
    )
    evaluate.add_argument(
        "--frames", type=int_option(1, 10000), default=60, help="frames per clip (default 60)"
    )
    evaluate.add_argument("--hidden", default="0,2", help="hidden-marker counts (default 0,2)")
    evaluate.add_argument(
        "--cameras",
        type=int,
        choices=(1, 2),
        default=1,
        help="film with one camera or two (the second 60 deg round the puppet, 20 deg up)",
    )
    evaluate.add_argument("--seed", type=seed_option, default=0)
    evaluate.add_argument(
        "--webcam",
        action="store_true",
        help="film through the virtual webcam (blur, light-dependent noise, JPEG, "
        "vignetting, auto-exposure, white balance, rolling shutter, calibration error)",
    )
    evaluate.add_argument("--json", action="store_true")
    evaluate.set_defaults(handler=_eval_tracking)

    ev = group.add_parser(
        "retrieval",
        help="leave-one-out retrieval accuracy with synthetic puppet input",
        description="Top-1/top-3 accuracy per class, mode and occlusion beside the paper's.",
        arguments=_eval_arguments,
    )
    ev.set_defaults(handler=run_eval)


def _eval_arguments(ev: argparse.ArgumentParser) -> None:
    from puppetcap.evaluation.settings import PROTOCOLS, VIAS
    from puppetcap.retrieval.variants import DEFAULT_VARIANT, MODES, VARIANTS

    ev.add_argument("--db", required=True, type=Path, metavar="DB")
    ev.add_argument(
        "--classes",
        default=DEFAULT_CLASSES,
        help="comma-separated classes, or 'all5' (every class with >= 5 clips)",
    )
    ev.add_argument("--mode", choices=MODES, default=None)
    ev.add_argument("--occlude", type=int, choices=(0, 2), default=None)
    ev.add_argument("--via", choices=VIAS, default="direct")
    ev.add_argument("--seed", type=seed_option, default=0)
    ev.add_argument(
        "--protocol",
        choices=PROTOCOLS,
        default=PROTOCOLS[0],
        help="leave-one-out: another clip of the class must come first (default); "
        "in-database: the paper's, the copied clip stays in the database",
    )
    ev.add_argument(
        "--variant",
        default=DEFAULT_VARIANT,
        help=f"comma-separated variants or 'all' ({', '.join(VARIANTS)})",
    )
    ev.add_argument(
        "--repeats", type=int_option(1, 1000), default=1, help="queries per clip and setting"
    )
    ev.add_argument(
        "--max-clips", type=int_option(1, 10**6), default=None, help="at most N clips per class"
    )
    ev.add_argument(
        "--puppet-rig",
        default=None,
        metavar="RIG",
        help="via studio: the puppet filmed, a multi-face version of the database's rig "
        "(e.g. humanoid-10x2)",
    )
    ev.add_argument(
        "--cameras", type=int, choices=(1, 2), default=1, help="via studio: one camera or two"
    )
    ev.add_argument("--json", action="store_true")
    ev.add_argument("--plot", type=Path, default=None, metavar="OUT.png")
    ev.add_argument(
        "--confusion",
        action="store_true",
        help="also show which classes came first, left/right swaps counted apart",
    )


def _check_plot(path: Path | None) -> None:
    """Refuse a ``--plot`` name that is no PNG or cannot be written, before the work."""
    if path is not None:
        from puppetcap.io_utils import check_output_suffix, prepare_output

        check_output_suffix(path, (".png",), "a PNG plot")
        prepare_output(path)


def parse_noise(text: str) -> MarkerNoise:
    """``"MM,DEG"`` (or ``"0"``) to a :class:`MarkerNoise`; EvaluationError naming the option."""
    import numpy as np

    from puppetcap.evaluation.synthetic import MarkerNoise

    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) == 1 and values[0] == 0:
        values = [0.0, 0.0]
    if len(values) != 2 or any(not np.isfinite(v) or v < 0 for v in values):
        raise EvaluationError(
            f"--noise: expected MM,DEG (two non-negative numbers), found {text!r}"
        )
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
    from puppetcap.evaluation.occlusion import evaluate_occlusion
    from puppetcap.formats.io import find_motion_files, load_motion, require_frames
    from puppetcap.rig.model import load_rig

    noise = parse_noise(args.noise)
    _check_plot(args.plot)
    if args.frames < 1 or args.triples < 1:
        raise EvaluationError("--frames and --triples: expected positive integers")
    rig = load_rig(args.rig)
    files = find_motion_files([Path(p) for p in args.motions])
    if not files:
        raise EvaluationError(f"--motions: no motion files found in {' '.join(args.motions)}")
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


def _eval_tracking(args: argparse.Namespace) -> int:
    from puppetcap.evaluation.tracking import DEFAULT_CLIPS, TrackingScore, evaluate_tracking
    from puppetcap.paths import resolve_data_dir
    from puppetcap.rig.model import load_rig
    from puppetcap.sim.studio import StudioSettings
    from puppetcap.sim.webcam import WebcamSettings

    try:
        hidden = tuple(int(h) for h in args.hidden.split(","))
    except ValueError:
        raise EvaluationError(
            f"--hidden: expected comma-separated counts, got {args.hidden!r}", token="--hidden"
        ) from None
    if args.frames < 1:
        raise EvaluationError("--frames must be at least 1", token="--frames")
    names = [name.strip() for name in args.rig.split(",")]
    if not all(names):
        raise EvaluationError(
            f"--rig: expected comma-separated rig names or YAML paths, got {args.rig!r}",
            token="--rig",
        )
    rigs = [load_rig(name) for name in names]
    n_segments = min(rig.n_segments for rig in rigs)
    if any(h < 0 or h > n_segments for h in hidden):
        raise EvaluationError(
            f"--hidden counts must be between 0 and {n_segments}", token="--hidden"
        )
    clips = list(args.clips)
    if not clips:
        data = resolve_data_dir(getattr(args, "data", None))
        clips = [data / c for c in DEFAULT_CLIPS]
    for clip in clips:
        if not clip.is_file():
            raise FileNotFoundError(2, "No such file", str(clip))
    settings = StudioSettings(seed=args.seed)
    total = len(rigs) * len(hidden) * len(clips) * args.frames
    rows: list[tuple[str, TrackingScore]] = []
    with Progress(console=_err, transient=True) as progress:
        task = progress.add_task("rendering and tracking", total=total)
        for rig in rigs:
            scores = evaluate_tracking(
                rig,
                clips,
                hidden,
                settings=settings,
                max_frames=args.frames,
                progress=lambda: progress.advance(task),
                webcam=WebcamSettings(seed=args.seed) if args.webcam else None,
                cameras=args.cameras,
            )
            rows.extend((rig.name, score) for score in scores)
    if args.json:
        out = [{"rig": name, **r.as_dict()} for name, r in rows]
        sys.stdout.write(json.dumps({"rows": out}) + "\n")
        return 0
    table = Table(
        title=f"tracking on virtual-studio renders ({len(clips)} clips, rig "
        f"{', '.join(rig.name for rig in rigs)}, {args.cameras} camera"
        f"{'s' if args.cameras > 1 else ''}" + (", virtual webcam)" if args.webcam else ")"),
        caption="det rate = visible markers detected; found = markers not covered on "
        "purpose detected (self-occlusion counts); angle errors in degrees; known = joints "
        "with angles; obs = joints whose two markers were both seen; corner = detected "
        "corners' distance from the true ones, pixels",
    )
    for name in (
        "rig",
        "hidden",
        "frames",
        "det rate",
        "found",
        "false",
        "median",
        "p95",
        "known",
        "obs med",
        "obs p95",
        "corner med",
        "corner p95",
    ):
        table.add_column(name, justify="right")
    for name, r in rows:
        table.add_row(
            name,
            str(r.hidden),
            str(r.frames),
            f"{r.detection_rate:.3f}",
            f"{r.found_rate:.3f}",
            str(r.false_detections),
            f"{r.median_deg:.2f}",
            f"{r.p95_deg:.2f}",
            f"{r.coverage:.3f}",
            f"{r.observed_median_deg:.2f}",
            f"{r.observed_p95_deg:.2f}",
            f"{r.corner_median_px:.3f}",
            f"{r.corner_p95_px:.3f}",
        )
    console = Console()
    if not console.is_terminal:
        console = Console(width=max(console.width, 150))  # a log keeps whole columns
    console.print(table)
    return 0


def run_eval(args: argparse.Namespace) -> int:
    """``eval retrieval``."""
    from puppetcap.evaluation.retrieval import evaluate, paper_figure
    from puppetcap.motiondb.storage import MotionDb
    from puppetcap.retrieval.search import (
        MODES,
        VARIANTS,
        SearchEngine,
        get_variant,
    )

    _check_plot(args.plot)
    puppet_rig = None
    if args.puppet_rig is not None or args.cameras != 1:
        if args.via != "studio":
            raise EvaluationError("--puppet-rig and --cameras need --via studio", token="--via")
        if args.puppet_rig is not None:
            from puppetcap.rig.model import load_rig

            puppet_rig = load_rig(args.puppet_rig)
    db = MotionDb(args.db)
    engine = SearchEngine(db)
    classes = database_classes(db, args.classes)
    names = list(VARIANTS) if args.variant == "all" else args.variant.split(",")
    variants = [get_variant(n.strip()) for n in names]
    modes = [args.mode] if args.mode else list(MODES)
    occlusions = [args.occlude] if args.occlude is not None else [0, 2]
    if args.repeats < 1:
        raise EvaluationError(f"repeats must be >= 1, got {args.repeats}", token="repeats")
    by_class = {c: sum(r.label == c for r in db.records) for c in classes}
    per_class = {c: min(n, args.max_clips) if args.max_clips else n for c, n in by_class.items()}
    total = sum(per_class.values()) * len(modes) * len(occlusions) * args.repeats
    with counted_progress("evaluating") as progress:
        task = progress.add_task("", total=total)
        rows = evaluate(
            engine,
            classes,
            modes,
            occlusions,
            variants,
            via=args.via,
            seed=args.seed,
            repeats=args.repeats,
            progress=lambda: progress.advance(task),
            max_clips=args.max_clips,
            protocol=args.protocol,
            puppet_rig=puppet_rig,
            cameras=args.cameras,
        )
    if args.plot is not None:
        from puppetcap.evaluation.plots import plot_accuracy

        plot_accuracy(
            args.plot,
            rows,
            f"retrieval accuracy, {args.protocol}, via {args.via}, seed {args.seed}",
        )
    if args.json:
        sys.stdout.write(json.dumps({"rows": [r.to_dict() for r in rows]}, indent=2) + "\n")
        return 0
    table = Table(
        "variant",
        "class",
        "mode",
        "hidden",
        "n",
        "top-1",
        "top-3",
        "paper top-1",
        "paper top-3",
        title=f"{args.protocol} retrieval, via {args.via}",
    )
    for r in rows:
        paper = paper_figure(r.label, r.mode, r.occlude)
        table.add_row(
            r.variant,
            r.label,
            r.mode,
            str(r.occlude),
            str(r.n),
            f"{r.top1:.0%}",
            f"{r.top3:.0%}",
            f"{paper[0]:.0%}" if paper else "-",
            f"{paper[1]:.0%}" if paper and paper[1] is not None else "-",
        )
    console = Console(highlight=False)
    console.print(table)
    if len(classes) > 1:
        console.print(_summary_table(rows))
    if args.confusion:
        for t in _confusion_tables(rows):
            console.print(t)
    return 0


def _confusion_tables(rows: list[EvalRow]) -> list[Table]:
    """Return the top-1 classes per query class, and the sided classes' swaps apart."""
    from puppetcap.evaluation.confusion import side_confusions

    confusion = Table(
        "variant", "class", "mode", "hidden", "n", "top-1 classes (count)", title="top-1 confusion"
    )
    for r in rows:
        firsts = sorted(r.top1_classes.items(), key=lambda kv: (-kv[1], kv[0]))
        confusion.add_row(
            r.variant,
            r.label,
            r.mode,
            str(r.occlude),
            str(r.n),
            ", ".join(f"{c} {n}" for c, n in firsts),
        )
    tables = [confusion]
    sided = side_confusions(rows)
    if sided:
        sides = Table(
            "variant",
            "class",
            "mode",
            "hidden",
            "n",
            "right class",
            "left/right swapped",
            "one/both arms",
            "other",
            title="sided classes: top-1 outcomes (left/right confusions apart)",
        )
        for c in sided:
            sides.add_row(
                c.variant,
                c.label,
                c.mode,
                str(c.occlude),
                str(c.n),
                f"{c.correct / c.n:.0%}",
                f"{c.side_swap / c.n:.0%}",
                f"{c.one_both / c.n:.0%}",
                f"{c.other / c.n:.0%}",
            )
        tables.append(sides)
    return tables


def _summary_table(rows: list[EvalRow]) -> Table:
    """Accuracy over all the classes' queries, per variant, mode and occlusion."""
    totals: dict[tuple[str, str, int], list[float]] = {}
    for r in rows:
        t = totals.setdefault((r.variant, r.mode, r.occlude), [0.0, 0.0, 0.0])
        t[0] += r.n
        t[1] += r.top1 * r.n
        t[2] += r.top3 * r.n
    table = Table(
        "variant", "mode", "hidden", "n", "top-1", "top-3", title="over all the classes' queries"
    )
    for (variant, mode, occlude), (n, t1, t3) in totals.items():
        table.add_row(
            variant,
            mode,
            str(occlude),
            str(int(n)),
            f"{t1 / n:.0%}" if n else "-",
            f"{t3 / n:.0%}" if n else "-",
        )
    return table
