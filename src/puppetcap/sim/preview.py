"""Pictures of a rig's puppet from the virtual studio: where each marker goes.

:func:`render_rig_preview` films the rig's puppet (:class:`puppetcap.sim.studio.Studio`, a
clean camera: no lens distortion, noise, blur or light drift) in a pose (default its rest
pose, a humanoid's T-pose), optionally from a camera orbited about the vertical axis through
the puppet, and labels every marker with its id, segment and printed size, a leader line
from the label at the image's edge to the marker's centre.

Conventions: metres, radians in arrays, degrees at the boundary (``yaw_deg``); images are
OpenCV's BGR uint8, shape (height, width, 3); the rig's frames as in :mod:`puppetcap.rig.model`.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from puppetcap.rig.geometry import segment_outline
from puppetcap.rig.model import Rig
from puppetcap.sim.studio import Studio, StudioSettings

FloatArray = NDArray[np.float64]

_LABEL_COLOUR = (40, 40, 40)
_LINE_COLOUR = (0, 120, 255)


def preview_settings(width: int, height: int, camera_distance: float = 0.0) -> StudioSettings:
    """Return a clean camera of ``width`` x ``height`` pixels (no distortion, noise or blur)."""
    return StudioSettings(
        width=width,
        height=height,
        distortion=(0.0, 0.0, 0.0, 0.0, 0.0),
        blur_samples=1,
        noise_sigma=0.0,
        lighting_variation=0.0,
        supersample=3,
        camera_distance=camera_distance,
    )


def _puppet_centre(studio: Studio) -> FloatArray:
    """Centre of the first pose's extent (markers with margins, bones), world, metres."""
    rig, poses = studio.rig, studio.world_from_segment[0]
    points = np.concatenate(
        [
            (poses[s, :3, :3] @ segment_outline(rig, s).T).T + poses[s, :3, 3]
            for s in range(rig.n_segments)
        ]
    )
    centre: FloatArray = 0.5 * (points.min(axis=0) + points.max(axis=0))
    return centre


def _move_camera(studio: Studio, yaw_deg: float, pitch_deg: float, zoom_out: float) -> None:
    """Orbit the camera about the puppet's centre (yaw about world y, then pitch), back off."""
    centre = _puppet_centre(studio)
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.eye(4)
    turn[:3, :3] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    cp, sp = np.cos(pitch), np.sin(pitch)
    tilt = np.eye(4)
    tilt[:3, :3] = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    to_centre, back = np.eye(4), np.eye(4)
    to_centre[:3, 3], back[:3, 3] = -centre, centre
    # the camera rides the orbit: camera_from_world' = camera_from_world @ inverse(orbit)
    camera_from_world = studio.camera_from_world @ np.linalg.inv(back @ turn @ tilt @ to_centre)
    depth = float((camera_from_world[:3, :3] @ centre + camera_from_world[:3, 3])[2])
    camera_from_world[2, 3] += (zoom_out - 1.0) * depth
    studio.camera_from_world = camera_from_world


def render_rig_preview(
    rig: Rig,
    *,
    width: int = 800,
    height: int = 600,
    joint_angles: FloatArray | None = None,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    camera_distance: float = 0.0,
    zoom_out: float = 1.0,
    labels: bool = True,
) -> NDArray[np.uint8]:
    """Render the rig's puppet in one pose, its markers labelled.

    Parameters
    ----------
    rig : Rig
    width, height : int, pixels
    joint_angles : ndarray, shape (n_segments, 3), radians, optional
        Layout of :mod:`puppetcap.rig.kinematics`; default the rest pose.
    yaw_deg, pitch_deg : float, degrees
        Camera orbit about the puppet's centre (0, 0: facing its front).
    camera_distance : float, metres
        0 frames the puppet automatically (:func:`puppetcap.sim.studio.place_camera`).
    zoom_out : float
        Move the camera back to this multiple of its distance (room for the labels).
    labels : bool
        Label each marker that faces the camera (id, segment, printed size).

    Returns
    -------
    ndarray, shape (height, width, 3), uint8 BGR
    """
    angles = np.zeros((rig.n_segments, 3)) if joint_angles is None else np.asarray(joint_angles)
    settings = preview_settings(width, height, camera_distance)
    studio = Studio.from_joint_angles(rig, angles[None], 30.0, settings, stills=True)
    if yaw_deg or pitch_deg or zoom_out != 1.0:
        _move_camera(studio, yaw_deg, pitch_deg, zoom_out)
    rendered = list(studio.frames())  # the whole iteration: it completes the ground truth
    image = rendered[0][0]
    truth = studio.ground_truth
    if labels and truth is not None:
        _draw_labels(image, rig, truth.camera_from_marker[0], truth.visible[0], studio)
    return image


