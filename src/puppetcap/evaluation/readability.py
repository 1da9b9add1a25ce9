"""Which camera distance, exposure and light keep a puppet's markers readable in motion.

The virtual studio films the rig's puppet through the virtual webcam
(:class:`puppetcap.sim.webcam.Webcam`: defocus, shake, light-dependent noise, JPEG; a global
shutter, as the rolling shutter's row bands would render every frame four times over) and
the tracker reads the frames (:func:`puppetcap.evaluation.tracking.evaluate_tracking`, no
markers covered on purpose). Two sweeps:

- distance: the camera from the puppet at each of ``distances`` (the default exposure, half
  the frame interval, in bright light): how the markers' size in pixels sets the detection
  rate;
- exposure: at one distance, the shutter at each fraction of the frame interval in
  ``shutters``, under each light in ``lights``. The light is the signal a full-scale pixel
  collects in the default exposure relative to a bright desk lamp's
  (:attr:`~puppetcap.sim.webcam.WebcamSettings.full_well` scaled by the light and by the
  shutter's share of the default one): a shorter exposure smears the markers less but,
  with the webcam's gain raised to the same brightness, is noisier.

Per condition: the markers' apparent side (the smallest markers of the rig, median, pixels),
how far a marker's centre moves during the exposure (median and 95th percentile, pixels),
the detection and found rates and the joint angle error (degrees), as in ``eval tracking``.
Distances are from the camera to the pelvis (the root's marker), metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppetcap.evaluation.tracking import evaluate_tracking, stage_clip
from puppetcap.rig.model import Rig
from puppetcap.sim.studio import StudioSettings
from puppetcap.sim.webcam import WebcamSettings

#: Frame interval fraction of the studio's default exposure (1/60 s at 30 fps).
DEFAULT_SHUTTER = 0.5
#: Sub-frame instants averaged into each frame's motion blur in these sweeps.
BLUR_SAMPLES = 4


@dataclass(frozen=True)
class ReadabilityRow:
    """One condition of a sweep.

    Attributes
    ----------
    sweep : str
        ``"distance"`` or ``"exposure"``.
    resolution : str
        ``"640x480"``, pixels.
    distance_m : float, metres
        Median camera-to-pelvis distance over the frames.
    shutter_s : float, seconds
    light : float
        Signal relative to a bright desk lamp's (1).
    marker_px : float, pixels
        Median apparent side of the rig's smallest markers (those facing the camera).
    streak_px, streak_p95_px : float, pixels
        Median and 95th percentile of a marker centre's travel during the exposure.
    detection_rate, found_rate : float
    median_deg, p95_deg : float, degrees
    frames : int
    """

    sweep: str
    resolution: str
    distance_m: float
    shutter_s: float
    light: float
    marker_px: float
    streak_px: float
    streak_p95_px: float
    detection_rate: float
    found_rate: float
    median_deg: float
    p95_deg: float
    frames: int

    def as_dict(self) -> dict[str, float | int | str]:
        """Return the JSON row (rounded)."""
        return {
            key: (round(value, 4) if isinstance(value, float) else value)
            for key, value in self.__dict__.items()
        }


def marker_image_stats(
    rig: Rig,
    clips: list[Path],
    settings: StudioSettings,
    max_frames: int,
    first_frames: tuple[int, ...],
) -> tuple[float, float, float, float]:
    """Apparent size and motion of the markers over the clips, from the studio's poses.

    The frames are those :func:`~puppetcap.evaluation.tracking.evaluate_tracking` films
    (``first_frames`` skipped per clip).

    Returns
    -------
    distance_m : float, metres
        Median camera-to-pelvis-marker distance.
    marker_px : float, pixels
        Median apparent side of the smallest markers where they face the camera.
    streak_px, streak_p95_px : float, pixels
        Median and 95th percentile travel of marker centres during the exposure.
    """
    sizes = np.array([s.marker_size for s in rig.segments])
    smallest = np.isclose(sizes, sizes.min())
    f = settings.camera_model().focal_length
    depths, sides, streaks = [], [], []
    for path, first in zip(clips, first_frames, strict=True):
        studio = stage_clip(rig, path, 0, settings, max_frames, first)
        step = studio.motion_fps / settings.fps
        now = studio.camera_from_marker(studio.times)
        before = studio.camera_from_marker(studio.times - settings.shutter * step)
        depths.append(now[:, 0, 2, 3])
        unit = np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], float)
        local = 0.5 * sizes[:, None, None] * unit  # (n_segments, 4, 3), marker frames
        cam = np.einsum("fsij,skj->fski", now[..., :3, :3], local) + now[..., None, :3, 3]
        pix = cam[..., :2] / cam[..., 2:3] * f
        side = np.linalg.norm(pix - np.roll(pix, 1, axis=2), axis=-1).mean(axis=-1)
        facing = -np.einsum("fsi,fsi->fs", now[..., :3, 2], now[..., :3, 3]) > 0
        sides.append(side[facing & smallest[None]])
        centre = now[..., :2, 3] / now[..., 2:3, 3] * f
        centre_before = before[..., :2, 3] / before[..., 2:3, 3] * f
        streaks.append(np.linalg.norm(centre - centre_before, axis=-1).ravel())
    travel = np.concatenate(streaks)
    return (
        float(np.median(np.concatenate(depths))),
        float(np.median(np.concatenate(sides))),
        float(np.median(travel)),
        float(np.percentile(travel, 95)),
    )


def readability_sweep(
    rig: Rig,
    clips: list[Path],
    first_frames: tuple[int, ...],
    *,
    resolutions: tuple[tuple[int, int], ...] = ((640, 480),),
    distances: tuple[float, ...] = (0.35, 0.45, 0.6, 0.8, 1.0),
    exposure_distance: float = 0.45,
    shutters: tuple[float, ...] = (0.125, 0.25, 0.5, 1.0),
    lights: tuple[float, ...] = (1.0, 0.25),
    max_frames: int = 15,
    seed: int = 0,
    progress: Callable[[], None] | None = None,
) -> list[ReadabilityRow]:
    """Run both sweeps (see the module docstring); one row per condition.

    Parameters
    ----------
    rig : Rig
    clips : list of Path
        BVH or AMC clips (``max_frames`` frames of each at 30 fps).
    first_frames : tuple of int
        Per clip, the frames skipped before the filmed ones (a fast stretch of the motion).
    resolutions : tuple of (int, int), pixels
        Camera resolutions of the distance sweep (the exposure sweep uses the first).
    distances : tuple of float, metres
        Camera distances of the distance sweep (from the puppet's centre).
    exposure_distance : float, metres
        Camera distance of the exposure sweep.
    shutters : tuple of float
        Exposures as fractions of the frame interval.
    lights : tuple of float
        Light levels relative to a bright desk lamp.
    max_frames : int
    seed : int
    progress : callable, optional
        Called once per tracked frame.

    Returns
    -------
    list of ReadabilityRow
    """
    conditions = [
        ("distance", size, d, DEFAULT_SHUTTER, 1.0) for size in resolutions for d in distances
    ]
    conditions += [
        ("exposure", resolutions[0], exposure_distance, shutter, light)
        for light in lights
        for shutter in shutters
    ]
    rows = []
    for sweep, (width, height), distance, shutter, light in conditions:
        settings = StudioSettings(
            width=width,
            height=height,
            seed=seed,
            camera_distance=distance,
            shutter=shutter,
            blur_samples=BLUR_SAMPLES,
        )
        webcam = WebcamSettings(
            seed=seed, full_well=3000.0 * light * shutter / DEFAULT_SHUTTER, readout=0.0
        )
        score = evaluate_tracking(
            rig, clips, (0,), settings=settings, max_frames=max_frames, progress=progress,
            webcam=webcam, first_frames=first_frames,
        )[0]  # fmt: skip
        depth, side, streak, streak_p95 = marker_image_stats(
            rig, clips, settings, max_frames, first_frames
        )
        rows.append(
            ReadabilityRow(
                sweep,
                f"{width}x{height}",
                depth,
                shutter / settings.fps,
                light,
                side,
                streak,
                streak_p95,
                score.detection_rate,
                score.found_rate,
                score.median_deg,
                score.p95_deg,
                score.frames,
            )
        )
    return rows
