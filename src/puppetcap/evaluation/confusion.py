"""Which classes retrieval confuses, left/right swaps apart (``eval retrieval --confusion``).

A class names a side when it ends in ``-left``, ``-right`` or ``-both`` (the Bandai
dataset-2 classes ``raise-left``, ``wave-right``, ``turn-left``, ...:
:func:`puppetcap.motiondb.classes.sided_class`). For a query of a sided class, a top-1
result of the same movement on the other side (``raise-right`` for ``raise-left``) is a
**side swap**; of the same movement with both arms (or one arm for ``-both``) a **one/both
mix**; anything else an **other** error. These are the questions a left/right pair asks:
does the query tell the arms apart, and does it tell the movement apart.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from puppetcap.evaluation.retrieval import EvalRow

SIDES = ("left", "right", "both")


def split_side(label: str) -> tuple[str, str | None]:
    """``("raise", "left")`` for ``raise-left``; ``(label, None)`` for a class without one."""
    base, _, side = label.rpartition("-")
    return (base, side) if base and side in SIDES else (label, None)


@dataclass(frozen=True)
class SideConfusion:
    """Top-1 outcomes of one sided class's queries in one (variant, mode, hidden) cell.

    Attributes
    ----------
    label, variant, mode : str
    occlude : int
    n : int
        Queries.
    correct, side_swap, one_both, other : int
        Top-1 of the right class; of the same movement on the other side; with one arm
        instead of both or both instead of one; anything else.
    """

    label: str
    variant: str
    mode: str
    occlude: int
    n: int
    correct: int
    side_swap: int
    one_both: int
    other: int


def side_confusions(rows: Iterable[EvalRow]) -> list[SideConfusion]:
    """Return the sided classes' top-1 outcomes from ``evaluate``'s rows (``top1_classes``)."""
    out = []
    for r in rows:
        base, side = split_side(r.label)
        if side is None:
            continue
        counts = {"correct": 0, "swap": 0, "mix": 0, "other": 0}
        for label, count in r.top1_classes.items():
            other_base, other_side = split_side(label)
            if label == r.label:
                counts["correct"] += count
            elif other_base == base and other_side is not None:
                one_side = {side, other_side} == {"left", "right"}
                counts["swap" if one_side else "mix"] += count
            else:
                counts["other"] += count
        out.append(
            SideConfusion(
                r.label,
                r.variant,
                r.mode,
                r.occlude,
                r.n,
                counts["correct"],
                counts["swap"],
                counts["mix"],
                counts["other"],
            )
        )
    return out
