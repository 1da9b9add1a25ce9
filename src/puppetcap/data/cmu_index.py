"""The CMU trial listing: trial ids, their descriptions (labels), and ``labels.tsv``.

``cmu-mocap-index-text.txt`` (B. Hahne's compilation of CMU's index pages, in the shared
data under ``cmu/``) has a free-text header, then per subject a line
``Subject #10 (kick soccer ball)`` followed by one line per trial:
``10_01<TAB>soccer - kick ball``. Trial ids are ``<subject>_<trial>``, both numbers
written with at least two digits (``02_01``, ``143_20``), as in the CMU file names.

``labels.tsv`` is what ``puppetcap data fetch`` stores beside the downloaded files: a
header line ``trial<TAB>description`` and one line per trial, sorted by subject and trial.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from pathlib import Path

from puppetcap.data.errors import CmuIndexError, DataError
from puppetcap.io_utils import atomic_write_text
from puppetcap.paths import resolve_data_dir

#: File name of the trial listing, in ``<data>/cmu/`` and on a mirror's top level.
INDEX_NAME = "cmu-mocap-index-text.txt"
#: File name of the labels written beside fetched files.
LABELS_NAME = "labels.tsv"
LABELS_HEADER = "trial\tdescription"

_TRIAL_ID = re.compile(r"(\d{1,3})_(\d{1,3})", re.ASCII)
_TRIAL_LINE = re.compile(r"(\d{1,3}_\d{1,3})(?:\s+(.*))?", re.ASCII)
_SUBJECT_LINE = re.compile(r"Subject #(\d{1,3})\s*(?:\((.*)\))?\s*$", re.ASCII)


def normalize_trial_id(text: str) -> str:
    """Return the canonical form of a trial id: ``"2_1"`` -> ``"02_01"``.

    Parameters
    ----------
    text : str
        ``<subject>_<trial>``, each 1 to 3 digits.

    Returns
    -------
    str

    Raises
    ------
    DataError
        If ``text`` is not a trial id.
    """
    match = _TRIAL_ID.fullmatch(text.strip())
    if match is None:
        raise DataError(
            f"expected a trial id like 02_01 (subject_trial), found {text!r}", token=text
        )
    return f"{int(match.group(1)):02d}_{int(match.group(2)):02d}"


def subject_of(trial_id: str) -> int:
    """Return the subject number of a trial id (``"143_20"`` -> 143)."""
    return int(normalize_trial_id(trial_id).split("_")[0])


def parse_cmu_index(text: str, path: str | Path = "<index>") -> dict[str, str]:
    """Trial descriptions from the text of ``cmu-mocap-index-text.txt``.

    Parameters
    ----------
    text : str
        The file's content.
    path : str or Path, optional
        For error messages.

    Returns
    -------
    dict of str to str
        ``{trial_id: description}`` in file order; ids in canonical form.

    Raises
    ------
    CmuIndexError
        If a trial id appears twice or there is no trial line at all.
    """
    trials: dict[str, str] = {}
    first_line: dict[str, int] = {}
    for number, line in enumerate(text.split("\n"), start=1):
        match = _TRIAL_LINE.fullmatch(line.strip())
        if match is None:
            continue
        trial = normalize_trial_id(match.group(1))
        if trial in trials:
            raise CmuIndexError(
                f"expected each trial once, {trial} is already on line {first_line[trial]}",
                path=path,
                line=number,
                token=trial,
            )
        trials[trial] = _clean(match.group(2) or "")
        first_line[trial] = number
    if not trials:
        raise CmuIndexError(
            "expected trial lines like '10_01<TAB>soccer - kick ball', found none", path=path
        )
    return trials


def parse_cmu_subjects(text: str) -> dict[int, str]:
    """Subject descriptions (``Subject #10 (kick soccer ball)`` lines) by subject number."""
    subjects = {}
    for line in text.split("\n"):
        match = _SUBJECT_LINE.fullmatch(line.strip())
        if match is not None:
            subjects[int(match.group(1))] = _clean(match.group(2) or "")
    return subjects


def read_cmu_index(path: str | Path | None = None) -> dict[str, str]:
    """Read the trial listing.

    Parameters
    ----------
    path : str or Path, optional
        Default: :func:`default_index_path`.

    Returns
    -------
    dict of str to str
        ``{trial_id: description}``, e.g. ``{"10_01": "soccer - kick ball", ...}``.
    """
    path = default_index_path() if path is None else Path(path)
    return parse_cmu_index(_read(path), path)


def default_index_path(data_dir: str | Path | None = None) -> Path:
    """``<data>/cmu/cmu-mocap-index-text.txt``, the data directory resolved as usual.

    Parameters
    ----------
    data_dir : str or Path, optional
        An explicit data directory (``--data``); see :func:`puppetcap.paths.resolve_data_dir`.
    """
    return resolve_data_dir(data_dir) / "cmu" / INDEX_NAME


def trials_of_subjects(index: Mapping[str, str], subjects: Iterable[int]) -> list[str]:
    """Return the trial ids of the given subjects, in index order.

    Raises
    ------
    DataError
        If a subject has no trial in the index.
    """
    wanted = list(dict.fromkeys(subjects))
    by_subject: dict[int, list[str]] = {s: [] for s in wanted}
    for trial in index:
        subject = subject_of(trial)
        if subject in by_subject:
            by_subject[subject].append(trial)
    for subject, trials in by_subject.items():
        if not trials:
            raise DataError(f"subject {subject} has no trials in the CMU index", token=str(subject))
    return [t for s in wanted for t in by_subject[s]]


def _sort_key(trial: str) -> tuple[int, int]:
    subject, number = trial.split("_")
    return int(subject), int(number)


def write_labels(path: str | Path, labels: Mapping[str, str]) -> None:
    """Write ``labels.tsv`` (atomically): header, then ``trial<TAB>description`` lines."""
    rows = [LABELS_HEADER] + [f"{t}\t{_clean(labels[t])}" for t in sorted(labels, key=_sort_key)]
    atomic_write_text(path, "\n".join(rows) + "\n")


def read_labels(path: str | Path) -> dict[str, str]:
    """Read a ``labels.tsv`` written by :func:`write_labels`.

    Raises
    ------
    CmuIndexError
        If the header or a line is malformed.
    """
    lines = _read(Path(path)).split("\n")
    if lines[0].rstrip("\r") != LABELS_HEADER:
        raise CmuIndexError(
            f"expected the header {LABELS_HEADER!r}, found {lines[0][:40]!r}", path=path, line=1
        )
    labels = {}
    for number, line in enumerate(lines[1:], start=2):
        line = line.rstrip("\r")
        if not line:
            continue
        trial, tab, description = line.partition("\t")
        if not tab or _TRIAL_ID.fullmatch(trial) is None:
            raise CmuIndexError(
                f"expected 'trial<TAB>description', found {line[:40]!r}",
                path=path,
                line=number,
                token=trial,
            )
        labels[normalize_trial_id(trial)] = description
    return labels


def _clean(text: str) -> str:
    return " ".join(text.split())


def _read(path: Path) -> str:
    return path.read_bytes().decode("utf-8", errors="replace")
