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
"""

from __future__ import annotations

import csv
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from puppetcap.motiondb.errors import LabelError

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
    with open(p, encoding="utf-8", newline="") as handle:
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
        return stem, Label(description, classify(bandai["content"]))
    cmu = _CMU_TRIAL.match(stem)
    if cmu:
        trial = f"{int(cmu[1]):02d}_{int(cmu[2]):02d}"
        description = cmu_index.get(trial, "")
        return trial, Label(description, classify(description))
    return stem, Label("", "other")
