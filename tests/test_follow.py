"""Following motion-blurred markers by their pattern (template_fit.follow_marker_by_template)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from puppetcap.capture import tracking
from puppetcap.capture.detect import tracking_parameters
from puppetcap.capture.dictionaries import get_dictionary
from puppetcap.capture.ippe import marker_object_points
from puppetcap.capture.template_fit import follow_marker_by_template
from puppetcap.capture.tracking import MarkerTracker
from puppetcap.pipeline.frames import PuppetPipeline
from puppetcap.rig import load_rig
from puppetcap.sim.studio import Studio, StudioSettings

SIDE_PX = 30


def _smeared_marker(
    marker_id: int, motion_px: tuple[float, float], seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """A 30 px 4x4 marker on white, moving by ``motion_px`` while the shutter is open.

    Returns the grey image and the marker's corners (ArUco order) in the middle of the
    exposure.
    """
    pattern = cv2.aruco.generateImageMarker(get_dictionary("4x4_50"), marker_id, SIDE_PX * 4)
    small = cv2.resize(pattern, (SIDE_PX, SIDE_PX), interpolation=cv2.INTER_AREA)
    still = np.full((160, 160), 230.0, np.float32)
    still[65 : 65 + SIDE_PX, 60 : 60 + SIDE_PX] = np.where(small > 128, 230.0, 25.0)
    smear = np.zeros_like(still)
    steps = np.linspace(-0.5, 0.5, 15)
    for f in steps:
        shift = np.float32([[1, 0, f * motion_px[0]], [0, 1, f * motion_px[1]]])
        smear += cv2.warpAffine(still, shift, (160, 160), borderMode=cv2.BORDER_REPLICATE)
    noise = np.random.default_rng(seed).normal(0.0, 2.0, still.shape)
    image = np.clip(smear / len(steps) + noise, 0, 255).astype(np.uint8)
    low, high = np.array([60.0, 65.0]) - 0.5, np.array([60.0, 65.0]) + SIDE_PX - 0.5
    corners = np.array([low, [high[0], low[1]], high, [low[0], high[1]]])
    return image, corners


@pytest.mark.parametrize("motion", [(8.0, 3.0), (12.0, -4.0), (-3.0, 10.0)])
def test_a_smeared_marker_the_detector_cannot_read_is_followed_to_a_fraction_of_a_pixel(
    motion: tuple[float, float],
) -> None:
    image, truth = _smeared_marker(3, motion)
    detector = cv2.aruco.ArucoDetector(get_dictionary("4x4_50"), tracking_parameters())
    ids = detector.detectMarkers(image)[1]
    assert ids is None or 3 not in ids.ravel()
    predicted = truth + np.array([3.0, -2.0])
    corners, correlation = follow_marker_by_template(
        image, predicted, "4x4_50", 3, reach_px=15.0, smear_px=np.array(motion)
    )
    assert corners is not None and correlation > 0.95
    assert np.abs(corners - truth).max() < 0.5
    # without the smear the sharp pattern matches the smear too poorly to be kept
    unsmeared, _ = follow_marker_by_template(image, predicted, "4x4_50", 3, reach_px=15.0)
    assert unsmeared is None


def test_following_keeps_nothing_it_cannot_confirm() -> None:
    image, truth = _smeared_marker(3, (8.0, 3.0))
    predicted = truth + np.array([3.0, -2.0])
    # another marker's pattern: the border matches, the code does not
    for other in (0, 1, 2, 4, 5, 6, 7):
        corners, correlation = follow_marker_by_template(
            image, predicted, "4x4_50", other, reach_px=15.0, smear_px=np.array([8.0, 3.0])
        )
        assert corners is None and correlation < 0.9
    blank = np.full_like(image, 230)
    assert follow_marker_by_template(blank, predicted, "4x4_50", 3, reach_px=15.0)[0] is None
    # the marker is not where it is looked for
    far = truth + np.array([40.0, 40.0])
    assert follow_marker_by_template(image, far, "4x4_50", 3, reach_px=6.0)[0] is None
    # too small to follow, or not a quad of numbers
    tiny = truth[0] + (truth - truth[0]) * 0.3
    assert follow_marker_by_template(image, tiny, "4x4_50", 3, reach_px=6.0)[0] is None
    assert (
        follow_marker_by_template(image, np.full((4, 2), np.nan), "4x4_50", 3, reach_px=6.0)[0]
        is None
    )


def _swinging_arms(rig, n_frames: int = 60, fps: float = 30.0) -> np.ndarray:
    """Rig angles of a puppet swinging both arms in front of itself at 1.5 Hz, radians."""
    t = np.arange(n_frames) / fps
    angles = np.zeros((n_frames, rig.n_segments, 3))
    for name, sign in (("upper_arm_l", 1.0), ("upper_arm_r", -1.0)):
        angles[:, rig.index(name), 2] = sign * (0.6 + 0.7 * np.sin(2 * np.pi * 1.5 * t))
    for name in ("forearm_l", "forearm_r"):
        angles[:, rig.index(name), 0] = 0.8 + 0.6 * np.sin(2 * np.pi * 1.5 * t + 1.0)
    return angles


def test_the_tracker_follows_fast_markers_it_would_lose(monkeypatch: pytest.MonkeyPatch) -> None:
    """A studio render of fast-swinging arms (motion blur at half-frame exposure): with
    following the tracker keeps markers it loses without, posed within a few degrees
    (the rest of their error is the half exposure they lag by: about 3 degrees here)."""
    rig = load_rig("humanoid-10")
    studio = Studio.from_joint_angles(rig, _swinging_arms(rig), 30.0, StudioSettings(seed=1))
    frames = [f for f, _ in studio.frames()]
    truth = studio.ground_truth

    def track(max_frames: int) -> tuple[int, list[float], list[float]]:
        monkeypatch.setattr(tracking, "FOLLOW_MAX_FRAMES", max_frames)
        tracker = MarkerTracker(rig, studio.camera)
        seen, followed_err, detected_err = 0, [], []
        for k, frame in enumerate(frames):
            result = tracker.process(frame)
            followed = tracker.followed_ids
            for obs in result.observations:
                true = truth.camera_from_marker[k, obs.segment, :3, :3]
                cos = (np.trace(obs.pose.camera_from_marker[:3, :3].T @ true) - 1) / 2
                err = float(np.degrees(np.arccos(np.clip(cos, -1, 1))))
                (followed_err if obs.detection.marker_id in followed else detected_err).append(err)
                seen += 1
        return seen, followed_err, detected_err

    default = tracking.FOLLOW_MAX_FRAMES
    seen_without, none_followed, _ = track(0)
    seen_with, followed_err, detected_err = track(default)
    print(
        f"markers tracked {seen_without} -> {seen_with} of {truth.visible.sum()} visible; "
        f"followed {len(followed_err)}, rotation error median {np.median(followed_err):.1f} "
        f"deg (detected {np.median(detected_err):.1f})"
    )
    assert not none_followed
    assert seen_with >= seen_without + 25
    assert len(followed_err) >= 20
    assert np.median(followed_err) < 9.0


def test_the_pipeline_finds_lost_fast_markers_again_from_the_pose_prediction(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The same swinging arms through the whole pipeline: a fast marker is followed from
    the pose stage's prediction as well as from its own last motion, and one lost for a
    few frames is looked for again, so more markers are tracked than by following last
    frame's markers from their image motion alone; the ones found again lie within a
    couple of pixels of the marker in the middle of the exposure."""
    rig = load_rig("humanoid-10")
    studio = Studio.from_joint_angles(rig, _swinging_arms(rig), 30.0, StudioSettings(seed=1))
    frames = [f for f, _ in studio.frames()]
    truth = studio.ground_truth
    camera = studio.camera
    sizes = {m.marker_id: m.size for _, m in rig.markers}
    rows = {marker_id: k for k, marker_id in enumerate(rig.all_marker_ids)}

    def true_corners(k: int, marker_id: int) -> np.ndarray:
        pose = truth.camera_from_marker[k, rows[marker_id]]
        pixels, _ = cv2.projectPoints(
            marker_object_points(sizes[marker_id]),
            cv2.Rodrigues(pose[:3, :3])[0],
            pose[:3, 3],
            camera.camera_matrix,
            camera.distortion,
        )
        return pixels.reshape(4, 2)

    def track(reacquire: int, predicted: bool) -> tuple[int, list[float]]:
        monkeypatch.setattr(tracking, "FOLLOW_REACQUIRE_FRAMES", reacquire)
        pipeline = PuppetPipeline(rig, camera, smooth=False, fps=30.0)
        if not predicted:
            expect = pipeline.markers.expect_segments
            monkeypatch.setattr(
                pipeline.markers, "expect_segments", lambda current, _predicted: expect(current)
            )
        seen, again_px = 0, []
        tracked_before: set[int] = set()
        for k, frame in enumerate(frames):
            result = pipeline.process(frame)
            followed = pipeline.markers.followed_ids
            for obs in result.markers.observations:
                seen += 1
                marker_id = obs.detection.marker_id
                if marker_id in followed and marker_id not in tracked_before:
                    # the studio's exposure is the half frame before the frame's instant
                    now, before = true_corners(k, marker_id), true_corners(k - 1, marker_id)
                    middle = now - 0.25 * (now - before)
                    again_px.append(
                        float(np.linalg.norm(obs.detection.corners - middle, axis=1).mean())
                    )
            tracked_before = {obs.detection.marker_id for obs in result.markers.observations}
        return seen, again_px

    default = tracking.FOLLOW_REACQUIRE_FRAMES
    seen_before, none_again = track(0, predicted=False)
    seen, again_px = track(default, predicted=True)
    print(
        f"markers tracked {seen_before} -> {seen} of {truth.visible.sum()} visible; found "
        f"again by following {len(again_px)}, corners {np.median(again_px):.2f} px "
        "(median) from the truth"
    )
    assert not none_again
    assert seen >= seen_before + 4
    assert len(again_px) >= 2
    assert np.median(again_px) < 2.5
