"""Measuring harnesses: each stage against ground truth (the ``eval`` command group).

- :mod:`~puppetcap.evaluation.synthetic`: synthetic marker observations of a posed rig
  (virtual camera, noise model) for the pose stage's tests and evaluation;
- :mod:`~puppetcap.evaluation.occlusion`: ``eval occlusion``, joint errors with hidden markers;
- :mod:`~puppetcap.evaluation.tracking`: ``eval tracking``, the frames-to-angles pipeline on
  virtual-studio renders;
- :mod:`~puppetcap.evaluation.retrieval` and :mod:`~puppetcap.evaluation.studio_input`:
  ``eval retrieval``, leave-one-out accuracy with synthetic puppet input, observed directly
  or through the virtual studio.

This package sits above the virtual studio (``sim``) and below the web studio and the CLI.
"""
