"""Grow a larger database from real clips: mirrored, re-timed and time-warped copies.

For measuring search at scale (``puppetcap db grow``, ``benchmarks/bench_scale.py``): a
database of CMU's full size (about 1M frames) or of 10M frames is made from the real clips
of a smaller one, never from random numbers. Each grown motion is one source clip under
three transformations, drawn from a seeded generator:

- **mirror** (every other copy): the puppet's left and right swapped. Segment frames share
  the rig's axes (x the puppet's left, y up, z forward), so the mirror ``M = diag(-1, 1, 1)``
  turns a joint rotation ``R = Ry(a) Rx(b) Rz(c)`` (Euler YXZ) into ``M R M = Ry(-a) Rx(b)
  Rz(-c)``, the root's (world-relative) too; a hinge keeps its angle (the left and right
  hinge axes are each other's mirror images) and moves to the other side. Labels and
  descriptions swap ``left`` and ``right`` (``raise-left`` becomes ``raise-right``).
- **re-timed**: played ``speed`` times as fast (0.8 to 1.25, never within 3 % of 1);
- **time-warped**: the clock runs unevenly, ``t' = t + w T / (2 pi) sin(2 pi t / T)`` over
  the clip's duration ``T`` with ``|w| <= 0.3`` (monotone), so the copy speeds up and slows
  down within the clip.

Frames are resampled by linear interpolation of the unwrapped angles at the database rate
and wrapped again. Trials are named ``{trial}~g{k}`` (``k`` the copy's number), so no two
grown motions are taken for one recording.

Conventions: radians, the rig's joint-angle layout (Euler YXZ, hinges ``(angle, 0, 0)``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppetcap.motiondb.errors import MotionDbError
from puppetcap.motiondb.shards import ShardedDb, write_sharded
from puppetcap.motiondb.storage import MotionDb, NewMotion, write_db
from puppetcap.rig import load_rig
from puppetcap.rig.model import Rig

#: Speed factors of re-timed copies.
SPEED_RANGE = (0.8, 1.25)
#: Re-timed copies are at least this far from the original speed.
MIN_SPEED_CHANGE = 0.03
#: Largest time-warp amplitude (below 1 keeps the warp monotone).
MAX_WARP = 0.3


@dataclass(frozen=True)
class Transform:
    """One grown copy's transformation (module docstring).

    Attributes
    ----------
    mirror : bool
    speed : float
        > 1 plays faster (fewer frames).
    warp : float
        Time-warp amplitude, |warp| < 1.
    """

    mirror: bool
    speed: float
    warp: float


def mirror_map(rig: Rig) -> np.ndarray:
    """Index of each segment's mirror image (``_l`` <-> ``_r``), shape (n_segments,)."""
    names = list(rig.names)
    out = np.arange(len(names))
    for k, name in enumerate(names):
        twin = re.sub(r"_l$", "_r", name) if name.endswith("_l") else re.sub(r"_r$", "_l", name)
        if twin != name:
            if twin not in names:
                raise MotionDbError(f"segment {name!r} has no mirror image {twin!r} in the rig")
            out[k] = names.index(twin)
    return out


def mirror_angles(rig: Rig, angles: np.ndarray) -> np.ndarray:
    """Joint angles of the mirrored motion (module docstring).

    Parameters
    ----------
    rig : Rig
    angles : ndarray, shape (n_frames, n_segments, 3), radians

    Returns
    -------
    ndarray, shape (n_frames, n_segments, 3), radians
    """
    a = np.asarray(angles, dtype=np.float64)[:, mirror_map(rig)].copy()
    hinge = np.array([seg.dof == 1 for seg in rig.segments])
    a[:, ~hinge, 0] *= -1.0
    a[:, ~hinge, 2] *= -1.0
    return a


def retime(angles: np.ndarray, speed: float, warp: float) -> np.ndarray:
    """Re-time a motion by ``speed`` and time-warp it by ``warp`` (module docstring).

    Parameters
    ----------
    angles : ndarray, shape (n_frames, n_segments, 3), radians
    speed : float
    warp : float

    Returns
    -------
    ndarray, shape (n_out, n_segments, 3), radians, wrapped to [-pi, pi)
    """
    a = np.unwrap(np.asarray(angles, dtype=np.float64), axis=0)
    n = a.shape[0]
    duration = max(n - 1, 1)
    n_out = max(2, round((n - 1) / speed) + 1)
    # the output clock, evenly spaced; the source time it shows, unevenly
    u = np.linspace(0.0, duration, n_out)
    t = u + warp * duration / (2.0 * np.pi) * np.sin(2.0 * np.pi * u / duration)
    t = np.clip(t, 0.0, duration)
    lo = np.minimum(np.floor(t).astype(np.int64), n - 1)
    hi = np.minimum(lo + 1, n - 1)
    frac = (t - lo)[:, None, None]
    out = a[lo] * (1.0 - frac) + a[hi] * frac
    return np.asarray((out + np.pi) % (2.0 * np.pi) - np.pi)


