"""Leave-one-out retrieval accuracy with synthetic, human-like puppet input (paper Section 5).

For each database clip of the chosen classes, :func:`synthesise_input` makes puppet input
from it as a person would:

``keyframe``
    :data:`HumanModel.n_keyframes` key poses spread over a window of 2-4 s around the
    clip's most active part (:func:`_action_start`), with timing jitter (a fraction of
    the spacing), per-joint amplitude error (the deviation from the window's mean pose
    scaled by ``N(1, amplitude_sd)``), a constant per-joint offset and per-pose noise.
    Every joint is posed (a person has time to set each limb of a still puppet).
``continuous``
    about 4 s of movement around the clip's most active part, at the person's own tempo
    (a speed factor drawn from ``speed_range`` that drifts sinusoidally), moving only the
    ``limbs_at_once`` limbs that move most in the clip (two hands, two limbs); the other
    limbs hold the pose they had at the start. Offsets, amplitude error and a small
    noise as above.

The person keeps the puppet facing the camera and turns it to show its markers: the root's
heading is set per key pose (once for continuous input) to the turn, among a few, at
which the markers face the camera best (:func:`marker_visibility`); the root stays in place.
Then the puppet's markers are observed:

``direct``
    marker poses straight from the rig's forward kinematics in a camera 0.7 m in front,
    with noise (``marker_rotation_noise_deg``, ``marker_position_noise_m``);
``studio``
    rendered in memory in the virtual studio (key poses as stills, continuous input as a
    30 fps video with motion blur, hidden markers covered by the studio's occluders) and
    tracked by the real detector, tracker and pose stage
    (:mod:`puppetcap.evaluation.studio_input`); about 0.2 s per key-pose query and 4 s
    per continuous one on this machine (``benchmarks/bench_studio.py``; ``--max-clips``
    caps the clips per class).

``occlude`` markers (never the root's) are hidden, chosen at random per key pose or once
per continuous query, and the joint angles are solved with the pose stage's occlusion
recovery (:func:`puppetcap.pose.solve_poses`); joints it cannot determine are unknown in
the query. The solved root orientation (relative to the camera) is turned into one
relative to the world with the known camera
(:func:`~puppetcap.retrieval.features.root_angles_in_world`), as a level webcam facing the
puppet gives it. The query is searched with every record of the same trial excluded (the
clip itself, and its copy from another file format), and the rank of the first result of
the clip's class is recorded: top-1 and top-3 accuracy per class.

That is the ``leave-one-out`` protocol, the default. The paper's own experiment (Section
5) is the ``in-database`` protocol: people copied motions (walking, kicking, throwing) that
were in the database, so nothing is excluded, and the rank of the first result of the
clip's class is recorded (the copied clip itself counts). Leave-one-out asks more: another
clip of the class must be like the one copied.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from puppetcap.evaluation.errors import EvaluationError
from puppetcap.evaluation.settings import PROTOCOLS, VIAS
from puppetcap.evaluation.studio_input import StudioObservation, observe_studio
from puppetcap.motiondb.storage import MotionDb, MotionRecord
from puppetcap.pose import solve_poses
from puppetcap.retrieval.features import root_angles_in_world
from puppetcap.retrieval.search import Query, SearchEngine, Variant
from puppetcap.rig.geometry import segment_box
from puppetcap.rig.kinematics import (
    forward_kinematics,
    joint_rotations_from_angles,
    transform,
)
from puppetcap.rig.model import Rig
from puppetcap.sim.studio import StudioSettings
from puppetcap.skeleton.rotations import matrix_from_axis_angle

#: The paper's figures (Section 5): (class or "all", mode, hidden markers) -> (top-1, top-3).
#: Keyframe: every class 100 % without occlusion; with two hidden markers kick 95 % (its
#: right answer second), walk and throw 100 %. Continuous: 80 % / 70 % top-1 without / with
#: occlusion, always within the first three.
PAPER_FIGURES: dict[tuple[str, str, int], tuple[float, float | None]] = {
    ("walk", "keyframe", 0): (1.0, 1.0),
    ("kick", "keyframe", 0): (1.0, 1.0),
    ("throw", "keyframe", 0): (1.0, 1.0),
    ("walk", "keyframe", 2): (1.0, 1.0),
    ("kick", "keyframe", 2): (0.95, 1.0),
    ("throw", "keyframe", 2): (1.0, 1.0),
    ("all", "continuous", 0): (0.8, 1.0),
    ("all", "continuous", 2): (0.7, 1.0),
}

#: A segment covers a marker when its surface is this much nearer the camera (metres).
COVER_TOLERANCE_M = 0.002

#: Limbs a person moves as a unit, by rig segment name.
LIMBS = (
    ("chest",),
    ("upper_arm_l", "forearm_l"),
    ("upper_arm_r", "forearm_r"),
    ("thigh_l", "shin_l"),
    ("thigh_r", "shin_r"),
)


@dataclass(frozen=True)
class HumanModel:
    """How imprecise the synthetic puppeteer is (see the module docstring).

    Attributes
    ----------
    n_keyframes : int
    window_s : tuple of float, seconds
        Range of the keyframe window length.
    timing_jitter : float
        Key pose time jitter, as a fraction of the spacing between key poses.
    amplitude_sd : float
        Standard deviation of the per-joint amplitude factor.
    offset_sd_deg : float, degrees
        Standard deviation of the constant per-joint offset.
    pose_noise_deg : float, degrees
        Per key pose (or per frame, smoothed) noise.
    continuous_s : float, seconds
    speed_range : tuple of float
        Range of the tempo factor (source seconds per performed second).
    limbs_at_once : int
        Limbs moved in continuous mode.
    marker_rotation_noise_deg : float, degrees
    marker_position_noise_m : float, metres
    camera_distance_m : float, metres
    turn_to_camera : bool
        The person keeps the puppet facing the camera and turns it to show its markers:
        the root's heading is set, per key pose or once for continuous input, to the one of
        ``turn_options_deg`` that shows the markers best (:func:`marker_visibility`).
        Off: only the mean heading is removed.
    turn_options_deg : tuple of float, degrees
    turn_sd_deg : float, degrees
        How far from the chosen turn a hand holds it (normal, per key pose or query); a
        marker held exactly square to the camera is also the hardest case for planar pose
        (the IPPE ambiguity), which no hand keeps.
    """

    n_keyframes: int = 5
    window_s: tuple[float, float] = (2.0, 4.0)
    timing_jitter: float = 0.3
    amplitude_sd: float = 0.15
    offset_sd_deg: float = 6.0
    pose_noise_deg: float = 4.0
    continuous_s: float = 4.0
    speed_range: tuple[float, float] = (0.75, 1.35)
    limbs_at_once: int = 2
    marker_rotation_noise_deg: float = 1.5
    marker_position_noise_m: float = 0.002
    camera_distance_m: float = 0.7
    turn_to_camera: bool = True
    turn_options_deg: tuple[float, ...] = (-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0)
    turn_sd_deg: float = 6.0


@dataclass(frozen=True)
class EvalRow:
    """Accuracy of one (class, mode, occlusion, via, variant) cell."""

    label: str
    mode: str
    occlude: int
    via: str
    variant: str
    n: int
    top1: float
    top3: float
    protocol: str = "leave-one-out"
    #: How often each class came first (the confusion row of this cell; ``-`` for none).
    top1_classes: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        """Return the JSON row of ``eval retrieval --json``."""
        return {
            "class": self.label,
            "mode": self.mode,
            "occlude": self.occlude,
            "via": self.via,
            "variant": self.variant,
            "n": self.n,
            "top1": self.top1,
            "top3": self.top3,
            "protocol": self.protocol,
            "top1_classes": dict(self.top1_classes),
        }


@dataclass(frozen=True, eq=False)
class StudioSample:
    """One query through the studio and what it was made from (:func:`evaluate`'s observer).

    Attributes
    ----------
    label : str
        The clip's class.
    clip_id : int
        The clip's database record.
    mode : {"keyframe", "continuous"}
    occlude : int
        Hidden markers.
    rng_key : tuple of int
        The query's random generator is ``numpy.random.default_rng(list(rng_key))``: a
        generator made from it again gives the same synthetic input (and, observed directly,
        the ``--via direct`` query of this clip, seed and hidden count).
    clip_angles : ndarray, shape (n_clip_frames, n_segments, 3), radians
        The database clip, at the database's rate.
    puppet_angles : ndarray, shape (n_frames, n_segments, 3), radians
        The synthetic puppeteer's input: the truth the studio filmed (root relative to the
        world).
    observation : StudioObservation
        What the tracker made of it; ``observation.query(mode)`` is the query searched.
    exclude : frozenset of int
        Records excluded from the search (the clip's trial, leave-one-out).
    """

    label: str
    clip_id: int
    mode: str
    occlude: int
    rng_key: tuple[int, ...]
    clip_angles: np.ndarray
    puppet_angles: np.ndarray
    observation: StudioObservation
    exclude: frozenset[int]


def _dof_mask(rig: Rig) -> np.ndarray:
    """(n_segments, 3) bool: the angles each joint actually has (hinges: the first)."""
    mask = np.ones((rig.n_segments, 3), dtype=bool)
    for s, seg in enumerate(rig.segments):
        if seg.dof == 1:
            mask[s, 1:] = False
    mask[0] = False
    return mask


def _circular_mean(a: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.asarray(np.arctan2(np.sin(a).mean(axis=axis), np.cos(a).mean(axis=axis)))


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.asarray((a + np.pi) % (2.0 * np.pi) - np.pi)


def _imprecise(
    poses: np.ndarray,
    reference: np.ndarray,
    rig: Rig,
    model: HumanModel,
    rng: np.random.Generator,
    noise_deg: float,
) -> np.ndarray:
    """Amplitude error, offsets and noise on the non-root DOF angles of ``poses``."""
    mask = _dof_mask(rig)
    n_seg = rig.n_segments
    amplitude = rng.normal(1.0, model.amplitude_sd, size=(n_seg, 1))
    offset = np.radians(rng.normal(0.0, model.offset_sd_deg, size=(n_seg, 3)))
    noise = np.radians(rng.normal(0.0, noise_deg, size=poses.shape))
    changed = reference + _wrap(poses - reference) * amplitude + offset + noise
    return np.where(mask[None], changed, poses)


def _action_start(angles: np.ndarray, length: int, rng: np.random.Generator) -> int:
    """Start of a window of ``length`` frames around the clip's most active part.

    A person shows the part of a motion that makes it what it is (the kick, not the run-up):
    the window with the most joint movement (sum of absolute frame-to-frame angle changes,
    root excluded), shifted at random by up to a quarter of its length.
    """
    m = angles.shape[0]
    if length >= m:
        return 0
    speed = np.abs(_wrap(np.diff(angles[:, 1:], axis=0))).sum(axis=(1, 2))
    energy = np.convolve(speed, np.ones(length - 1), mode="valid")
    best = int(np.argmax(energy))
    shift = int(rng.integers(-(length // 4), length // 4 + 1))
    return int(np.clip(best + shift, 0, m - length))


def synthesise_input(
    angles: np.ndarray,
    fps: float,
    rig: Rig,
    mode: str,
    rng: np.random.Generator,
    model: HumanModel | None = None,
) -> np.ndarray:
    """Puppet joint angles a person would produce for a clip (see the module docstring).

    Parameters
    ----------
    angles : ndarray, shape (n_frames, n_segments, 3), radians
        The clip, at ``fps``.
    fps : float
    rig : Rig
    mode : {"keyframe", "continuous"}
    rng : numpy.random.Generator
    model : HumanModel, optional

    Returns
    -------
    ndarray, shape (n_out, n_segments, 3), radians
        Key poses, or frames at ``fps``.
    """
    model = model if model is not None else HumanModel()
    a = np.asarray(angles, dtype=np.float64)
    m = a.shape[0]
    if mode == "keyframe":
        length = min(m, int(rng.uniform(*model.window_s) * fps))
        start = _action_start(a, length, rng)
        k = model.n_keyframes
        spacing = length / k
        times = (np.arange(k) + 0.5) * spacing
        times += rng.uniform(-0.5, 0.5, size=k) * model.timing_jitter * spacing
        index = np.clip(
            np.round(start + np.sort(times)).astype(np.int64), start, start + length - 1
        )
        window = a[start : start + length]
        reference = _circular_mean(window)
        out = _imprecise(a[index], reference, rig, model, rng, model.pose_noise_deg)
    else:
        n_out = round(model.continuous_s * fps)
        speed = rng.uniform(*model.speed_range)
        t = np.arange(n_out) / fps
        drift = 1.0 + 0.15 * np.sin(2.0 * np.pi * t / rng.uniform(2.0, 5.0) + rng.uniform(0, 6.3))
        source_t = np.cumsum(speed * drift) / fps
        span = source_t[-1]
        start_t = _action_start(a, min(m, int(span * fps) + 1), rng) / fps
        frames = np.clip(start_t + source_t - source_t[0], 0.0, (m - 1) / fps) * fps
        # a clip shorter than the performance ends it: cut at the first frame at its end
        # (the person does not hold the last pose for the rest of the seconds)
        at_end = np.flatnonzero(frames >= m - 1 - 1e-6)
        frames = frames[: max(2, int(at_end[0]) + 1 if at_end.size else frames.size)]
        lo = np.floor(frames).astype(np.int64)
        hi = np.minimum(lo + 1, m - 1)
        w = (frames - lo)[:, None, None]
        poses = a[lo] + _wrap(a[hi] - a[lo]) * w
        reference = _circular_mean(poses)
        # the limbs that move most are the ones the person moves
        spread = np.ptp(_wrap(poses - reference[None]), axis=0).max(axis=1)
        limb_spread = [max(spread[rig.index(name)] for name in limb) for limb in LIMBS]
        moving = np.argsort(limb_spread)[::-1][: model.limbs_at_once]
        held = np.ones(rig.n_segments, dtype=bool)
        held[0] = False
        for limb in moving:
            for name in LIMBS[limb]:
                held[rig.index(name)] = False
        poses = np.where(held[None, :, None], poses[:1], poses)
        kernel = np.exp(-0.5 * (np.arange(-4, 5) / 2.0) ** 2)
        kernel /= kernel.sum()
        raw_noise = rng.normal(0.0, 1.0, size=poses.shape)
        smooth = np.apply_along_axis(lambda s: np.convolve(s, kernel, mode="same"), 0, raw_noise)
        out = _imprecise(poses, reference, rig, model, rng, 0.0)
        # a held limb stays put on the puppet; only the moving ones shake
        shaking = _dof_mask(rig) & ~held[:, None]
        out = out + np.radians(model.pose_noise_deg * 0.5) * smooth * shaking[None]
    out = out.copy()
    if not model.turn_to_camera:
        # the puppet faces the camera on average: remove the mean heading (YXZ: Y first)
        out[:, 0, 0] = _wrap(out[:, 0, 0] - _circular_mean(out[:, 0, 0]))
        return out
    out[:, 0, 0] = 0.0
    turns = np.radians(np.asarray(model.turn_options_deg, dtype=np.float64))
    score = np.stack([marker_visibility(rig, out, turn) for turn in turns], axis=1)
    jitter = np.radians(model.turn_sd_deg)
    if mode == "keyframe":
        best = turns[np.argmax(score, axis=1)] + rng.normal(0.0, jitter, size=out.shape[0])
    else:
        best = np.full(out.shape[0], turns[np.argmax(score.sum(axis=0))] + rng.normal(0.0, jitter))
    out[:, 0, 0] = best
    return out


def marker_visibility(rig: Rig, angles: np.ndarray, turn: float) -> np.ndarray:
    """How well the markers show to a camera on the world's +z axis, per frame.

    The sum over markers of ``clip((cos - 0.25) / 0.75, 0, 1)``, ``cos`` the cosine between
    a marker's normal and +z, with the puppet turned by ``turn`` (radians) about the
    vertical: the detector loses a marker seen at more than about 75 degrees. A marker
    behind another segment's box (the virtual studio's, :func:`puppetcap.sim.studio.
    segment_box`) along the line of sight, as a raised arm covers the chest, counts 0: the
    person sees that too.

    Returns
    -------
    ndarray, shape (n_frames,)
    """
    turned = angles.copy()
    turned[:, 0, 0] = turn
    rotations = joint_rotations_from_angles(rig, turned)
    world_from_segment = forward_kinematics(rig, rotations, np.zeros(3))
    world_from_marker = world_from_segment @ rig.segment_from_marker
    cos = world_from_marker[..., 2, 2]
    score = np.clip((cos - 0.25) / 0.75, 0.0, 1.0)
    return np.asarray((score * ~_covered(rig, world_from_segment, world_from_marker)).sum(axis=1))


def _covered(rig: Rig, world_from_segment: np.ndarray, world_from_marker: np.ndarray) -> np.ndarray:
    """(n_frames, n_markers) bool: another segment's box lies between the marker and +z.

    Lines of sight from the marker's centre and the corners of its central 90 % run along
    +z (the camera is far compared with the puppet); slab test in each box's frame. A line
    is blocked where a box's surface lies more than :data:`COVER_TOLERANCE_M` nearer the
    camera (the studio's depth test: segments touch at the joints); covered if any line is
    blocked (the detector needs the whole marker).
    """
    boxes = [segment_box(rig, s) for s in range(rig.n_segments)]
    centre = np.stack([c for c, _ in boxes])
    half = np.stack([h for _, h in boxes])
    sizes = 0.45 * np.array([seg.marker_size for seg in rig.segments])
    square = np.array([[0.0, 0.0], [-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
    local = np.zeros((rig.n_segments, len(square), 4))
    local[..., :2] = square[None] * sizes[:, None, None]
    local[..., 3] = 1.0
    start = np.einsum("fmij,mpj->fmpi", world_from_marker, local)[..., :3]
    rotation = world_from_segment[..., :3, :3]
    # ray starts and direction in every segment's frame: (frames, markers, points, segments, 3)
    relative = start[:, :, :, None, :] - world_from_segment[:, None, None, :, :3, 3]
    origin = np.einsum("fsji,fmpsj->fmpsi", rotation, relative) - centre
    direction = np.broadcast_to(rotation[:, None, None, :, 2, :], origin.shape)
    flat = np.abs(direction) < 1e-12
    safe = np.where(flat, 1.0, direction)
    # a line parallel to a slab misses the box unless it runs inside that slab
    t1 = np.where(flat, -np.inf, (-half - origin) / safe)
    t2 = np.where(flat, np.inf, (half - origin) / safe)
    outside = (flat & (np.abs(origin) > half)).any(axis=-1)
    near = np.minimum(t1, t2).max(axis=-1)
    far = np.maximum(t1, t2).min(axis=-1)
    hit = (far >= near) & (far > COVER_TOLERANCE_M) & ~outside
    own = np.eye(rig.n_segments, dtype=bool)[None, :, None, :]
    return np.asarray((hit & ~own).any(axis=(2, 3)))


def camera_from_world(model: HumanModel) -> np.ndarray:
    """Return a camera in front of the puppet looking at it, shape (4, 4), metres.

    World (rig) axes x = the puppet's left, y = up, z = towards the camera; OpenCV camera
    x right, y down, z forward: a half turn about x, the puppet ``camera_distance_m`` away.
    """
    rotation = np.diag([1.0, -1.0, -1.0])
    return transform(rotation, np.array([0.0, 0.1, model.camera_distance_m]))


def observe_direct(
    rig: Rig,
    angles: np.ndarray,
    occlude: int,
    rng: np.random.Generator,
    model: HumanModel | None = None,
    per_frame_occlusion: bool = True,
) -> np.ndarray:
    """Noisy camera_from_marker of every segment, NaN for hidden markers.

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 4, 4), metres
    """
    model = model if model is not None else HumanModel()
    n = angles.shape[0]
    rotations = joint_rotations_from_angles(rig, angles)
    world_from_segment = forward_kinematics(rig, rotations, rig.segments[0].position)
    cfm = camera_from_world(model) @ world_from_segment @ rig.segment_from_marker
    axis = rng.normal(size=(n, rig.n_segments, 3))
    angle = np.radians(rng.normal(0.0, model.marker_rotation_noise_deg, size=(n, rig.n_segments)))
    cfm = cfm.copy()
    cfm[..., :3, :3] = cfm[..., :3, :3] @ matrix_from_axis_angle(axis, angle)
    cfm[..., :3, 3] += rng.normal(0.0, model.marker_position_noise_m, size=(n, rig.n_segments, 3))
    if occlude > 0:
        choices = np.arange(1, rig.n_segments)
        fixed = rng.choice(choices, size=occlude, replace=False)
        for f in range(n):
            hidden = (
                rng.choice(choices, size=occlude, replace=False) if per_frame_occlusion else fixed
            )
            cfm[f, hidden] = np.nan
    return np.asarray(cfm)


def puppet_query(
    rig: Rig,
    angles: np.ndarray,
    fps: float,
    mode: str,
    occlude: int,
    via: str,
    rng: np.random.Generator,
    model: HumanModel | None = None,
    puppet_rig: Rig | None = None,
    cameras: int = 1,
    settings: StudioSettings | None = None,
) -> Query:
    """Synthesise puppet input for a clip, observe it, solve it: the query it gives.

    ``puppet_rig`` (via the studio): the puppet filmed, if not ``rig`` (same segments and
    joints, e.g. a multi-face rig); ``cameras``: the studio's cameras (1 or 2);
    ``settings``: the studio's webcam (default
    :data:`~puppetcap.evaluation.studio_input.DEFAULT_SETTINGS`).
    """
    puppet = synthesise_input(angles, fps, rig, mode, rng, model)
    query, _ = observe_input(
        rig, puppet, fps, mode, occlude, via, rng, model, puppet_rig, cameras, settings
    )
    return query


def observe_input(
    rig: Rig,
    puppet: np.ndarray,
    fps: float,
    mode: str,
    occlude: int,
    via: str,
    rng: np.random.Generator,
    model: HumanModel | None = None,
    puppet_rig: Rig | None = None,
    cameras: int = 1,
    settings: StudioSettings | None = None,
) -> tuple[Query, StudioObservation | None]:
    """Observe synthetic puppet input (:func:`synthesise_input`) and solve it.

    The second half of :func:`puppet_query` (same arguments, ``puppet`` the input's joint
    angles, shape (n_frames, n_segments, 3), radians): the query, and via the studio what
    the tracker made of the renders (None for direct input).
    """
    if via not in VIAS:
        raise EvaluationError(f"via must be one of {', '.join(VIAS)}, got {via!r}", token="via")
    if via == "studio":
        filmed = puppet_rig if puppet_rig is not None else rig
        observation = observe_studio(
            filmed, puppet, fps, mode, occlude, rng, settings, cameras=cameras
        )
        return observation.query(mode), observation
    cfm = observe_direct(rig, puppet, occlude, rng, model, per_frame_occlusion=mode == "keyframe")
    pose = solve_poses(rig, cfm)
    solved = np.asarray(pose.angles)
    world = camera_from_world(model if model is not None else HumanModel())
    solved[:, 0] = root_angles_in_world(solved[:, 0], world[:3, :3])
    known = np.all(np.isfinite(solved), axis=2)
    states = np.asarray(pose.states)
    return Query(np.where(known[..., None], solved, 0.0), known, mode, states), None


def first_right_rank(labels: list[str], wanted: str) -> int | None:
    """1-based rank of the first ``wanted`` label, None if absent."""
    for k, label in enumerate(labels):
        if label == wanted:
            return k + 1
    return None


def evaluate(
    engine: SearchEngine,
    classes: Iterable[str],
    modes: Iterable[str],
    occlusions: Iterable[int],
    variants: Iterable[Variant],
    via: str = "direct",
    seed: int = 0,
    repeats: int = 1,
    model: HumanModel | None = None,
    progress: Callable[[], None] | None = None,
    max_clips: int | None = None,
    protocol: str = "leave-one-out",
    puppet_rig: Rig | None = None,
    cameras: int = 1,
    settings: StudioSettings | None = None,
    observer: Callable[[StudioSample], None] | None = None,
) -> list[EvalRow]:
    """Leave-one-out top-1 / top-3 accuracy (see the module docstring).

    Parameters
    ----------
    engine : SearchEngine
    classes : iterable of str
    modes : iterable of {"keyframe", "continuous"}
    occlusions : iterable of int
        Hidden markers per query.
    variants : iterable of Variant
        Every variant sees the same queries.
    via : {"direct", "studio"}
    seed : int
    repeats : int
        Queries per clip and setting.
    model : HumanModel, optional
    progress : callable, optional
        Called after each query.
    max_clips : int, optional
        At most this many clips per class (the first ones by id).
    protocol : {"leave-one-out", "in-database"}
        ``leave-one-out``: the clip's trial is excluded; ``in-database`` (the paper's):
        nothing is; either way the first result of the clip's class counts.
    puppet_rig : Rig, optional
        Via the studio: the puppet filmed, if not the database's rig; it must have the
        same segments and joints (a multi-face version of it).
    cameras : {1, 2}
        Via the studio: film with one camera or two.
    settings : StudioSettings, optional
        Via the studio: the webcam (exposure, blur ...); default
        :data:`~puppetcap.evaluation.studio_input.DEFAULT_SETTINGS`.
    observer : callable, optional
        Via the studio: called with every query's :class:`StudioSample` after its searches
        (e.g. :class:`~puppetcap.evaluation.decompose.StudioDecomposition`).

    Returns
    -------
    list of EvalRow
        One per (class, mode, occlusion, variant), classes in the order given.
    """
    if protocol not in PROTOCOLS:
        raise EvaluationError(
            f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}", token="protocol"
        )
    db: MotionDb = engine.db
    if puppet_rig is not None and (
        puppet_rig.names != engine.rig.names
        or [s.dof for s in puppet_rig.segments] != [s.dof for s in engine.rig.segments]
    ):
        raise EvaluationError(
            f"puppet rig {puppet_rig.name!r} must have the segments and joints of the "
            f"database's rig {engine.rig.name!r}",
            token="puppet-rig",
        )
    variants = list(variants)
    in_database = protocol == "in-database"
    by_class: dict[str, list[MotionRecord]] = {}
    for r in db.records:
        by_class.setdefault(r.label, []).append(r)
    trial_ids: dict[str, set[int]] = {}
    for r in db.records:
        trial_ids.setdefault(r.trial, set()).add(r.id)
    labels = {r.id: r.label for r in db.records}
    rows: list[EvalRow] = []
    for label in classes:
        clips = by_class.get(label, [])
        if max_clips is not None:
            clips = clips[:max_clips]
        for mode in modes:
            for occlude in occlusions:
                hits = {v.name: [0, 0, 0] for v in variants}
                firsts: dict[str, dict[str, int]] = {v.name: {} for v in variants}
                for clip in clips:
                    angles = np.asarray(db.angles(clip.id), dtype=np.float64)
                    for rep in range(repeats):
                        rng_key = (seed, clip.id, rep, occlude, len(mode))
                        rng = np.random.default_rng(list(rng_key))
                        puppet = synthesise_input(angles, db.fps, engine.rig, mode, rng, model)
                        query, observation = observe_input(
                            engine.rig,
                            puppet,
                            db.fps,
                            mode,
                            occlude,
                            via,
                            rng,
                            model,
                            puppet_rig=puppet_rig,
                            cameras=cameras,
                            settings=settings,
                        )
                        exclude = set() if in_database else trial_ids[clip.trial]
                        for v in variants:
                            found = engine.search(query, v, 3, exclude=exclude)
                            rank = first_right_rank([labels[m.motion_id] for m in found], label)
                            h = hits[v.name]
                            h[0] += 1
                            h[1] += rank == 1
                            h[2] += rank is not None and rank <= 3
                            first = labels[found[0].motion_id] if found else "-"
                            firsts[v.name][first] = firsts[v.name].get(first, 0) + 1
                        if observer is not None and observation is not None:
                            observer(
                                StudioSample(
                                    label,
                                    clip.id,
                                    mode,
                                    occlude,
                                    rng_key,
                                    angles,
                                    puppet,
                                    observation,
                                    frozenset(exclude),
                                )
                            )
                        if progress is not None:
                            progress()
                for v in variants:
                    n, t1, t3 = hits[v.name]
                    rows.append(
                        EvalRow(
                            label,
                            mode,
                            occlude,
                            via,
                            v.name,
                            n,
                            t1 / n if n else 0.0,
                            t3 / n if n else 0.0,
                            protocol,
                            dict(sorted(firsts[v.name].items())),
                        )
                    )
    return rows


def paper_figure(label: str, mode: str, occlude: int) -> tuple[float, float | None] | None:
    """Return the paper's (top-1, top-3) for a cell, if it reports one."""
    if (label, mode, occlude) in PAPER_FIGURES:
        return PAPER_FIGURES[(label, mode, occlude)]
    if mode == "continuous" and label in ("walk", "kick", "throw"):
        return PAPER_FIGURES.get(("all", mode, occlude))
    return None
