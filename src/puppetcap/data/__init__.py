"""Getting datasets: the CMU trial index (labels) and ``puppetcap data fetch cmu``.

- :mod:`puppetcap.data.cmu_index` -- trial ids, their descriptions, ``labels.tsv``.
- :mod:`puppetcap.data.fetch` -- resumable downloads of CMU ASF/AMC files.
- :mod:`puppetcap.data.cli` -- the ``data fetch cmu`` command.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from puppetcap.lazy import lazy_attributes

if TYPE_CHECKING:
    from puppetcap.data.cmu_index import (
        normalize_trial_id,
        read_cmu_index,
        read_labels,
        trials_of_subjects,
    )
    from puppetcap.data.errors import CmuIndexError, DataError, HttpStatusError
    from puppetcap.data.fetch import FetchResult, download, fetch_cmu, select_trials

#: Module of each public name, imported on first use (importing a submodule stays cheap).
_HOMES = {
    "normalize_trial_id": "puppetcap.data.cmu_index",
    "read_cmu_index": "puppetcap.data.cmu_index",
    "read_labels": "puppetcap.data.cmu_index",
    "trials_of_subjects": "puppetcap.data.cmu_index",
    "CmuIndexError": "puppetcap.data.errors",
    "DataError": "puppetcap.data.errors",
    "HttpStatusError": "puppetcap.data.errors",
    "FetchResult": "puppetcap.data.fetch",
    "download": "puppetcap.data.fetch",
    "fetch_cmu": "puppetcap.data.fetch",
    "select_trials": "puppetcap.data.fetch",
}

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


__getattr__ = lazy_attributes(__name__, _HOMES)
