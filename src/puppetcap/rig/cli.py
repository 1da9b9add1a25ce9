"""``puppetcap rig list`` and ``rig show``: list and draw rigs.

``rig calibrate`` reads a track file, so it lives in :mod:`puppetcap.pipeline.cli`.
"""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table


def register(commands: argparse._SubParsersAction, groups: object) -> None:
    """Add ``rig list`` and ``rig show`` to the shared ``rig`` group."""
    rig = groups.group("rig")  # type: ignore[attr-defined]
    listing = rig.add_parser("list", help="list the built-in rigs and their segments")
    listing.set_defaults(handler=_list)
    show = rig.add_parser("show", help="draw a rig's rest pose with its markers (PNG)")
    show.add_argument("rig", help="built-in rig name or rig YAML path")
    show.add_argument("-o", "--output", required=True, metavar="PNG", help="image to write")
    show.set_defaults(handler=_show)


def _list(args: argparse.Namespace) -> int:
    from puppetcap.rig.model import builtin_rig_names, load_rig

    console = Console()
    for name in builtin_rig_names():
        rig = load_rig(name)
        table = Table(title=f"{name} ({rig.marker_dictionary})")
        for col in ("segment", "parent", "dof", "marker", "size mm", "length mm"):
            table.add_column(col)
        for seg in rig.segments:
            parent = "-" if seg.parent < 0 else rig.segments[seg.parent].name
            table.add_row(
                seg.name, parent, str(seg.dof), ",".join(str(m.marker_id) for m in seg.markers),
                ",".join(f"{m.size * 1e3:.0f}" for m in seg.markers), f"{seg.length * 1e3:.0f}",
            )  # fmt: skip
        console.print(table)
    return 0


def _show(args: argparse.Namespace) -> int:
    from puppetcap.io_utils import check_output_suffix, prepare_output
    from puppetcap.rig.model import load_rig
    from puppetcap.rig.plot import plot_rig

    check_output_suffix(args.output, (".png",), "a PNG")
    prepare_output(args.output)
    plot_rig(load_rig(args.rig), args.output)
    return 0