def _draw_labels(
    image: NDArray[Any],
    rig: Rig,
    camera_from_marker: FloatArray,
    visible: NDArray[np.bool_],
    studio: Studio,
) -> None:
    """Label each visible marker; leader lines from the label to the marker's centre.

    Markers in the image's top quarter are labelled in a row along the top edge, the others
    in columns at the left and right edges (the side nearer to them), ordered by height.
    """
    k = studio.camera.camera_matrix
    centres = camera_from_marker[:, :3, 3]
    pixels = (centres[:, :2] / centres[:, 2:3]) * np.diag(k)[:2] + k[:2, 2]
    height, width = image.shape[:2]
    scale = 0.42 * width / 800
    gap = 22 * width / 800
    shown = [s for s in range(rig.n_segments) if visible[s]]
    top = sorted((s for s in shown if pixels[s, 1] < height / 4), key=lambda s: pixels[s, 0])
    texts = {
        s: f"{rig.segments[s].marker_id} {rig.segments[s].name} "
        f"{rig.segments[s].marker_size * 1000:.0f} mm"
        for s in shown
    }
    sizes = {s: cv2.getTextSize(texts[s], cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0] for s in shown}
    # top row: two staggered lines, each label centred over its marker where there is room
    for row in (0, 1):
        chosen = top[row::2]
        lefts = _spread(
            [float(pixels[s, 0]) - sizes[s][0] / 2 for s in chosen],
            [sizes[s][0] + 0.5 * gap for s in chosen],
            width,
        )
        for s, x in zip(chosen, lefts, strict=True):
            y = int(gap * (0.8 + row))
            _label(
                image, texts[s], (int(x), y), (int(x + sizes[s][0] / 2), y + 4), pixels[s], scale
            )
    for side in (-1, 1):
        chosen = [s for s in shown if s not in top and (pixels[s, 0] >= width / 2) == (side > 0)]
        chosen.sort(key=lambda s: pixels[s, 1])
        ys = _spread([float(pixels[s, 1]) for s in chosen], [gap] * len(chosen), height)
        for s, level in zip(chosen, ys, strict=True):
            tw = sizes[s][0]
            x = 8 if side < 0 else width - 8 - tw
            anchor = (x + tw + 4, int(level)) if side < 0 else (x - 4, int(level))
            _label(image, texts[s], (x, int(level + 5 * width / 800)), anchor, pixels[s], scale)


def _label(
    image: NDArray[Any],
    text: str,
    origin: tuple[int, int],
    anchor: tuple[int, int],
    target: FloatArray,
    scale: float,
) -> None:
    """Draw ``text`` at ``origin`` and a leader line from ``anchor`` to ``target`` (pixels)."""
    point = (int(np.rint(target[0])), int(np.rint(target[1])))
    cv2.line(image, anchor, point, _LINE_COLOUR, 1, cv2.LINE_AA)
    cv2.circle(image, point, 3, _LINE_COLOUR, -1, cv2.LINE_AA)
    cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, _LABEL_COLOUR, 1, cv2.LINE_AA)


def _spread(starts: list[float], extents: list[float], limit: float) -> list[float]:
    """Move sorted positions apart so each clears the previous one's extent, within limit."""
    out: list[float] = []
    previous = [0.0, *extents[:-1]] if extents else []
    for start, prev in zip(starts, previous, strict=True):
        out.append(max(start, out[-1] + prev) if out else max(start, 4.0))
    if out:
        overflow = out[-1] + extents[-1] - limit
        if overflow > 0:
            out = [max(4.0, x - overflow) for x in out]
    return out
