"""Download CMU motion capture trials (ASF/AMC) from the CMU site or a mirror.

Layout on the server (the CMU site's): ``<base>/subjects/NN/NN.asf`` and
``<base>/subjects/NN/NN_MM.amc`` (``NN`` the subject with at least two digits). Layout
written: the same flat one as the shared data's ``cmu/asfamc/``: ``<dest>/NN.asf``,
``<dest>/NN_MM.amc`` and ``<dest>/labels.tsv`` (see :mod:`puppetcap.data.cmu_index`).
The default ``dest`` is ``<cache>/cmu/asfamc`` (:func:`puppetcap.paths.cache_dir`), so
that data resolution (:func:`puppetcap.paths.resolve_data_dir`) finds the files there
once there is no shared data directory.

Safety and resuming:

- A file is downloaded to ``<name>.part`` beside its final name and renamed only once
  all the bytes the server announced have arrived, so a final name always holds a
  complete file; an existing final file is skipped.
- An existing ``.part`` is continued with an HTTP ``Range: bytes=<size>-`` request; a
  ``206`` answer is appended, a ``200`` (the server ignores ranges) starts over, a
  ``416`` means the ``.part`` is already complete (if its size is the file's size).
- A connection that drops midway is resumed the same way, up to ``retries`` times;
  then the ``.part`` stays for the next run.

The trial descriptions (labels) come from the CMU index text, looked up in this order:
an explicit file, ``<data>/cmu/cmu-mocap-index-text.txt`` (the shared data),
``<dest>/cmu-mocap-index-text.txt``, else it is downloaded from
``<base>/cmu-mocap-index-text.txt`` into ``dest``. The index also lists the trials for
``--subjects`` and ``--all``.
"""

from __future__ import annotations

import http.client
import os
import urllib.error
import urllib.request
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    DownloadColumn,
    Progress,
    TextColumn,
    TransferSpeedColumn,
)

from puppetcap import __version__
from puppetcap.data.cmu_index import (
    INDEX_NAME,
    LABELS_NAME,
    default_index_path,
    normalize_trial_id,
    read_labels,
    subject_of,
    trials_of_subjects,
    write_labels,
)
from puppetcap.data.errors import DataError, HttpStatusError
from puppetcap.paths import cache_dir

DEFAULT_BASE_URL = "http://mocap.cs.cmu.edu"
#: Read size for downloads, bytes.
CHUNK_BYTES = 1 << 16
#: Description stored for a trial that the index does not list (the index's own word).
UNKNOWN_LABEL = "Unknown"

ProgressCallback = Callable[[int, int | None], None]


def default_dest() -> Path:
    """``<cache>/cmu/asfamc``, where fetched ASF/AMC files go by default."""
    return cache_dir() / "cmu" / "asfamc"


def check_base_url(base_url: str) -> str:
    """``base_url`` without a trailing slash.

    Raises
    ------
    DataError
        If it is not an ``http://`` or ``https://`` URL.
    """
    url = base_url.strip().rstrip("/")
    if not url.startswith(("http://", "https://")) or len(url.split("://", 1)[1]) == 0:
        raise DataError(f"expected an http:// or https:// base URL, found {base_url!r}")
    return url


def asf_url(base_url: str, subject: int) -> str:
    """``<base>/subjects/NN/NN.asf``."""
    return f"{check_base_url(base_url)}/subjects/{subject:02d}/{subject:02d}.asf"


def amc_url(base_url: str, trial_id: str) -> str:
    """``<base>/subjects/NN/NN_MM.amc``."""
    trial = normalize_trial_id(trial_id)
    return f"{check_base_url(base_url)}/subjects/{subject_of(trial):02d}/{trial}.amc"


@dataclass(frozen=True)
class Download:
    """One file to fetch: where from and its final local name."""

    url: str
    path: Path


def plan_downloads(trials: Sequence[str], dest: str | Path, base_url: str) -> list[Download]:
    """Return the files for ``trials``: each subject's ASF once (first), then the AMC files.

    Parameters
    ----------
    trials : sequence of str
        Trial ids (any accepted spelling, e.g. ``"2_1"``).
    dest : str or Path
        Directory for the files.
    base_url : str

    Returns
    -------
    list of Download
    """
    dest = Path(dest)
    ids = list(dict.fromkeys(normalize_trial_id(t) for t in trials))
    subjects = list(dict.fromkeys(subject_of(t) for t in ids))
    return [Download(asf_url(base_url, s), dest / f"{s:02d}.asf") for s in subjects] + [
        Download(amc_url(base_url, t), dest / f"{t}.amc") for t in ids
    ]


def part_path(path: str | Path) -> Path:
    """Return the temporary ``<name>.part`` a download goes to before its rename."""
    path = Path(path)
    return path.with_name(path.name + ".part")


class _InterruptedError(Exception):
    """The connection ended before the announced number of bytes arrived."""


class _WrongRangeError(Exception):
    """The server resumed from another byte than asked for."""


