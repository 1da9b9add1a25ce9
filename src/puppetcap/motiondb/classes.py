"""Trial ids, descriptions and coarse motion classes.

Sources of a description, highest first:

1. a user CSV (``--labels FILE``) with a header row naming ``trial`` and ``description``
   and optionally ``class``; ``trial`` is matched against the file stem;
2. Bandai Namco file names ``dataset-1_{content}_{style}_{NNN}.bvh`` give
   ``"{content} ({style})"``;
3. the CMU index text (:func:`puppetcap.data.cmu_index.read_cmu_index`) for CMU trial
   ids ``NN_MM``.

The coarse class is the first rule of :data:`CLASS_RULES` whose keyword occurs in the
description (whole words or word prefixes, case-insensitive), else ``"other"``. The order
matters: "soccer - kick ball" is a kick, "catch and throw" a throw.

A Bandai content that names a side keeps it (:func:`sided_class`): ``raise-up-left-hand``
is ``raise-left``, ``wave-both-hands`` is ``wave-both``, ``walk-turn-right`` is
``turn-right``; these left/right pairs test whether a query tells the arms apart.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from puppetcap.motiondb.errors import LabelError
from puppetcap.textio import read_text, stage_errors

#: (class, keywords) in priority order. A keyword matches at the start of a word.
CLASS_RULES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("kick", ("kick",)),
    ("throw", ("throw", "frisbee", "football", "pitch", "toss")),
    ("punch", ("punch", "box", "jab")),
    ("slash", ("slash", "sword")),
    ("dance", ("dance", "salsa", "waltz", "tango", "ballet")),
    ("jump", ("jump", "hop", "leap")),
    ("climb", ("climb",)),
    ("run", ("run", "jog", "dash", "sprint")),
    ("walk", ("walk", "stroll", "march")),
    ("wave", ("bye", "byebye", "wave")),
    ("bow", ("bow",)),
    ("gesture", ("guide", "respond", "call", "point")),
)

_CMU_TRIAL = re.compile(r"^(\d+)_(\d+)$")
_BANDAI = re.compile(r"^dataset-\d+_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<number>\d+)$")


_SIDED_HANDS = re.compile(r"^(?P<verb>[a-z]+)(?:-[a-z]+)*?-(?P<side>left|right|both)-hands?$")
_SIDED_TURN = re.compile(r"^walk-turn-(?P<side>left|right)$")


def sided_class(content: str) -> str | None:
    """Return the class of a Bandai content that names a side (module docstring), or None."""
    hands = _SIDED_HANDS.match(content)
    if hands:
        return f"{hands['verb']}-{hands['side']}"
    turn = _SIDED_TURN.match(content)
    return f"turn-{turn['side']}" if turn else None


def classify(description: str) -> str:
    """Return the coarse class of a description (see :data:`CLASS_RULES`)."""
    text = description.lower()
    for label, keywords in CLASS_RULES:
        for word in keywords:
            if re.search(rf"(?<![a-z]){re.escape(word)}", text):
                return label
    return "other"


@dataclass(frozen=True)
class Label:
    """Description and class of one trial."""

    description: str
    label: str


def read_labels_csv(path: str | Path) -> dict[str, Label]:
    """Read a user labels CSV (see module docstring).

    Returns
    -------
    dict of str to Label
        Keyed by trial (file stem).

    Raises
    ------
    LabelError
        On a missing column or an empty trial, naming the file and line.
    """
    p = Path(path)
    with stage_errors(LabelError):
        text = read_text(p, "a labels CSV (trial, description[, class])")
    try:
        return _labels_from_csv(p, text)
    except csv.Error as exc:
        raise LabelError(f"not a valid CSV ({exc})", path=p) from None


def _labels_from_csv(p: Path, text: str) -> dict[str, Label]:
    with io.StringIO(text, newline="") as handle:
        reader = csv.DictReader(handle)
        fields = [f.strip().lower() for f in (reader.fieldnames or [])]
        for needed in ("trial", "description"):
            if needed not in fields:
                raise LabelError(
                    f"header row with a {needed!r} column expected, found {fields}",
                    path=p,
                    line=1,
                    token=needed,
                )
        out: dict[str, Label] = {}
        for row in reader:
            clean = {(k or "").strip().lower(): (v or "").strip() for k, v in row.items()}
            trial = clean.get("trial", "")
            if not trial:
                raise LabelError("a trial id expected", path=p, line=reader.line_num, token="trial")
            description = clean.get("description", "")
            label = clean.get("class") or classify(description)
            out[trial] = Label(description, label)
    return out


def label_for(
    stem: str,
    cmu_index: Mapping[str, str],
    user_labels: Mapping[str, Label] | None = None,
) -> tuple[str, Label]:
    """Trial id and label of a motion file stem.

    Parameters
    ----------
    stem : str
        File name without suffix (``10_01``, ``dataset-1_walk_happy_001``).
    cmu_index : mapping of str to str
    user_labels : mapping of str to Label, optional

    Returns
    -------
    trial : str
    label : Label
    """
    if user_labels and stem in user_labels:
        return stem, user_labels[stem]
    bandai = _BANDAI.match(stem)
    if bandai:
        description = f"{bandai['content']} ({bandai['style']})"
        label = sided_class(bandai["content"]) or classify(bandai["content"])
        return stem, Label(description, label)
    cmu = _CMU_TRIAL.match(stem)
    if cmu:
        trial = f"{int(cmu[1]):02d}_{int(cmu[2]):02d}"
        description = cmu_index.get(trial, "")
        return trial, Label(description, classify(description))
    return stem, Label("", "other")
