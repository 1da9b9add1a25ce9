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
import importlib.util
import sys
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, NoReturn

from puppetcap import __version__
from puppetcap.errors import PuppetcapError
from puppetcap.io_utils import Terminated, install_termination_handler
from puppetcap.native import quiet_native_logging
from puppetcap.options import format_bytes, memory_limit

#: Stage packages in data-flow order; those with a ``cli`` module contribute commands.
STAGES = (
    "formats",
    "data",
    "skeleton",
    "rig",
    "capture",
    "sim",
    "pose",
    "motiondb",
    "retrieval",
    "retarget",
    "render",
    "studio",
)

Handler = Callable[[argparse.Namespace], int]


class CommandParser(argparse.ArgumentParser):
    """An argument parser whose arguments can be added when it is first used.

    Every parser of the ``puppetcap`` command line is one, so each ``add_parser`` accepts
    ``arguments``: a function that adds the command's arguments to the parser, called once,
    before the command is parsed or its usage or help is formatted.
    """

    def __init__(
        self,
        *args: Any,
        arguments: Callable[[argparse.ArgumentParser], None] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self._pending_arguments = arguments

    def _add_pending_arguments(self) -> None:
        fill, self._pending_arguments = self._pending_arguments, None
        if fill is not None:
            fill(self)

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        """Add the pending arguments, then parse as :class:`argparse.ArgumentParser`."""
        self._add_pending_arguments()
        return super().parse_known_args(args, namespace)

    def error(self, message: str) -> NoReturn:
        """Print one line (``puppetcap COMMAND: MESSAGE; see --help``) and exit with 2."""
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")

    def format_usage(self) -> str:
        """The usage line, with the pending arguments added."""
        self._add_pending_arguments()
        return super().format_usage()

    def format_help(self) -> str:
        """The help text, with the pending arguments added."""
        self._add_pending_arguments()
        return super().format_help()


class CommandGroups:
    """Shared command groups (``eval``, ``data``, ``db``, ``rig``) that several stages extend."""

    _HELP: ClassVar[dict[str, str]] = {
        "eval": "measure a stage against ground truth",
        "data": "get and manage motion data",
        "db": "build and inspect motion databases",
        "rig": "puppet rig definitions and calibration",
    }

    def __init__(self, commands: argparse._SubParsersAction) -> None:
        self._commands = commands
        self._groups: dict[str, argparse._SubParsersAction] = {}

    def group(self, name: str) -> argparse._SubParsersAction:
        """The sub-parser collection of group ``name``, created on first use."""
        if name not in self._groups:
            parser = self._commands.add_parser(name, help=self._HELP.get(name, name))
            self._groups[name] = parser.add_subparsers(
                dest=f"{name}_command", metavar="COMMAND", required=True
            )
        return self._groups[name]


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available stage's commands."""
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
        if importlib.util.find_spec(f"puppetcap.{stage}") is None:
            continue
        if importlib.util.find_spec(name) is None:
            continue
        importlib.import_module(name).register(commands, groups)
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
        return handler(args)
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