def _content_range(value: str | None) -> tuple[int | None, int | None]:
    """``(first byte, total size)`` from ``bytes a-b/total`` or ``bytes */total``."""
    if not value or not value.startswith("bytes "):
        return None, None
    spec, _, total = value[len("bytes ") :].partition("/")
    size = int(total) if total.strip().isdigit() else None
    first = spec.split("-")[0].strip()
    return (int(first) if first.isdigit() else None), size


def _int_header(value: str | None) -> int | None:
    return int(value) if value is not None and value.strip().isdigit() else None


def download(
    url: str,
    path: str | Path,
    *,
    timeout: float = 30.0,
    retries: int = 3,
    on_progress: ProgressCallback | None = None,
) -> int:
    """Download ``url`` to ``path`` through ``path.part``, resuming what is there.

    Parameters
    ----------
    url : str
    path : str or Path
        Final file name; written only by renaming the complete ``.part``.
    timeout : float, optional
        Seconds to wait for the server on connect and on each read.
    retries : int, optional
        How many times a dropped connection is resumed within this call.
    on_progress : callable, optional
        Called as ``on_progress(bytes_so_far, total_bytes_or_None)`` while reading.

    Returns
    -------
    int
        Bytes received by this call.

    Raises
    ------
    HttpStatusError
        If the server answers with an error status (404, ...).
    DataError
        If the server cannot be reached, or the connection dropped more than
        ``retries`` times (the ``.part`` is kept for the next call).
    """
    path = Path(path)
    part = part_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    received = 0
    attempt = 0
    while True:
        have = part.stat().st_size if part.exists() else 0
        headers = {"User-Agent": f"puppetcap/{__version__}"}
        if have:
            headers["Range"] = f"bytes={have}-"
        request = urllib.request.Request(url, headers=headers)
        try:
            tally = [0]
            try:
                with urllib.request.urlopen(request, timeout=timeout) as response:
                    _receive(response, part, have, on_progress, tally)
            finally:
                received += tally[0]
            os.replace(part, path)
            return received
        except urllib.error.HTTPError as error:
            if error.code != 416 or not have:
                raise HttpStatusError(
                    f"{url}: HTTP {error.code} {error.reason}", status=error.code, token=url
                ) from None
            # Range not satisfiable: the .part is complete, or the file changed.
            _, total = _content_range(error.headers.get("Content-Range"))
            if total == have:
                os.replace(part, path)
                return received
            part.unlink()
            restart: Exception = error
        except urllib.error.URLError as error:
            reason = getattr(error.reason, "strerror", None) or error.reason
            raise DataError(f"cannot connect to {url}: {reason}", token=url) from None
        except _WrongRangeError as error:
            part.unlink()
            restart = error
        except (
            _InterruptedError,
            http.client.HTTPException,
            ConnectionError,
            TimeoutError,
        ) as error:
            restart = error
        attempt += 1
        if attempt > retries:
            size = part.stat().st_size if part.exists() else 0
            raise DataError(
                f"{url}: download interrupted ({restart or type(restart).__name__}) after "
                f"{size} bytes; run the command again to resume",
                token=url,
            )


def _receive(
    response: http.client.HTTPResponse,
    part: Path,
    have: int,
    on_progress: ProgressCallback | None,
    tally: list[int],
) -> None:
    """Write one response into ``part``, counting received bytes in ``tally[0]``."""
    if response.status == 206:
        first, total = _content_range(response.headers.get("Content-Range"))
        if first != have:
            raise _WrongRangeError(f"server sent bytes from {first}, not {have}")
        mode = "ab"
    else:
        have = 0
        total = _int_header(response.headers.get("Content-Length"))
        mode = "wb"
    with open(part, mode) as out:
        while chunk := response.read(CHUNK_BYTES):
            out.write(chunk)
            tally[0] += len(chunk)
            if on_progress is not None:
                on_progress(have + tally[0], total)
        out.flush()
        os.fsync(out.fileno())
    if total is not None and have + tally[0] != total:
        raise _InterruptedError(f"{have + tally[0]} of {total} bytes")


@dataclass
class FetchResult:
    """What :func:`fetch_cmu` did.

    Attributes
    ----------
    fetched : list of Path
        Files downloaded now.
    skipped : list of Path
        Files that were already complete.
    failed : list of tuple of (str, str)
        ``(url, reason)`` of files the server refused (e.g. 404).
    bytes_received : int
    labels_path : Path
        The ``labels.tsv`` written.
    """

    fetched: list[Path] = field(default_factory=list)
    skipped: list[Path] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)
    bytes_received: int = 0
    labels_path: Path = Path()


