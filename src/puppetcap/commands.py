"""The command line's parser classes, which each stage's ``cli`` module builds on.

A stage's ``cli.register(commands, groups)`` gets the top-level sub-parser collection and a
:class:`CommandGroups`; every parser is a :class:`CommandParser`, so ``add_parser`` accepts
``arguments=fill`` (arguments added only when the command is used). This module sits at the
bottom of the layers so that any stage may name these types; the command line itself
(:mod:`puppetcap.cli`) is the top layer.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import Any, ClassVar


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

    def format_usage(self) -> str:
        """Return the usage line, with the pending arguments added."""
        self._add_pending_arguments()
        return super().format_usage()

    def format_help(self) -> str:
        """Return the help text, with the pending arguments added."""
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
        """Return the sub-parser collection of group ``name``, created on first use."""
        if name not in self._groups:
            parser = self._commands.add_parser(name, help=self._HELP.get(name, name))
            self._groups[name] = parser.add_subparsers(
                dest=f"{name}_command", metavar="COMMAND", required=True
            )
        return self._groups[name]
