"""The virtual studio: the puppet rendered performing a motion, with ground truth.

Public API: :class:`StudioSettings`, :class:`Studio`, :func:`save_ground_truth`
(:mod:`puppetcap.sim.studio`),
video writers and readers (:mod:`puppetcap.video`).
"""
