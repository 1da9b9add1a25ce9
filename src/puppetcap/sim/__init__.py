"""The virtual studio: the puppet rendered performing a motion, with ground truth.

Public API: :class:`StudioSettings`, :func:`render_clip` (:mod:`puppetcap.sim.studio`),
video writers and readers (:mod:`puppetcap.sim.video`).
"""