def _swap_sides(text: str) -> str:
    return re.sub(r"left|right", lambda m: "right" if m.group(0) == "left" else "left", text)


def draw_transform(rng: np.random.Generator, copy: int) -> Transform:
    """Draw the transformation of copy number ``copy`` (mirrored every other copy)."""
    while True:
        speed = float(np.exp(rng.uniform(np.log(SPEED_RANGE[0]), np.log(SPEED_RANGE[1]))))
        if abs(speed - 1.0) >= MIN_SPEED_CHANGE:
            break
    return Transform(copy % 2 == 0, speed, float(rng.uniform(-MAX_WARP, MAX_WARP)))


def grown_motions(
    db: MotionDb, target_frames: int, seed: int = 0, progress: Callable[[int], None] | None = None
) -> Iterator[NewMotion]:
    """Yield the motions of a grown database until it holds ``target_frames`` frames.

    The source's own motions come first, then transformed copies in rounds over the source
    clips (the last copy may pass ``target_frames``).
    """
    rig = load_rig(db.rig)
    rng = np.random.default_rng(seed)
    total = 0
    copy = 0
    records = list(db.records)
    if not records:
        raise MotionDbError("the source database has no motions", path=db.path)
    for r in records:
        if total >= target_frames:
            return
        total += r.n_frames
        if progress is not None:
            progress(total)
        yield NewMotion(r.source, r.trial, r.description, r.label, r.source_fps, db.angles(r.id))
    while total < target_frames:
        for r in records:
            if total >= target_frames:
                return
            copy += 1
            t = draw_transform(rng, copy)
            angles = np.asarray(db.angles(r.id), dtype=np.float64)
            if t.mirror:
                angles = mirror_angles(rig, angles)
            angles = retime(angles, t.speed, t.warp)
            label, description = r.label, r.description
            if t.mirror:
                label, description = _swap_sides(label), _swap_sides(description)
            total += angles.shape[0]
            if progress is not None:
                progress(total)
            yield NewMotion(
                r.source,
                f"{r.trial}~g{copy}",
                f"{description} [grown: {'mirrored, ' if t.mirror else ''}"
                f"speed {t.speed:.3f}, warp {t.warp:+.3f}]",
                label,
                r.source_fps,
                angles,
            )


def grow_database(
    source: str | Path,
    output: str | Path,
    target_frames: int,
    *,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Write a database of about ``target_frames`` frames grown from ``source``'s clips.

    Returns
    -------
    Path
    """
    if target_frames < 1:
        raise MotionDbError(f"frames >= 1 expected, got {target_frames}", token="frames")
    db = MotionDb(source)
    return write_db(
        output,
        grown_motions(db, target_frames, seed, progress),
        rig=db.rig,
        joint_names=db.joint_names,
        euler_order=db.euler_order,
        fps=db.fps,
        extra_info={"grown_from": str(Path(source).resolve()), "grown_seed": str(seed)},
    )


def grow_sharded_database(
    source: str | Path,
    output: str | Path,
    target_frames: int,
    n_shards: int,
    *,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> ShardedDb:
    """Grow straight into ``n_shards`` shards (``db grow --shards``), in one pass.

    The same motions as :func:`grow_database` (same seed, same order, same ids), each
    appended to the lightest shard as it is made (:func:`~puppetcap.motiondb.shards.
    write_sharded`): no whole database is written and split afterwards, and memory holds
    one motion at a time, so 10M frames take the time of transforming them and writing
    1.2 GB once.

    Returns
    -------
    ShardedDb
    """
    if target_frames < 1:
        raise MotionDbError(f"frames >= 1 expected, got {target_frames}", token="frames")
    db = MotionDb(source)
    return write_sharded(
        output,
        grown_motions(db, target_frames, seed, progress),
        n_shards,
        rig=db.rig,
        joint_names=db.joint_names,
        euler_order=db.euler_order,
        fps=db.fps,
    )
