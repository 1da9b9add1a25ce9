"""Getting datasets: the CMU trial index (labels) and ``puppetcap data fetch cmu``.

- :mod:`puppetcap.data.cmu_index` -- trial ids, their descriptions, ``labels.tsv``.
- :mod:`puppetcap.data.fetch` -- resumable downloads of CMU ASF/AMC files.
- :mod:`puppetcap.data.cli` -- the ``data fetch cmu`` command.
"""

from puppetcap.data.cmu_index import (
    normalize_trial_id,
    read_cmu_index,
    read_labels,
    trials_of_subjects,
)
from puppetcap.data.errors import CmuIndexError, DataError, HttpStatusError
from puppetcap.data.fetch import FetchResult, download, fetch_cmu, select_trials

__all__ = [
    "CmuIndexError",
    "DataError",
    "FetchResult",
    "HttpStatusError",
    "download",
    "fetch_cmu",
    "normalize_trial_id",
    "read_cmu_index",
    "read_labels",
    "select_trials",
    "trials_of_subjects",
]
