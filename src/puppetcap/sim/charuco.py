"""The ChArUco calibration board filmed by a virtual camera of known intrinsics.

The board is :func:`puppetcap.capture.sheets.charuco_board` printed on white paper (half a
square of white margin), rendered by the software rasterizer
(:func:`puppetcap.render.renderer.render`) as a textured quad, then through the lens
(:func:`puppetcap.render.lens.distort_image`) with sensor noise, so a calibration from
these views can be checked against the camera that made them.

Board frame: origin at the board's centre, x along its width, y along its height, z out
of the printed face; ``camera_from_board`` maps it into the camera frame (OpenCV: x
right, y down, z forward). Lengths in metres, angles in degrees at the boundary.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.sheets import CHARUCO_SQUARE_M, CHARUCO_SQUARES, charuco_board
from puppetcap.render.lens import distort_image
from puppetcap.render.primitives import quad_mesh
from puppetcap.render.raster import Lighting, PinholeCamera
from puppetcap.render.renderer import render

#: Texture pixels per board square.
SQUARE_PX = 60
#: Grey level of the wall behind the board (0-1).
BACKGROUND = 0.45


@dataclass(frozen=True)
class BoardPose:
    """One placement of the board in front of the camera.

    Attributes
    ----------
    tilt_x_deg, tilt_y_deg : float
        Tilt about the camera's x and y axes, degrees.
    roll_deg : float
        Turn about the board's normal, degrees.
    x_m, y_m : float
        Offset of the board's centre from the optical axis, metres.
    distance_m : float
        Depth of the board's centre, metres.
    """

    tilt_x_deg: float
    tilt_y_deg: float
    roll_deg: float
    x_m: float
    y_m: float
    distance_m: float

    def camera_from_board(self) -> NDArray[np.float64]:
        """Return the board's pose in the camera frame, shape (4, 4)."""
        tilt = cv2.Rodrigues(np.radians([self.tilt_x_deg, self.tilt_y_deg, 0.0]))[0]
        roll = cv2.Rodrigues(np.radians([0.0, 0.0, self.roll_deg]))[0]
        pose = np.eye(4)
        # the printed face (board z) looks back at the camera (camera -z)
        pose[:3, :3] = tilt @ roll @ np.diag([1.0, -1.0, -1.0])
        pose[:3, 3] = [self.x_m, self.y_m, self.distance_m]
        return pose


#: Fourteen placements reaching the image's edges and corners (about 90 % of an 8x6 grid of
#: cells holds a corner), tilted 20-40 degrees about both axes.
DEFAULT_POSES: tuple[BoardPose, ...] = (
    BoardPose(30, 0, 5, -0.13, -0.02, 0.38),
    BoardPose(-30, 0, -8, 0.13, 0.02, 0.38),
    BoardPose(0, 32, 10, 0.02, -0.1, 0.4),
    BoardPose(0, -32, -5, -0.02, 0.1, 0.4),
    BoardPose(25, 25, 15, -0.13, 0.09, 0.42),
    BoardPose(-25, 25, -12, 0.13, -0.09, 0.42),
    BoardPose(25, -25, 0, 0.13, 0.09, 0.42),
    BoardPose(-25, -25, 20, -0.13, -0.09, 0.42),
    BoardPose(38, 10, -15, 0.0, 0.0, 0.36),
    BoardPose(10, -38, 8, 0.0, 0.02, 0.36),
    BoardPose(20, -20, 30, -0.07, -0.05, 0.45),
    BoardPose(-20, 20, -30, 0.07, 0.05, 0.45),
    BoardPose(-22, -18, 25, 0.07, -0.05, 0.45),
    BoardPose(22, 18, -25, -0.07, 0.05, 0.45),
)


def _board_texture() -> tuple[NDArray[np.float32], float]:
    """Return the printed board on a square sheet (RGB 0-1) and the sheet's half side, metres."""
    board = charuco_board()
    image = board.generateImage(
        (CHARUCO_SQUARES[0] * SQUARE_PX, CHARUCO_SQUARES[1] * SQUARE_PX), marginSize=0
    )
    pad = SQUARE_PX // 2
    printed = np.full((image.shape[0] + 2 * pad, image.shape[1] + 2 * pad), 255, np.uint8)
    printed[pad:-pad, pad:-pad] = image
    side = max(printed.shape)
    square = np.full((side, side, 3), 1.0, np.float32)
    y0 = (side - printed.shape[0]) // 2
    x0 = (side - printed.shape[1]) // 2
    square[y0 : y0 + printed.shape[0], x0 : x0 + printed.shape[1]] = (
        printed[..., None].astype(np.float32) / 255.0
    )
    half = 0.5 * side * CHARUCO_SQUARE_M / SQUARE_PX
    return square, half


def render_board_views(
    camera: CameraModel, poses: Sequence[BoardPose] = DEFAULT_POSES, seed: int = 0
) -> Iterator[NDArray[np.uint8]]:
    """Render the board at each pose through ``camera`` (its intrinsics and distortion).

    Parameters
    ----------
    camera : CameraModel
        The virtual camera (size, camera matrix, distortion).
    poses : sequence of BoardPose
    seed : int
        Sensor noise (sigma 1.5 grey levels).

    Yields
    ------
    ndarray, shape (height, width, 3), uint8
        BGR images.
    """
    rng = np.random.default_rng(seed)
    texture, half = _board_texture()
    light = Lighting(
        np.array([0.0, 0.0, -1.0]), ambient=1.0, intensity=0.0, specular=0.0, shadows=False
    )
    (fx, fy), (cx, cy) = camera.focal_length, camera.principal_point
    pinhole = PinholeCamera(np.eye(4), fx, fy, cx, cy, camera.width, camera.height)
    side_px = texture.shape[0]
    for pose in poses:
        quad = quad_mesh(pose.camera_from_board(), half, (-0.5, -0.5, side_px - 0.5, side_px - 0.5))
        shaded, _ = render(
            quad, pinhole, light, texture=texture, supersample=2, background=(BACKGROUND,) * 3
        )
        lensed = distort_image(shaded, camera.camera_matrix, camera.distortion)
        grey = lensed[..., 0] * 255.0 + rng.normal(0.0, 1.5, lensed.shape[:2])
        image = np.clip(grey, 0, 255).astype(np.uint8)
        yield np.repeat(image[..., None], 3, axis=2)


def moving_board_poses(
    poses: Sequence[BoardPose] = DEFAULT_POSES, hold_frames: int = 24, move_frames: int = 6
) -> list[BoardPose]:
    """Hold the board at each pose for ``hold_frames``, move it over ``move_frames`` frames.

    The move interpolates every pose parameter linearly (a smooth hand-held move); the last
    pose moves back to the first, so a looped video has no jump.
    """
    out: list[BoardPose] = []
    fields = ("tilt_x_deg", "tilt_y_deg", "roll_deg", "x_m", "y_m", "distance_m")
    for k, pose in enumerate(poses):
        out += [pose] * hold_frames
        following = poses[(k + 1) % len(poses)]
        for step in range(1, move_frames + 1):
            w = step / (move_frames + 1)
            values = [(1 - w) * getattr(pose, f) + w * getattr(following, f) for f in fields]
            out.append(BoardPose(*values))
    return out
