"""The classes an evaluation runs over, from a ``--classes`` option."""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.evaluation.errors import EvaluationError

if TYPE_CHECKING:
    from puppetcap.motiondb.storage import MotionDb


def database_classes(db: MotionDb, text: str) -> list[str]:
    """Classes named in ``text`` (comma-separated, or ``all5``: every class with >= 5 clips).

    Raises
    ------
    EvaluationError
        Naming the classes not in the database.
    """
    if text == "all5":
        counts: dict[str, int] = {}
        for r in db.records:
            counts[r.label] = counts.get(r.label, 0) + 1
        return sorted(c for c, n in counts.items() if n >= 5)
    wanted = [c.strip() for c in text.split(",") if c.strip()]
    present = {r.label for r in db.records}
    missing = [c for c in wanted if c not in present]
    if missing:
        raise EvaluationError(
            f"classes in the database are {', '.join(sorted(present))}; "
            f"not found: {', '.join(missing)}",
            path=db.path,
            token="classes",
        )
    return wanted
