"""Motion retrieval (stage 7): bounded DTW with a Canberra local cost, sharded top-k search.

Public API:

- :mod:`puppetcap.retrieval.dtw`: :func:`~puppetcap.retrieval.dtw.dtw`,
  :class:`~puppetcap.retrieval.dtw.DtwOptions`, lower bounds, the batched
  :class:`~puppetcap.retrieval.dtw.ClipSet`; :mod:`puppetcap.retrieval.reference` is the
  plain implementation they are tested against;
- :mod:`puppetcap.retrieval.search`: :class:`~puppetcap.retrieval.search.SearchEngine`,
  :class:`~puppetcap.retrieval.search.Query`, the named
  :data:`~puppetcap.retrieval.search.VARIANTS` (``paper`` is the paper taken literally),
  :func:`~puppetcap.retrieval.search.search_sharded` and
  :func:`~puppetcap.retrieval.search.merge_top`;
- :mod:`puppetcap.retrieval.query` (queries from track and motion files),
  :mod:`puppetcap.evaluation.retrieval` (``puppetcap eval retrieval``),
  :mod:`puppetcap.retrieval.plots`.

Conventions: radians, the rig's joint-angle layout; scores are normalised DTW costs (lower
is better); matched segments are inclusive database frame ranges.
"""
