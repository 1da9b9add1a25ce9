"""The ``puppetcap`` command line: a thin layer over the stage packages.

Each stage package that offers commands has a ``cli`` module with a function
``register(commands, groups)`` that adds its sub-commands. A command's handler takes the
parsed arguments and returns the exit code. User errors (:class:`PuppetcapError` and
missing or unreadable files) are printed as one line and give exit code 2; no traceback.

Building the parser must stay cheap (``puppetcap --help`` and every command pay for it):
a stage's ``cli`` module imports its heavy modules (numba kernels, OpenCV, SciPy) inside
the handlers, and a command whose options need such a module (a list of choices, say)
passes ``arguments=fill`` to ``add_parser``: :class:`CommandParser` calls ``fill(parser)``
only when that command is parsed or its help is shown.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from puppetcap import __version__
from puppetcap.commands import CommandGroups, CommandParser
from puppetcap.errors import PuppetcapError

#: Stage packages with commands, in data-flow order (each has a ``cli`` module with
#: ``register``). A listed stage whose ``cli`` module is missing stops the command line with
#: an error naming it (:func:`build_parser`); add a stage here when its ``cli`` exists.
STAGES = (
    "formats",
    "data",
    "rig",
    "capture",
    "pipeline",
    "motiondb",
    "retrieval",
    "retarget",
    "render",
    "sim",
    "evaluation",
    "studio",
)


class MissingStageError(RuntimeError):
    """A stage listed in :data:`STAGES` has no ``cli`` module (a broken installation)."""


Handler = Callable[[argparse.Namespace], int]


def build_parser() -> argparse.ArgumentParser:
    """Return the full argument parser with every available stage's commands."""
    parser = CommandParser(
        prog="puppetcap",
        description="Animate a 3D character by posing a puppet with printed markers.",
    )
    parser.add_argument("--version", action="version", version=f"puppetcap {__version__}")
    parser.add_argument(
        "--data",
        metavar="DIR",
        default=None,
        help="data directory (default: $PUPPETCAP_DATA, ../shared/data, then the cache)",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    groups = CommandGroups(commands)
    for stage in STAGES:
        name = f"puppetcap.{stage}.cli"
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name not in (f"puppetcap.{stage}", name):
                raise
            raise MissingStageError(
                f"puppetcap: stage {stage!r} is listed in puppetcap.cli.STAGES but {name} "
                "is missing (a broken installation?)"
            ) from None
        module.register(commands, groups)
    return parser


def _error(message: str) -> int:
    sys.stderr.write(f"{message}\n")
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Handler = args.handler
    try:
        return handler(args)
    except PuppetcapError as exc:
        return _error(str(exc))
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        where = exc.filename if exc.filename is not None else ""
        return _error(f"{where}: {exc.strerror or exc}")
    except KeyboardInterrupt:
        sys.stderr.write("puppetcap: interrupted\n")
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
