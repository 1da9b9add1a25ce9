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
from puppetcap.io_utils import Terminated, install_termination_handler, swallowed_interrupt
from puppetcap.native import quiet_native_logging
from puppetcap.options import format_bytes, memory_limit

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


def _os_error(exc: OSError) -> str:
    """One line for a file the user named that cannot be used."""
    where = f"{exc.filename}: " if exc.filename is not None else ""
    if isinstance(exc, IsADirectoryError):
        return f"{where}is a folder; expected a file"
    if isinstance(exc, NotADirectoryError):
        return f"{where}a part of the path is not a folder"
    if isinstance(exc, FileNotFoundError):
        return f"{where}no such file or folder"
    if isinstance(exc, FileExistsError):
        return f"{where}exists and is in the way (a file where a folder is expected?)"
    if isinstance(exc, PermissionError):
        return f"{where}permission denied"
    return f"{where}{exc.strerror or exc}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    2 for bad input (one line on stderr), 130 after SIGINT and 143 after SIGTERM (outputs
    being written are removed first, :mod:`puppetcap.io_utils`).
    """
    install_termination_handler()
    quiet_native_logging()
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        handler: Handler = args.handler
        code = handler(args)
        late = swallowed_interrupt()
        if late is not None:
            # the work finished (its outputs are whole), but the signal asked to stop
            raise late
        return code
    except SystemExit as exc:  # argparse: --help, --version, or a bad option (one line)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except PuppetcapError as exc:
        return _error(str(exc))
    except (
        FileNotFoundError,
        FileExistsError,
        IsADirectoryError,
        NotADirectoryError,
        PermissionError,
    ) as exc:
        return _error(_os_error(exc))
    except OSError as exc:
        if exc.filename is None:
            raise
        return _error(_os_error(exc))
    except MemoryError:
        return _error(
            "puppetcap: ran out of memory (bound on one allocation: "
            f"{format_bytes(memory_limit())}, $PUPPETCAP_MEMORY_LIMIT); try smaller inputs"
        )
    except Terminated:
        sys.stderr.write("puppetcap: terminated\n")
        return 143
    except KeyboardInterrupt:
        sys.stderr.write("puppetcap: interrupted\n")
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    sys.exit(main())
