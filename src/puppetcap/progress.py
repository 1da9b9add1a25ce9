"""Progress bars of long work: rich's, on stderr, drawn only when stderr is a terminal.

A log file or a pipe gets no bar and no stray blank line from it, so a command's stderr
holds only its messages (one line for bad input). Every command uses :class:`Progress`.
"""

from __future__ import annotations

from typing import Any

import rich.progress
from rich.console import Console


class Progress(rich.progress.Progress):
    """:class:`rich.progress.Progress` on stderr, transient, disabled off a terminal."""

    def __init__(
        self,
        *columns: str | rich.progress.ProgressColumn,
        console: Console | None = None,
        **kw: Any,
    ) -> None:
        console = console if console is not None else Console(stderr=True)
        kw.setdefault("transient", True)
        kw.setdefault("disable", not console.is_terminal)
        super().__init__(*columns, console=console, **kw)


def counted_progress(label: str) -> Progress:
    """Return a :class:`Progress` of counted steps: ``label``, a bar, ``done/total``, time spent.

    ``label`` is a rich column format (it may show ``{task.description}``).
    """
    return Progress(
        rich.progress.TextColumn(label),
        rich.progress.BarColumn(),
        rich.progress.MofNCompleteColumn(),
        rich.progress.TimeElapsedColumn(),
    )
