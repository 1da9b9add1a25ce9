"""The virtual studio: the rig's puppet, posed from a motion, filmed by a simulated webcam.

Scene (metres, the motion's world axes with y up; see :mod:`puppetcap.rig.mapping`):

- the puppet: each segment a flat-shaded box around its bone, the rig's real markers
  (``cv2.aruco.generateImageMarker``, with a white quiet zone) as textured squares 0.5 mm
  above the box face under them; the puppet is held in place (the root's horizontal
  travel is removed, as a hand holding a puppet in front of a webcam would);
- hidden markers are covered by an occluder box (a "hand": skin coloured, slightly larger
  than the marker, hovering a few millimetres above it);
- a pinhole camera facing the puppet's front, placed automatically so the puppet fills
  the view over the whole clip, with radial lens distortion; optionally a second camera
  (``StudioSettings.second_camera_deg``): the first turned about the vertical line through
  the centre it aims at by that azimuth (and tilted by
  ``second_camera_elevation_deg``), same lens, rendered with :meth:`Studio.multi_frames`;
- a multi-face rig's every marker is drawn on its face; a hidden segment has all its
  markers covered;
- a directional light that drifts and changes strength, shadows, motion blur (sub-frame
  instants averaged; with as many instants as the supersampling factor each is drawn at
  its share of every pixel's samples,
  :meth:`~puppetcap.render.renderer.Renderer.render_interleaved`) and sensor noise
  (Gaussian, independent for every pixel, channel and frame, drawn through a table of
  :data:`NOISE_LEVELS` quantiles).

Frames are rendered in memory by one :class:`~puppetcap.render.renderer.Renderer` per pass
over the clip (buffers kept from frame to frame, back faces culled: the puppet's boxes are
closed and its marker squares never seen from behind); the puppet's mesh is built once in
the segments' frames (:class:`PuppetGeometry`) and posed per frame.

Ground truth per frame and camera: ``camera_from_marker`` of every marker (metres, in
:attr:`puppetcap.rig.model.Rig.markers` order), whether each marker is visible (in view,
facing the camera, not covered), and the rig's joint angles (root relative to the first
camera, as the pose stage reports them).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numba
import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri

from puppetcap.capture.camera import CameraModel
from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.io_utils import atomic_write_text
from puppetcap.render.lens import distort_image
from puppetcap.render.primitives import box_mesh, quad_mesh
from puppetcap.render.raster import Lighting, Mesh, PinholeCamera, merge_meshes
from puppetcap.render.renderer import Renderer
from puppetcap.rig.geometry import QUIET_ZONE, segment_box, segment_outline
from puppetcap.rig.kinematics import (
    forward_kinematics,
    joint_angles_from_rotations,
    joint_rotations_from_angles,
    joint_rotations_from_poses,
)
from puppetcap.rig.mapping import RigPose, rig_pose_from_motion
from puppetcap.rig.model import Rig
from puppetcap.sim.errors import SimError
from puppetcap.sim.webcam import Webcam, rolling_shutter
from puppetcap.skeleton.model import Motion

FloatArray = NDArray[np.float64]

#: Row bands of the virtual webcam's rolling shutter in :meth:`Studio.frames` (each one
#: render of the whole frame).
WEBCAM_SHUTTER_BANDS = 4
_TEXTURE_CELL = 96
_SKIN = (0.86, 0.66, 0.55)


@dataclass(frozen=True)
class StudioSettings:
    """How the virtual studio films.

    Attributes
    ----------
    width, height : int, pixels
    fps : float
        Output frame rate (the motion is sampled at these times).
    horizontal_fov_deg : float
        Camera field of view, degrees.
    distortion : tuple of float
        OpenCV coefficients (k1, k2, p1, p2, k3) of the simulated lens.
    blur_samples : int
        Sub-frame renders averaged per frame (1 = no motion blur).
    shutter : float
        Exposure as a fraction of the frame interval.
    noise_sigma : float
        Sensor noise standard deviation, in 8-bit grey levels.
    lighting_variation : float
        Amplitude of the light's strength changes (0 = constant).
    supersample : int
        Anti-aliasing factor of the rasterizer.
    interleaved_blur : bool
        With as many blur samples as the supersampling factor, draw each sub-frame
        instant at its share of every pixel's samples
        (:meth:`~puppetcap.render.renderer.Renderer.render_interleaved`) instead of
        rendering each in full and averaging.
    camera_distance : float, metres
        Distance of the camera from the centre of the puppet's extent over the clip;
        0 places it automatically (:func:`place_camera`: the nearest that keeps every
        marker in view).
    seed : int
    second_camera_deg : float or None, degrees
        Film with a second camera too: the first one turned by this azimuth about the
        vertical through the puppet (positive: towards the puppet's left); None: one camera.
    second_camera_elevation_deg : float, degrees
        The second camera tilted by this about the puppet (positive: looking down on it).
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    horizontal_fov_deg: float = 60.0
    distortion: tuple[float, ...] = (-0.08, 0.02, 0.0, 0.0, 0.0)
    blur_samples: int = 2
    shutter: float = 0.5
    noise_sigma: float = 2.0
    lighting_variation: float = 0.25
    supersample: int = 2
    interleaved_blur: bool = True
    camera_distance: float = 0.0
    seed: int = 0
    second_camera_deg: float | None = None
    second_camera_elevation_deg: float = 0.0

    def camera_model(self) -> CameraModel:
        """Return the simulated camera's intrinsics (what a perfect calibration would give)."""
        f = 0.5 * self.width / np.tan(np.radians(self.horizontal_fov_deg) / 2)
        k = np.array([[f, 0, (self.width - 1) / 2], [0, f, (self.height - 1) / 2], [0, 0, 1.0]])
        return CameraModel(k, np.asarray(self.distortion, float), self.width, self.height)


def marker_texture(rig: Rig) -> tuple[NDArray[Any], dict[int, tuple[float, float, float, float]]]:
    """Return a texture atlas of the rig's markers (each with its white quiet zone).

    Returns
    -------
    texture : ndarray, shape (h, w, 3), float32 RGB in [0, 1]
    rects : dict of int to (u0, v0, u1, v1)
        Texture rectangle of each marker id, in texture pixels, including the quiet zone.
    """
    dictionary = get_dictionary(rig.marker_dictionary)
    cell = _TEXTURE_CELL
    margin = round(QUIET_ZONE * cell)
    tile = cell + 2 * margin
    ids = list(rig.all_marker_ids)
    atlas = np.ones((tile, tile * len(ids)), dtype=np.uint8) * 255
    rects: dict[int, tuple[float, float, float, float]] = {}
    for k, marker_id in enumerate(ids):
        image = cv2.aruco.generateImageMarker(dictionary, marker_id, cell, borderBits=1)
        atlas[margin : margin + cell, k * tile + margin : k * tile + margin + cell] = image
        rects[marker_id] = (k * tile - 0.5, -0.5, (k + 1) * tile - 0.5, tile - 0.5)
    rgb = np.repeat(atlas[..., None], 3, axis=2).astype(np.float32) / 255.0
    return rgb, rects


_COLOURS = ((0.78, 0.62, 0.42), (0.70, 0.52, 0.36))


class PuppetGeometry:
    """The posed puppet: boxes, marker squares, and occluders over hidden segments.

    The parts are built once in their segments' frames; :meth:`mesh` poses them with one
    matrix product per vertex. Parts of segment ``s``, in segment order: its box, each of
    its marker squares (lifted 0.2 mm along the marker's normal) and, if the segment is
    hidden, an occluder box over each of its markers (a "hand" 6 mm above the marker).

    Parameters
    ----------
    rig : Rig
    rects : dict
        From :func:`marker_texture`.
    """

    def __init__(self, rig: Rig, rects: dict[int, tuple[float, float, float, float]]) -> None:
        self._parts: list[tuple[int, bool, Mesh]] = []
        for s, seg in enumerate(rig.segments):
            centre, half = segment_box(rig, s)
            box_pose = np.eye(4)
            box_pose[:3, 3] = centre
            self._parts.append((s, False, box_mesh(box_pose, half, _COLOURS[s % 2])))
            for printed in seg.markers:
                marker = printed.segment_from_marker
                lifted = marker.copy()
                lifted[:3, 3] += 0.0002 * marker[:3, 2]
                half_quad = 0.5 * printed.size * (1 + 2 * QUIET_ZONE)
                quad = quad_mesh(lifted, half_quad, rects[printed.marker_id])
                self._parts.append((s, False, quad))
                cover = marker.copy()
                cover[:3, 3] += 0.006 * marker[:3, 2]
                size = 0.5 * printed.size * 1.35
                hand = box_mesh(cover, np.array([size, size, 0.004]), _SKIN)
                self._parts.append((s, True, hand))
        self._local: dict[frozenset[int], tuple[Mesh, NDArray[np.int64]]] = {}

    def _segment_frame_mesh(self, hidden: frozenset[int]) -> tuple[Mesh, NDArray[np.int64]]:
        """Return the mesh in segment frames and each vertex's segment (cached per hidden set)."""
        if hidden not in self._local:
            chosen = [(s, m) for s, cover, m in self._parts if not cover or s in hidden]
            owner = np.concatenate([np.full(m.positions.shape[0], s) for s, m in chosen])
            self._local[hidden] = (merge_meshes([m for _, m in chosen]), owner)
        return self._local[hidden]

    def mesh(self, world_from_segment: FloatArray, hidden: set[int] | frozenset[int]) -> Mesh:
        """Return the puppet in world coordinates.

        Parameters
        ----------
        world_from_segment : ndarray, shape (n_segments, 4, 4), metres
        hidden : set of int
            Segment indices whose marker is covered.

        Returns
        -------
        Mesh
        """
        local, owner = self._segment_frame_mesh(frozenset(hidden))
        rotation = world_from_segment[owner, :3, :3]
        positions = np.einsum("vij,vj->vi", rotation, local.positions)
        return Mesh(
            positions + world_from_segment[owner, :3, 3],
            np.einsum("vij,vj->vi", rotation, local.normals),
            local.colours,
            local.triangles,
            local.uvs,
            local.textured,
        )


def _outline_points(rig: Rig, world_from_segment: FloatArray) -> FloatArray:
    """Every segment's outline (:func:`segment_outline`) in every frame, shape (k, 3), metres."""
    m = np.asarray(world_from_segment, dtype=np.float64)
    points = []
    for s in range(rig.n_segments):
        outline = segment_outline(rig, s)
        points.append(np.einsum("fij,pj->fpi", m[:, s, :3, :3], outline) + m[:, s, None, :3, 3])
    return np.concatenate(points, axis=1).reshape(-1, 3)


def puppet_centre(rig: Rig, world_from_segment: FloatArray) -> FloatArray:
    """Centre of the puppet's extent over all frames (what the camera aims at), metres."""
    points = _outline_points(rig, world_from_segment)
    out: FloatArray = 0.5 * (points.min(axis=0) + points.max(axis=0))
    return out


def place_camera(rig: Rig, world_from_segment: FloatArray, settings: StudioSettings) -> FloatArray:
    """``camera_from_world`` looking at the puppet's front so it fills the view.

    The camera looks horizontally along the puppet's mean facing direction, at the centre
    of the puppet's extent over all frames, from the nearest distance at which every
    marker (with its quiet zone) and every bone (:func:`segment_outline`), in every frame,
    lies inside the image with a 15 % margin: a raised arm's or a kicking leg's marker stays
    in view, as a person filming keeps the puppet's markers in the picture. A positive
    ``settings.camera_distance`` replaces that distance.

    Parameters
    ----------
    rig : Rig
    world_from_segment : ndarray, shape (n_frames, n_segments, 4, 4)
    settings : StudioSettings

    Returns
    -------
    ndarray, shape (4, 4)
    """
    points = _outline_points(rig, world_from_segment)
    m = np.asarray(world_from_segment, dtype=np.float64)
    forward = m[:, 0, :3, 2].mean(axis=0)
    forward[1] = 0.0
    if np.linalg.norm(forward) < 1e-6:
        forward = np.array([0.0, 0.0, 1.0])
    forward /= np.linalg.norm(forward)
    up = np.array([0.0, 1.0, 0.0])
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    view = -forward
    right = np.cross(view, up)
    right /= np.linalg.norm(right)
    down = np.cross(view, right)
    rotation = np.stack([right, down, view])
    rel = (points - centre) @ rotation.T
    f = settings.camera_model().camera_matrix[0, 0]
    half_w, half_h = 0.5 * settings.width / f, 0.5 * settings.height / f
    margin = 1.15
    x, y, z = rel.T
    # a point's depth is distance + z: in view when |x| <= (distance + z) * half_w / margin
    reach = np.maximum(margin * np.abs(x) / half_w, margin * np.abs(y) / half_h) - z
    distance = max(float(reach.max()), float((0.05 - z).max()), 0.15)
    if settings.camera_distance > 0:
        distance = settings.camera_distance
    eye = centre - distance * view
    camera_from_world = np.eye(4)
    camera_from_world[:3, :3] = rotation
    camera_from_world[:3, 3] = -rotation @ eye
    return camera_from_world


#: Sensor noise resolution: a noise value is one of this many quantiles of the normal law.
NOISE_LEVELS = 4096


@functools.cache
def _noise_quantiles(sigma: float) -> NDArray[np.float32]:
    """Sensor noise values, grey levels: the quantiles of N(0, sigma^2), shape (NOISE_LEVELS,).

    A uniformly random code picks one, so each pixel gets an independent sample of the
    normal distribution resolved to 1/4096 in probability (tails cut at 3.5 sigma); the
    table stays in the CPU's first-level cache.
    """
    out: NDArray[np.float32] = (
        sigma * ndtri((np.arange(NOISE_LEVELS) + 0.5) / NOISE_LEVELS)
    ).astype(np.float32)
    return out


@numba.njit(cache=True, nogil=True)
def _expose_kernel(
    rgb: NDArray[Any], codes: NDArray[np.uint16], noise: NDArray[np.float32], out: NDArray[Any]
) -> None:  # pragma: no cover - compiled
    """``out`` (BGR uint8) = truncate(clip(rgb * 255 + noise, 0, 255)), codes in C order.

    The noise value of each pixel and channel is ``noise[code % len(noise)]``
    (``len(noise)`` a power of two dividing 65536, so all values are equally likely).
    """
    height, width = rgb.shape[0], rgb.shape[1]
    mask = noise.shape[0] - 1
    k = 0
    for y in range(height):
        for x in range(width):
            for c in range(3):
                value = rgb[y, x, 2 - c] * 255.0 + noise[codes[k] & mask]
                out[y, x, c] = np.uint8(min(max(value, 0.0), 255.0))
                k += 1


def _held_in_place(pose: RigPose) -> FloatArray:
    """``world_from_segment`` with the root's horizontal travel removed."""
    out = pose.world_from_segment.copy()
    travel = out[:, 0, :3, 3].copy()
    travel[:, 1] = 0.0
    travel -= travel.mean(axis=0)
    out[:, :, :3, 3] -= travel[:, None, :]
    return out


def _interpolate_poses(world_from_segment: FloatArray, times: FloatArray) -> FloatArray:
    """Poses at fractional frame indices (linear in translation, nlerp-projected rotation)."""
    n = world_from_segment.shape[0]
    t = np.clip(times, 0, n - 1)
    i0 = np.floor(t).astype(int)
    i1 = np.minimum(i0 + 1, n - 1)
    w = (t - i0)[:, None, None, None]
    mixed = (1 - w) * world_from_segment[i0] + w * world_from_segment[i1]
    u, _, vt = np.linalg.svd(mixed[..., :3, :3])
    rot = u @ vt
    flip = np.linalg.det(rot) < 0
    if np.any(flip):
        u[flip, :, -1] *= -1
        rot = u @ vt
    mixed[..., :3, :3] = rot
    return mixed


@dataclass
class ClipGroundTruth:
    """Ground truth of a rendered clip (what :func:`save_ground_truth` writes).

    Attributes
    ----------
    camera : CameraModel
    fps : float
    marker_ids : list of int
        Per marker (:attr:`~puppetcap.rig.model.Rig.markers` order: one per segment, in
        segment order, for a single-marker rig).
    segment_names : list of str
    camera_from_marker : ndarray, shape (n_frames, n_markers, 4, 4), metres
    visible : ndarray, shape (n_frames, n_markers), bool
    hidden : ndarray, shape (n_frames, n_segments), bool
        Segments covered on purpose (``--occlude``; all of a segment's markers).
    joint_angles : ndarray, shape (n_frames, n_segments, 3), radians
        Rig layout; the root relative to the first camera.
    source_frames : list of float
        Frame index in the motion (at its own rate) of each rendered frame.
    """

    camera: CameraModel
    fps: float
    marker_ids: list[int]
    segment_names: list[str]
    camera_from_marker: FloatArray
    visible: NDArray[np.bool_]
    hidden: NDArray[np.bool_]
    joint_angles: FloatArray
    source_frames: list[float] = field(default_factory=list)
    marker_segments: list[int] = field(default_factory=list)
    camera_from_world: FloatArray = field(default_factory=lambda: np.eye(4))

    def marker_hidden(self) -> NDArray[np.bool_]:
        """Covered markers, shape (n_frames, n_markers), bool (their segment is hidden)."""
        segments = self.marker_segments or list(range(self.hidden.shape[1]))
        out: NDArray[np.bool_] = self.hidden[:, segments]
        return out


def _marker_visibility(
    rig: Rig,
    camera_from_marker: FloatArray,
    depth: FloatArray,
    camera: CameraModel,
    hidden: set[int],
) -> NDArray[np.bool_]:
    """Which markers (all of the rig's, :attr:`Rig.markers` order) a detector could see.

    In view, facing the camera, not covered (``hidden``: segment indices).

    A marker counts as visible if the corners of its central 90 % lie in front of the
    camera and at least 2 pixels inside the (pinhole) image, it faces the camera (cosine
    at least 0.2), and the depth buffer shows it (not something nearer) at those corners
    and its centre.
    """
    from puppetcap.capture.ippe import marker_object_points

    height, width = depth.shape
    sizes = 0.9 * np.array([m.size for _, m in rig.markers])
    corners = marker_object_points(1.0)[None] * sizes[:, None, None]
    rotation, centre = camera_from_marker[:, :3, :3], camera_from_marker[:, :3, 3]
    samples = np.concatenate(
        [np.einsum("sij,skj->ski", rotation, corners) + centre[:, None], centre[:, None]], axis=1
    )
    candidate = np.all(samples[:, :4, 2] > 0.01, axis=1)
    candidate[np.isin(rig.marker_segments, list(hidden))] = False
    facing = np.einsum("si,si->s", rotation[:, :, 2], -centre) / np.linalg.norm(centre, axis=1)
    candidate &= facing >= 0.2
    z = np.where(samples[..., 2:3] > 0.01, samples[..., 2:3], 1.0)
    pix = samples[..., :2] / z * camera.focal_length + camera.principal_point
    inside = (pix >= 2) & (pix <= np.array([width - 3, height - 3]))
    candidate &= np.all(inside[:, :4], axis=(1, 2))
    visible = np.zeros(rig.n_markers, dtype=bool)
    uv = np.rint(pix[candidate]).astype(int)
    seen = depth[uv[..., 1], uv[..., 0]] >= samples[candidate][..., 2] - 0.002
    visible[candidate] = seen.all(axis=1)
    return visible


def second_camera(
    camera_from_world: FloatArray, centre: FloatArray, azimuth_deg: float, elevation_deg: float
) -> FloatArray:
    """``camera_from_world`` of a camera turned about the puppet from a first one.

    Parameters
    ----------
    camera_from_world : ndarray, shape (4, 4)
        The first camera.
    centre : ndarray, shape (3,), metres
        A point on the vertical (world y) axis the camera turns about.
    azimuth_deg : float, degrees
        Turn about that vertical axis (right-handed about +y).
    elevation_deg : float, degrees
        Then a tilt about the turned camera's horizontal axis through ``centre``
        (positive: the camera rises and looks down).

    Returns
    -------
    ndarray, shape (4, 4)
    """
    from puppetcap.skeleton.rotations import matrix_from_axis_angle

    world_from_camera = np.linalg.inv(camera_from_world)
    turn = np.eye(4)
    turn[:3, :3] = matrix_from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(azimuth_deg))
    about = np.eye(4)
    about[:3, 3] = centre
    back = np.eye(4)
    back[:3, 3] = -np.asarray(centre, dtype=np.float64)
    turned = about @ turn @ back @ world_from_camera
    right = turned[:3, 0]
    tilt = np.eye(4)
    tilt[:3, :3] = matrix_from_axis_angle(right, np.radians(elevation_deg))
    out = np.asarray(np.linalg.inv(about @ tilt @ back @ turned), dtype=np.float64)
    return out


