"""Seeing the puppet: printed markers, camera model and calibration, detection and tracking.

Conventions (see :mod:`puppetcap`): lengths in metres, angles in radians, column vectors,
``a_from_b`` transforms. Image coordinates are OpenCV's: pixel centres at integer
coordinates, x to the right, y down. A marker's four corners are in OpenCV ArUco order:
the marker image's top-left, top-right, bottom-right, bottom-left (clockwise on screen).
The marker frame has its origin at the marker centre, x to the right, y up the printed
image and z out of the paper towards the viewer (OpenCV's ``SOLVEPNP_IPPE_SQUARE``
convention), so ``camera_from_marker`` maps marker coordinates to camera coordinates
(x right, y down, z forward).
"""
