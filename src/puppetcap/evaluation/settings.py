"""The settings ``puppetcap eval retrieval`` lists in its options: pure data, cheap to import."""

from __future__ import annotations

#: How ``puppetcap eval retrieval`` observes the synthetic puppet: marker poses straight
#: from the rig, or rendered and tracked in the virtual studio
#: (see :mod:`puppetcap.evaluation.retrieval`).
VIAS = ("direct", "studio")
#: How a query's right answer is defined (see :mod:`puppetcap.evaluation.retrieval`).
PROTOCOLS = ("leave-one-out", "in-database")
