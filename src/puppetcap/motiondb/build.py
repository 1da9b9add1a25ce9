"""Build a motion database from BVH and ASF/AMC files and folders.

Per file (:func:`convert_file`):

1. read it (:func:`puppetcap.formats.io.load_motion`; an AMC takes the ``.asf`` beside it);
2. drop a leading reference pose: when the first frame's rig joint angles differ from the
   second's by more than :data:`REFERENCE_POSE_JUMP` on some joint (the CMU BVH conversion
   starts with a T-pose that is not part of the action; consecutive frames of real motion
   never jump that far);
3. resample to the database rate (slerp, :func:`puppetcap.skeleton.kinematics.resample`);
4. map it onto the rig (:func:`puppetcap.rig.joint_angles_from_motion`): angles of shape
   (n_frames, n_segments, 3), radians;
5. label it (:mod:`puppetcap.motiondb.classes`).

A file that fails (parse error, unknown skeleton, too short) is reported as a
:class:`Skipped` entry with its reason and left out; the others are stored.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppetcap.data.cmu_index import default_index_path, read_cmu_index
from puppetcap.errors import PuppetcapError
from puppetcap.formats.io import find_motion_files, load_motion
from puppetcap.motiondb.classes import Label, label_for, read_labels_csv
from puppetcap.motiondb.storage import MotionDb, NewMotion, add_motions, write_db
from puppetcap.rig import joint_angles_from_motion, load_rig
from puppetcap.rig.kinematics import EULER_ORDER
from puppetcap.rig.model import Rig
from puppetcap.skeleton.kinematics import resample
from puppetcap.skeleton.model import Motion

#: Default database frame rate, frames per second.
DEFAULT_FPS = 30.0
#: A first frame whose angles jump by more than this from the second is a reference pose.
REFERENCE_POSE_JUMP = float(np.radians(30.0))
#: Motions shorter than this after resampling are skipped (seconds).
MIN_DURATION = 0.5


@dataclass(frozen=True)
class Skipped:
    """A file left out of the database, and why."""

    path: Path
    reason: str


@dataclass(frozen=True)
class BuildReport:
    """What a build or an add did."""

    path: Path
    added: int
    skipped: tuple[Skipped, ...]


def default_cmu_index() -> dict[str, str]:
    """Return the CMU index text of the data directory, or empty if it is absent."""
    path = default_index_path()
    return read_cmu_index(path) if path.is_file() else {}


def drop_reference_pose(rig: Rig, motion: Motion) -> Motion:
    """Return the motion without a leading reference pose (see the module docstring)."""
    if motion.n_frames < 3:
        return motion
    first_two = joint_angles_from_motion(rig, motion.slice_frames(0, 2))
    jump = np.abs((first_two[1, 1:] - first_two[0, 1:] + np.pi) % (2 * np.pi) - np.pi)
    if float(np.nanmax(jump)) > REFERENCE_POSE_JUMP:
        return motion.slice_frames(1)
    return motion


def motion_angles(rig: Rig, motion: Motion, fps: float) -> np.ndarray:
    """Rig joint angles of a motion at ``fps``, reference pose dropped.

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 3), radians
    """
    motion = drop_reference_pose(rig, motion)
    if abs(motion.fps - fps) > 1e-3 * fps:
        motion = resample(motion, fps)
    angles = np.asarray(joint_angles_from_motion(rig, motion))
    if not np.all(np.isfinite(angles)):
        raise PuppetcapError("joint angles are not finite (degenerate skeleton?)")
    return angles


def convert_file(
    path: Path,
    rig: Rig,
    fps: float,
    cmu_index: Mapping[str, str],
    user_labels: Mapping[str, Label] | None = None,
) -> NewMotion:
    """Read, convert and label one motion file (see the module docstring).

    Raises
    ------
    PuppetcapError
        If the file cannot be read or mapped onto the rig, or is too short.
    """
    motion = load_motion(path)
    angles = motion_angles(rig, motion, fps)
    if angles.shape[0] < MIN_DURATION * fps:
        raise PuppetcapError(
            f"motion of at least {MIN_DURATION} s expected, got {angles.shape[0]} frames",
            path=path,
        )
    trial, label = label_for(path.stem, cmu_index, user_labels)
    return NewMotion(str(path.resolve()), trial, label.description, label.label, motion.fps, angles)


def _converted(
    files: Iterable[Path],
    rig: Rig,
    fps: float,
    cmu_index: Mapping[str, str],
    user_labels: Mapping[str, Label] | None,
    skipped: list[Skipped],
    progress: Callable[[Path], None] | None,
) -> Iterator[NewMotion]:
    for path in files:
        try:
            yield convert_file(path, rig, fps, cmu_index, user_labels)
        except (PuppetcapError, ValueError, OSError) as exc:
            if isinstance(exc, PuppetcapError):
                reason = exc.message if exc.line is None else f"line {exc.line}: {exc.message}"
            else:
                reason = str(exc) or type(exc).__name__
            skipped.append(Skipped(path, reason))
        finally:
            if progress is not None:
                progress(path)


def build_database(
    sources: Iterable[str | Path],
    output: str | Path,
    *,
    rig_name: str = "humanoid-10",
    fps: float = DEFAULT_FPS,
    labels: str | Path | None = None,
    progress: Callable[[Path], None] | None = None,
    files: list[Path] | None = None,
) -> BuildReport:
    """Build a database from motion files and folders (see the module docstring).

    Parameters
    ----------
    sources : iterable of str or Path
        Files and folders (searched recursively for ``.bvh`` and ``.amc``).
    output : str or Path
        Database directory; an existing database there is replaced once the new one is
        complete.
    rig_name : str
        Rig name or YAML path.
    fps : float
        Database frame rate.
    labels : str or Path, optional
        User labels CSV.
    progress : callable, optional
        Called with each file once it is done.
    files : list of Path, optional
        The files found in ``sources`` if the caller already listed them.

    Returns
    -------
    BuildReport
    """
    if not fps > 0:
        raise PuppetcapError(f"fps must be positive, got {fps}", token="fps")
    rig = load_rig(rig_name)
    files = find_motion_files(sources) if files is None else files
    user_labels = read_labels_csv(labels) if labels is not None else None
    skipped: list[Skipped] = []
    stream = _converted(files, rig, fps, default_cmu_index(), user_labels, skipped, progress)
    counter = _Counter(stream)
    write_db(
        output,
        counter,
        rig=rig.name,
        joint_names=rig.names,
        euler_order=EULER_ORDER,
        fps=fps,
        late_info=lambda: {"skipped": str(len(skipped))},
    )
    return BuildReport(Path(output), counter.count, tuple(skipped))


def add_files(
    db_path: str | Path,
    sources: Iterable[str | Path],
    *,
    labels: str | Path | None = None,
    progress: Callable[[Path], None] | None = None,
    files: list[Path] | None = None,
) -> BuildReport:
    """Add motion files to an existing database (same rig and rate), without a rebuild."""
    db = MotionDb(db_path)
    rig = load_rig(db.rig)
    files = find_motion_files(sources) if files is None else files
    user_labels = read_labels_csv(labels) if labels is not None else None
    skipped: list[Skipped] = []
    stream = _converted(files, rig, db.fps, default_cmu_index(), user_labels, skipped, progress)
    added = add_motions(db_path, stream)
    return BuildReport(Path(db_path), len(added), tuple(skipped))


class _Counter:
    """Counts the items of an iterator as they pass."""

    def __init__(self, items: Iterable[NewMotion]) -> None:
        self._items = iter(items)
        self.count = 0

    def __iter__(self) -> Iterator[NewMotion]:
        for item in self._items:
            self.count += 1
            yield item
