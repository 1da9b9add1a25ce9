"""puppetcap: animate a 3D character by posing a physical puppet with printed markers.

The package follows the data flow, one sub-package per stage::

    formats -> skeleton -> rig -> capture -> pose -> motiondb -> retrieval
            -> retarget -> render -> studio

Conventions used everywhere (each module restates what it relies on):

- Lengths: metres unless a name or docstring says "file units" (motion files keep the
  units they were written in; :attr:`puppetcap.skeleton.Skeleton.metres_per_unit` converts).
- Angles: radians in every array and function; degrees only at file and user-interface
  boundaries (BVH channels, AMC values, CLI tables), and always named ``*_deg`` there.
- Rotations act on column vectors (``v_parent = parent_from_child @ v_child``); a
  transform named ``a_from_b`` maps coordinates in frame ``b`` to frame ``a``.
- Quaternions are Hamilton, scalar first: ``(w, x, y, z)``.
- Euler angles named by an order string such as ``"ZXY"`` mean the matrix
  ``Rz @ Rx @ Ry`` (intrinsic rotations, leftmost first), which is what the BVH channel
  list ``Zrotation Xrotation Yrotation`` means. Angles are stored in that order.
"""

__version__ = "0.1.0"