def find_index(
    dest: str | Path,
    base_url: str,
    *,
    index_path: str | Path | None = None,
    data_dir: str | Path | None = None,
    timeout: float = 30.0,
) -> Path:
    """Return the CMU index text to use, downloading it into ``dest`` if there is none.

    Parameters
    ----------
    dest : str or Path
    base_url : str
    index_path : str or Path, optional
        An explicit file (must exist).
    data_dir : str or Path, optional
        The ``--data`` directory, resolved by :func:`puppetcap.paths.resolve_data_dir`.
    timeout : float, optional

    Returns
    -------
    Path
    """
    if index_path is not None:
        explicit = Path(index_path)
        if not explicit.is_file():
            raise FileNotFoundError(2, "no such index file", str(explicit))
        return explicit
    for candidate in (default_index_path(data_dir), Path(dest) / INDEX_NAME):
        if candidate.is_file():
            return candidate
    target = Path(dest) / INDEX_NAME
    url = f"{check_base_url(base_url)}/{INDEX_NAME}"
    try:
        download(url, target, timeout=timeout)
    except HttpStatusError as error:
        raise DataError(
            f"no CMU trial index ({INDEX_NAME}) in the data directory and {error.message}; "
            "pass --index FILE",
            token=INDEX_NAME,
        ) from None
    return target


def fetch_cmu(
    trials: Sequence[str],
    dest: str | Path,
    index: Mapping[str, str],
    *,
    base_url: str = DEFAULT_BASE_URL,
    timeout: float = 30.0,
    retries: int = 3,
    progress: bool = True,
) -> FetchResult:
    """Download the ASF/AMC files of ``trials`` into ``dest`` and store their labels.

    Files already complete are skipped; HTTP errors on single files (e.g. 404) are
    collected and the others still fetched; ``labels.tsv`` is updated for every trial
    whose AMC file is in ``dest`` afterwards.

    Parameters
    ----------
    trials : sequence of str
        Trial ids.
    dest : str or Path
        Output directory (created).
    index : mapping of str to str
        Trial descriptions (:func:`puppetcap.data.cmu_index.read_cmu_index`).
    base_url : str, optional
    timeout : float, optional
        Seconds per connect and per read.
    retries : int, optional
        Resumes of a dropped connection per file.
    progress : bool, optional
        Show a rich progress bar on stderr (only when stderr is a terminal).

    Returns
    -------
    FetchResult

    Raises
    ------
    DataError
        If the server cannot be reached, a download keeps dropping, or some files
        failed (the message says how many and the first reason).
    """
    dest = Path(dest)
    base = check_base_url(base_url)
    plan = plan_downloads(trials, dest, base)
    result = FetchResult(labels_path=dest / LABELS_NAME)
    console = Console(stderr=True)
    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        DownloadColumn(),
        TransferSpeedColumn(),
        console=console,
        disable=not (progress and console.is_terminal),
    )
    try:
        with bar:
            for number, item in enumerate(plan, start=1):
                label = f"[{number}/{len(plan)}] {item.path.name}"
                _fetch_one(item, bar, label, timeout, retries, result)
    finally:
        _update_labels(dest, index, (normalize_trial_id(t) for t in trials))
    if result.failed:
        url, reason = result.failed[0]
        raise DataError(
            f"{len(result.failed)} of {len(plan)} files failed (first: {reason}); "
            f"{len(result.fetched)} fetched, {len(result.skipped)} already there, in {dest}",
            token=url,
        )
    return result


def _fetch_one(
    item: Download,
    bar: Progress,
    label: str,
    timeout: float,
    retries: int,
    result: FetchResult,
) -> None:
    if item.path.is_file():
        result.skipped.append(item.path)
        return
    task = bar.add_task(label, total=None)

    def show(done: int, total: int | None) -> None:
        bar.update(task, completed=done, total=total)

    try:
        result.bytes_received += download(
            item.url, item.path, timeout=timeout, retries=retries, on_progress=show
        )
        result.fetched.append(item.path)
    except HttpStatusError as error:
        result.failed.append((item.url, error.message))
    finally:
        bar.remove_task(task)


def _update_labels(dest: Path, index: Mapping[str, str], trials: Iterable[str]) -> None:
    """Merge the labels of the trials now present in ``dest`` into ``labels.tsv``."""
    path = dest / LABELS_NAME
    labels = read_labels(path) if path.is_file() else {}
    present = {t: index.get(t, UNKNOWN_LABEL) for t in trials if (dest / f"{t}.amc").is_file()}
    if present or path.is_file():
        labels.update(present)
        write_labels(path, labels)


def select_trials(
    index: Mapping[str, str],
    *,
    trials: Sequence[str] | None = None,
    subjects: Sequence[int] | None = None,
    all_trials: bool = False,
) -> list[str]:
    """Return the trial ids asked for: explicit ones, all of some subjects, or every trial.

    Exactly one of ``trials``, ``subjects`` and ``all_trials`` must be given.

    Raises
    ------
    DataError
        On a malformed trial id or a subject the index does not know.
    """
    chosen = [trials is not None, subjects is not None, all_trials]
    if sum(chosen) != 1:
        raise DataError("expected exactly one of --trials, --subjects and --all")
    if trials is not None:
        return list(dict.fromkeys(normalize_trial_id(t) for t in trials))
    if subjects is not None:
        return trials_of_subjects(index, subjects)
    return list(index)
