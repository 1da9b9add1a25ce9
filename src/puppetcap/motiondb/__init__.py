"""The motion database (stage 6): motions as rig joint angles, indexed by affected joints.

Public API:

- :func:`~puppetcap.motiondb.build.build_database`, :func:`~puppetcap.motiondb.build.add_files`
  (``puppetcap db build`` / ``db add``), :func:`~puppetcap.motiondb.storage.remove_motions`
  (``db remove``);
- :class:`~puppetcap.motiondb.storage.MotionDb` (a loaded, memory-mapped database:
  ``records``, ``frames``, ``angles(id)``, ``ranges``, ``summary()``);
- the affected-joints index :mod:`puppetcap.motiondb.index` and the coarse classes
  :mod:`puppetcap.motiondb.classes`.

Conventions: radians, the rig's joint-angle layout (Euler YXZ of ``parent_from_child``,
hinges ``(angle, 0, 0)``), one frame rate per database (30 fps by default).
"""
