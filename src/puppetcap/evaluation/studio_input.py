"""Synthetic puppet input observed through the virtual studio and the real tracker.

``eval retrieval --via studio``: the joint angles :func:`puppetcap.evaluation.retrieval.
synthesise_input` makes for a clip pose the rig's puppet in the virtual studio
(:meth:`puppetcap.sim.studio.Studio.from_joint_angles`, the root at the rig's rest
position, the camera placed in front of the puppet so it fills the view), every frame is
rendered in memory (no files) and goes through the real frames-to-angles pipeline
(:class:`puppetcap.pipeline.PuppetPipeline`: ArUco detection, IPPE, then the pose
stage with its occlusion recovery):

``keyframe``
    each key pose is a still (no motion blur) tracked on its own: the pipeline is reset
    before every still, no smoothing, every frame solved with
    :func:`puppetcap.pose.solve_pose`;
``continuous``
    one frame per input pose (the studio films at the input's rate, with motion blur),
    tracked as a video: One Euro smoothing and the pose stage's
    :class:`~puppetcap.pose.continuous.PoseTracker`.

The continuous query is the recorded track as ``puppetcap search`` and the studio's Find
take it from a track file: with the tracker's own (One Euro) smoothing, and no more unless
asked (``smooth``: :func:`puppetcap.pose.smoothing.smooth_recorded_angles`, as ``puppetcap
search --smooth``); key poses are single frames and are not smoothed.

``occlude`` markers (never the root's) are covered in the render by the studio's
occluders, chosen at random per key pose or once for a continuous query, as
:func:`~puppetcap.evaluation.retrieval.observe_direct` hides them. The root's angles are
turned from the camera frame into the world frame with the studio's camera pose (what a
levelled, calibrated webcam gives). Joints the tracker cannot determine are unknown (NaN).

The puppet filmed may be a multi-face rig with the same segments and joints (e.g.
``humanoid-10x2`` for a ``humanoid-10`` database: the angles are the same), and the
studio may film it with two cameras (``cameras=2``: the second
:data:`~puppetcap.evaluation.tracking.SECOND_CAMERA_DEG` round the puppet, both tracked
and fused by the pipeline with their true relative pose). Covered markers are covered
segments (all their faces).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from puppetcap.evaluation.tracking import SECOND_CAMERA_DEG, SECOND_CAMERA_ELEVATION_DEG
from puppetcap.pipeline.frames import PuppetPipeline
from puppetcap.pose import JointState
from puppetcap.pose.smoothing import smooth_recorded_angles
from puppetcap.retrieval.errors import RetrievalError
from puppetcap.retrieval.features import root_angles_in_world
from puppetcap.retrieval.search import MODES, Query
from puppetcap.rig.model import Rig
from puppetcap.sim.studio import Studio, StudioSettings

FloatArray = NDArray[np.float64]

#: Studio settings of the evaluation: 640x480 (markers about 20-40 px a side), 2x2
#: supersampling, two sub-frame instants of motion blur for continuous input, interleaved
#: over each pixel's samples (stills have no blur).
DEFAULT_SETTINGS = StudioSettings(width=640, height=480, blur_samples=2, supersample=2)


@dataclass(frozen=True, eq=False)
class StudioObservation:
    """What the tracker made of the rendered puppet input.

    Attributes
    ----------
    angles : ndarray, shape (n_frames, n_segments, 3), radians
        Rig joint angles; the root's relative to the world (y up); NaN where unknown.
    states : ndarray, shape (n_frames, n_segments), int (JointState)
        Per-joint state from the pose stage.
    hidden : ndarray, shape (n_frames, n_segments), bool
        Markers covered in the render.
    detected : ndarray, shape (n_frames, n_segments), bool
        Markers the tracker found.
    camera_from_world : ndarray, shape (4, 4), metres
        The studio camera's pose.
    fps : float
        Frame rate of the rendered video (continuous input).
    """

    angles: FloatArray
    states: NDArray[np.int64]
    hidden: NDArray[np.bool_]
    detected: NDArray[np.bool_]
    camera_from_world: FloatArray
    fps: float = 30.0

    @property
    def known(self) -> NDArray[np.bool_]:
        """Joints with finite angles, shape (n_frames, n_segments), bool."""
        out: NDArray[np.bool_] = np.all(np.isfinite(self.angles), axis=2)
        return out

    def query(self, mode: str, rig: Rig | None = None) -> Query:
        """Return the search query: unknown joints masked out (angles zero), states kept.

        With ``rig``, continuous input is smoothed as a recorded track
        (:func:`~puppetcap.pose.smoothing.smooth_recorded_angles`); key poses never are.
        """
        known = self.known
        angles = self.angles
        if rig is not None and mode == "continuous":
            times = np.arange(len(angles)) / self.fps
            angles = smooth_recorded_angles(rig, angles, times)
        return Query(np.where(known[..., None], angles, 0.0), known, mode, self.states.copy())


def occlusion_mask(
    n_frames: int, n_segments: int, occlude: int, per_frame: bool, rng: np.random.Generator
) -> NDArray[np.bool_]:
    """``occlude`` covered markers per frame, never the root's (segment 0).

    Parameters
    ----------
    n_frames, n_segments : int
    occlude : int
        Markers covered in each frame.
    per_frame : bool
        A new random choice every frame (key poses), else one for all frames.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n_frames, n_segments), bool
    """
    if not 0 <= occlude < n_segments:
        raise RetrievalError(
            f"occlude must be between 0 and {n_segments - 1} markers, got {occlude}",
            token="occlude",
        )
    mask = np.zeros((n_frames, n_segments), dtype=bool)
    if occlude == 0:
        return mask
    choices = np.arange(1, n_segments)
    fixed = rng.choice(choices, size=occlude, replace=False)
    for f in range(n_frames):
        mask[f, rng.choice(choices, size=occlude, replace=False) if per_frame else fixed] = True
    return mask


def observe_studio(
    rig: Rig,
    puppet_angles: FloatArray,
    fps: float,
    mode: str,
    occlude: int,
    rng: np.random.Generator,
    settings: StudioSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
    cameras: int = 1,
) -> StudioObservation:
    """Render puppet input in the virtual studio and track it (see the module docstring).

    Parameters
    ----------
    rig : Rig
    puppet_angles : ndarray, shape (n_frames, n_segments, 3), radians
        Key poses or frames at ``fps`` (:func:`~puppetcap.evaluation.retrieval.
        synthesise_input`); the root's relative to the world.
    fps : float
        Rate of continuous input (the studio films at it).
    mode : {"keyframe", "continuous"}
    occlude : int
        Markers covered per frame (see :func:`occlusion_mask`).
    rng : numpy.random.Generator
        Chooses the covered markers and seeds the studio's noise.
    settings : StudioSettings, optional
        Default :data:`DEFAULT_SETTINGS` (its ``fps`` and ``seed`` are replaced).
    progress : callable, optional
        ``progress(done, total)`` after each rendered frame.
    cameras : {1, 2}
        Film with one camera or two (see the module docstring).

    Returns
    -------
    StudioObservation
    """
    if mode not in MODES:
        raise RetrievalError(f"mode must be one of {', '.join(MODES)}, got {mode!r}", token="mode")
    angles = np.asarray(puppet_angles, dtype=np.float64)
    if angles.ndim != 3 or angles.shape[1:] != (rig.n_segments, 3) or not len(angles):
        raise RetrievalError(
            f"puppet angles of shape (n_frames > 0, {rig.n_segments}, 3) expected, "
            f"got {angles.shape}"
        )
    keyframe = mode == "keyframe"
    hidden = occlusion_mask(len(angles), rig.n_segments, occlude, keyframe, rng)
    base = settings if settings is not None else DEFAULT_SETTINGS
    studio_settings = replace(base, fps=float(fps), seed=int(rng.integers(2**31)))
    if cameras == 2:
        studio_settings = replace(
            studio_settings,
            second_camera_deg=SECOND_CAMERA_DEG,
            second_camera_elevation_deg=SECOND_CAMERA_ELEVATION_DEG,
        )
    studio = Studio.from_joint_angles(
        rig, angles, fps, studio_settings, stills=keyframe, hidden=hidden
    )
    more = tuple(
        (studio.camera, studio.camera_from_world @ np.linalg.inv(camera_from_world))
        for camera_from_world in studio.cameras_from_world[1:cameras]
    )
    pipeline = PuppetPipeline(
        rig,
        studio.camera,
        smooth=not keyframe,
        fps=float(fps),
        use_prior=not keyframe,
        more_cameras=more,
    )
    n, n_seg = studio.n_frames, rig.n_segments
    solved = np.full((n, n_seg, 3), np.nan)
    states = np.full((n, n_seg), int(JointState.UNKNOWN), dtype=np.int64)
    detected = np.zeros((n, n_seg), dtype=bool)
    for images, k in studio.multi_frames(progress):
        if keyframe:
            pipeline.reset()
        frame = pipeline.process(*images)
        for view in frame.views or (frame.markers,):
            detected[k, [obs.segment for obs in view.observations]] = True
        solved[k] = frame.pose.angles
        states[k] = frame.pose.states
    solved[:, 0] = root_angles_in_world(solved[:, 0], studio.camera_from_world[:3, :3])
    unknown = states == JointState.UNKNOWN
    solved[unknown] = np.nan
    return StudioObservation(
        solved, states, studio.hidden.copy(), detected, studio.camera_from_world, float(fps)
    )


def studio_query(
    rig: Rig,
    puppet_angles: FloatArray,
    fps: float,
    mode: str,
    occlude: int,
    rng: np.random.Generator,
    settings: StudioSettings | None = None,
    smooth: bool = False,
    cameras: int = 1,
) -> Query:
    """Return the search query of puppet input seen through the studio (:func:`observe_studio`).

    ``smooth``: continuous input is also smoothed as a recorded track (the module docstring).
    """
    observation = observe_studio(
        rig, puppet_angles, fps, mode, occlude, rng, settings, cameras=cameras
    )
    return observation.query(mode, rig if smooth else None)