class Studio:
    """A motion staged for the virtual camera.

    Parameters
    ----------
    rig : Rig
    motion : Motion
    settings : StudioSettings
    hidden_segments : tuple of int
        Segments whose markers stay covered for the whole clip.
    random_hidden : int
        Cover this many randomly chosen markers (changed once a second, or per keyframe).
    keyframes : int
        Render this many still poses sampled evenly from the motion instead of a video
        (no motion blur).
    max_frames : int
        Render at most this many frames (0 = all).
    """

    def __init__(
        self,
        rig: Rig,
        motion: Motion,
        settings: StudioSettings,
        *,
        hidden_segments: tuple[int, ...] = (),
        random_hidden: int = 0,
        keyframes: int = 0,
        max_frames: int = 0,
    ) -> None:
        pose = rig_pose_from_motion(rig, motion)
        self._stage(rig, _held_in_place(pose), motion.fps, settings, keyframes, max_frames)
        self._cover(hidden_segments, random_hidden, None)

    @classmethod
    def from_world_poses(
        cls,
        rig: Rig,
        world_from_segment: FloatArray,
        fps: float,
        settings: StudioSettings,
        *,
        stills: bool = False,
        hidden: NDArray[np.bool_] | None = None,
        hidden_segments: tuple[int, ...] = (),
        random_hidden: int = 0,
        max_frames: int = 0,
    ) -> Studio:
        """Stage a puppet pose sequence given directly (no Motion, not held in place).

        Parameters
        ----------
        rig : Rig
        world_from_segment : ndarray, shape (n_poses, n_segments, 4, 4), metres
            Segment poses in world axes (y up), e.g. from
            :func:`puppetcap.rig.kinematics.forward_kinematics`.
        fps : float
            Rate of the poses (unused with ``stills``).
        settings : StudioSettings
        stills : bool
            Render each pose as one still frame (key poses: no motion blur, random
            occlusion changed per frame) instead of a video at ``settings.fps``.
        hidden : ndarray, shape (n_frames, n_segments), bool, optional
            Markers covered in each rendered frame (one frame per pose with ``stills`` or
            ``fps == settings.fps``); replaces ``hidden_segments`` and ``random_hidden``.
        hidden_segments, random_hidden, max_frames
            As for the constructor.

        Returns
        -------
        Studio
        """
        poses = np.asarray(world_from_segment, dtype=np.float64)
        if poses.ndim != 4 or poses.shape[1:] != (rig.n_segments, 4, 4) or not len(poses):
            raise SimError(
                f"world_from_segment: expected shape (n_poses > 0, {rig.n_segments}, 4, 4), "
                f"got {poses.shape}"
            )
        studio = cls.__new__(cls)
        studio._stage(rig, poses, fps, settings, -1 if stills else 0, max_frames)
        studio._cover(hidden_segments, random_hidden, hidden)
        return studio

    @classmethod
    def from_joint_angles(
        cls,
        rig: Rig,
        joint_angles: FloatArray,
        fps: float,
        settings: StudioSettings,
        **options: Any,
    ) -> Studio:
        """Stage rig joint angles, the root at the rig's rest position.

        Parameters
        ----------
        rig : Rig
        joint_angles : ndarray, shape (n_poses, n_segments, 3), radians
            Layout of :mod:`puppetcap.rig.kinematics` (root: ``world_from_root``).
        fps : float
        settings : StudioSettings
        **options
            Keywords of :meth:`from_world_poses` (``stills``, ``hidden``, ...).

        Returns
        -------
        Studio
        """
        rotations = joint_rotations_from_angles(rig, joint_angles)
        poses = forward_kinematics(rig, rotations, rig.segments[0].position)
        return cls.from_world_poses(rig, poses, fps, settings, **options)

    def _stage(
        self,
        rig: Rig,
        world_from_segment: FloatArray,
        source_fps: float,
        settings: StudioSettings,
        keyframes: int,
        max_frames: int,
    ) -> None:
        """Frame times and camera; ``keyframes`` -1 renders every pose as a still."""
        self.rig = rig
        self.settings = settings
        self.camera = settings.camera_model()
        self.world_from_segment = world_from_segment
        self.motion_fps = source_fps
        n = world_from_segment.shape[0]
        times: NDArray[Any]
        if keyframes < 0:
            times = np.arange(n, dtype=np.float64)
            self.blur_samples = 1
        elif keyframes > 0:
            times = np.linspace(0, n - 1, keyframes + 2)[1:-1] if n > 2 else np.zeros(keyframes)
            self.blur_samples = 1
        else:
            step = source_fps / settings.fps
            times = np.arange(0, n - 1 + 1e-9, step)
            self.blur_samples = max(1, settings.blur_samples)
        if max_frames > 0:
            times = times[:max_frames]
        self.times: FloatArray = np.asarray(times, dtype=np.float64)
        self.keyframes = len(times) if keyframes < 0 else keyframes
        self.camera_from_world: FloatArray = place_camera(rig, self.world_from_segment, settings)
        #: Every camera's pose, the first one's first.
        self.cameras_from_world: list[FloatArray] = [self.camera_from_world]
        if settings.second_camera_deg is not None:
            self.cameras_from_world.append(
                second_camera(
                    self.camera_from_world,
                    puppet_centre(rig, self.world_from_segment),
                    settings.second_camera_deg,
                    settings.second_camera_elevation_deg,
                )
            )
        self.ground_truths: list[ClipGroundTruth] = []
        self.texture, self.rects = marker_texture(rig)
        self._rng = np.random.default_rng(settings.seed)
        self.ground_truth: ClipGroundTruth | None = None

    def _cover(
        self,
        hidden_segments: tuple[int, ...],
        random_hidden: int,
        hidden: NDArray[np.bool_] | None,
    ) -> None:
        """Which markers are covered in each frame (:attr:`hidden`)."""
        n, n_seg = len(self.times), self.rig.n_segments
        self.hidden = np.zeros((n, n_seg), dtype=bool)
        if hidden is not None:
            mask = np.asarray(hidden, dtype=bool)
            if mask.shape != self.hidden.shape:
                raise SimError(
                    f"hidden: expected shape {self.hidden.shape} (frames, segments), "
                    f"got {mask.shape}"
                )
            self.hidden[:] = mask
            return
        for s in hidden_segments:
            self.hidden[:, s] = True
        if random_hidden > 0:
            period = 1 if self.keyframes else max(1, round(self.settings.fps))
            for start in range(0, n, period):
                chosen = self._rng.choice(n_seg, size=min(random_hidden, n_seg), replace=False)
                self.hidden[start : start + period, chosen] = True

    @property
    def n_frames(self) -> int:
        """Number of frames :meth:`frames` yields."""
        return len(self.times)

    def camera_from_marker(self, times: FloatArray) -> FloatArray:
        """Every marker's pose at motion frame indices ``times`` (fractional), no rendering.

        Parameters
        ----------
        times : ndarray, shape (n,)
            Frame indices in the staged poses (:attr:`times` holds the rendered frames').

        Returns
        -------
        ndarray, shape (n, n_segments, 4, 4), metres
        """
        poses = _interpolate_poses(self.world_from_segment, np.asarray(times, np.float64))
        out: FloatArray = self.camera_from_world @ poses @ self.rig.segment_from_marker
        return out

    def _lighting(self, k: int) -> Lighting:
        s = self.settings
        phase = k / max(s.fps, 1.0)
        direction = self.camera_from_world[:3, :3].T @ np.array(
            [0.5 * np.sin(0.4 * phase), -0.8, -0.6 + 0.2 * np.cos(0.3 * phase)]
        )
        gain = 1.0 + s.lighting_variation * np.sin(0.7 * phase + 1.0)
        return Lighting(direction, intensity=0.75 * gain, ambient=0.4, shadow_map_size=768)

    def _expose(self, image: NDArray[Any]) -> NDArray[np.uint8]:
        """Return the sensor's 8-bit BGR frame of a linear RGB image, with fresh Gaussian noise."""
        table = _noise_quantiles(self.settings.noise_sigma)
        count = image.size
        codes = self._rng.bit_generator.random_raw(-(-count // 4)).view(np.uint16)[:count]
        frame = np.empty(image.shape, dtype=np.uint8)
        _expose_kernel(np.ascontiguousarray(image, dtype=np.float32), codes, table, frame)
        return frame

    def _render_instants(
        self,
        renderer: Renderer,
        geometry: PuppetGeometry,
        times: FloatArray,
        hidden: set[int],
        lighting: Lighting,
        *,
        interleave: bool,
    ) -> tuple[NDArray[Any], NDArray[Any], FloatArray]:
        """Render the puppet at ``times`` (motion frames): mean image, last depth, poses."""
        poses = _interpolate_poses(self.world_from_segment, times)
        meshes = [geometry.mesh(pose, hidden) for pose in poses]
        if interleave:
            image, depth = renderer.render_interleaved(meshes, lighting, texture=self.texture)
            return image, depth, poses
        s = self.settings
        accum = np.zeros((s.height, s.width, 3), dtype=np.float32)
        for mesh in meshes:
            image, depth = renderer.render(mesh, lighting, texture=self.texture)
            accum += image
        return accum / len(meshes), depth, poses

    def frames(
        self,
        progress: Callable[[int, int], None] | None = None,
        *,
        webcam: Webcam | None = None,
    ) -> Iterator[tuple[NDArray[Any], int]]:
        """Render every frame of the first camera; yields (BGR uint8 image, frame index).

        With ``webcam`` (:class:`puppetcap.sim.webcam.Webcam`) each frame goes through the
        virtual webcam instead of the studio's Gaussian sensor noise: a rolling shutter
        (:data:`WEBCAM_SHUTTER_BANDS` row bands rendered at their read-out times, the
        ground truth at the last row's), then its optics, sensor and compression.

        The ground truth is complete in :attr:`ground_truth` once the iteration ends.
        """
        for images, k in self._render(1, progress, [webcam]):
            yield images[0], k

    def multi_frames(
        self,
        progress: Callable[[int, int], None] | None = None,
        *,
        webcams: list[Webcam | None] | None = None,
    ) -> Iterator[tuple[tuple[NDArray[Any], ...], int]]:
        """Render every frame from every camera; yields (one BGR image per camera, index).

        The frames of one index are taken at the same instant. ``webcams``: one (or None)
        per camera, as for :meth:`frames`. The ground truth of camera ``c`` is in
        :attr:`ground_truths` ``[c]`` once the iteration ends.
        """
        n = len(self.cameras_from_world)
        yield from self._render(n, progress, webcams if webcams is not None else [None] * n)

    def _render(
        self,
        n_cameras: int,
        progress: Callable[[int, int], None] | None,
        webcams: list[Webcam | None],
    ) -> Iterator[tuple[tuple[NDArray[Any], ...], int]]:
        rig, s = self.rig, self.settings
        n = self.n_frames
        step = self.motion_fps / s.fps
        renderers = [
            Renderer(
                PinholeCamera(
                    camera_from_world,
                    *self.camera.focal_length,
                    *self.camera.principal_point,
                    s.width,
                    s.height,
                ),
                supersample=s.supersample,
                cull_back_faces=True,
            )
            for camera_from_world in self.cameras_from_world[:n_cameras]
        ]
        interleave = s.interleaved_blur and self.blur_samples == renderers[0].factor > 1
        geometry = PuppetGeometry(rig, self.rects)
        camera_from_marker = np.empty((n_cameras, n, rig.n_markers, 4, 4))
        visible = np.zeros((n_cameras, n, rig.n_markers), dtype=bool)
        segment_from_marker = rig.all_segment_from_marker
        marker_segments = rig.marker_segments
        offsets = (
            np.linspace(-s.shutter * step, 0.0, self.blur_samples)
            if self.blur_samples > 1
            else np.zeros(1)
        )
        for k, t in enumerate(self.times):
            hidden = set(np.flatnonzero(self.hidden[k]).tolist())
            lighting = self._lighting(k)
            images = []
            for c, renderer in enumerate(renderers):

                def render_at(
                    seconds: float,
                    t: float = t,
                    hidden: set[int] = hidden,
                    lighting: Lighting = lighting,
                    renderer: Renderer = renderer,
                ) -> tuple[NDArray[Any], NDArray[Any], FloatArray]:
                    return self._render_instants(
                        renderer,
                        geometry,
                        np.asarray(t + seconds * self.motion_fps + offsets, np.float64),
                        hidden,
                        lighting,
                        interleave=interleave,
                    )

                image, depth, poses = render_at(0.0)
                window: tuple[int, int, int, int] | None = renderer.window
                webcam = webcams[c] if c < len(webcams) else None
                if webcam is not None and webcam.settings.readout > 0:
                    # the band renders reuse the renderer's buffers: keep this instant's depth
                    depth = depth.copy()
                    window = None

                    def band(
                        seconds: float,
                        start: int,
                        stop: int,
                        render_at: Callable[..., tuple[NDArray[Any], NDArray[Any], FloatArray]] = (
                            render_at
                        ),
                    ) -> NDArray[Any]:
                        return render_at(seconds)[0]

                    image = rolling_shutter(
                        band,
                        s.height,
                        webcam.settings.readout / s.fps,
                        bands=WEBCAM_SHUTTER_BANDS,
                    )
                image = distort_image(
                    image,
                    self.camera.camera_matrix,
                    self.camera.distortion,
                    window=window,
                    background=renderer.background,
                )
                images.append(self._expose(image) if webcam is None else webcam.capture(image))
                final = poses[-1]
                camera_from_marker[c, k] = (
                    self.cameras_from_world[c] @ final[marker_segments] @ segment_from_marker
                )
                visible[c, k] = _marker_visibility(
                    rig, camera_from_marker[c, k], depth, self.camera, hidden
                )
            if progress is not None:
                progress(k + 1, n)
            yield tuple(images), k
        poses = _interpolate_poses(self.world_from_segment, self.times)
        self.ground_truths = []
        for c in range(n_cameras):
            camera_from_segment = self.cameras_from_world[c] @ poses
            angles = joint_angles_from_rotations(
                rig, joint_rotations_from_poses(rig, camera_from_segment)
            )
            self.ground_truths.append(
                ClipGroundTruth(
                    self.camera,
                    s.fps,
                    list(rig.all_marker_ids),
                    list(rig.names),
                    camera_from_marker[c],
                    visible[c],
                    self.hidden.copy(),
                    angles,
                    [float(t) for t in self.times],
                    marker_segments.tolist(),
                    self.cameras_from_world[c].copy(),
                )
            )
        self.ground_truth = self.ground_truths[0]


def ground_truth_to_dict(truth: ClipGroundTruth) -> dict[str, Any]:
    """Return the JSON form of a clip's ground truth."""
    cam = truth.camera
    frames = []
    for k in range(truth.camera_from_marker.shape[0]):
        markers = []
        segments = truth.marker_segments or list(range(len(truth.marker_ids)))
        for m, marker_id in enumerate(truth.marker_ids):
            pose = truth.camera_from_marker[k, m]
            s = segments[m]
            markers.append(
                {
                    "id": int(marker_id),
                    "segment": truth.segment_names[s],
                    "rotation": pose[:3, :3].round(9).tolist(),
                    "translation": pose[:3, 3].round(9).tolist(),
                    "visible": bool(truth.visible[k, m]),
                    "hidden": bool(truth.hidden[k, s]),
                }
            )
        frames.append(
            {
                "frame": k,
                "source_frame": truth.source_frames[k] if truth.source_frames else k,
                "markers": markers,
                "joint_angles": np.nan_to_num(truth.joint_angles[k]).round(9).tolist(),
            }
        )
    return {
        "fps": truth.fps,
        "camera": {
            "camera_matrix": cam.camera_matrix.tolist(),
            "distortion_coefficients": cam.distortion.tolist(),
            "image_width": cam.width,
            "image_height": cam.height,
        },
        "segments": truth.segment_names,
        "camera_from_world": truth.camera_from_world.round(9).tolist(),
        "angle_units": "radians",
        "frames": frames,
    }


def save_ground_truth(truth: ClipGroundTruth, path: str | Path) -> None:
    """Write a clip's ground truth as JSON (atomically)."""
    atomic_write_text(path, json.dumps(ground_truth_to_dict(truth)) + "\n")
