"""More views of each segment: marker coverage, and the four setups compared.

Setups (:func:`four_setups`): the paper's rig (``humanoid-10``) or a multi-face version
(``humanoid-10x2`` unless another is named, e.g. ``humanoid-10x4``), filmed by one camera
or two (the second
:data:`~puppetcap.evaluation.tracking.SECOND_CAMERA_DEG` round the puppet,
:data:`~puppetcap.evaluation.tracking.SECOND_CAMERA_ELEVATION_DEG` up).

:func:`marker_coverage` (``puppetcap eval coverage``): per segment, the fraction of a
motion's frames in which *no* marker of the segment is visible to any camera (the virtual
studio's ground-truth visibility: in view, facing the camera at a cosine of at least 0.2,
not behind another part of the puppet), so a user sees which segments a second camera or
more markers would help.

:func:`compare_setups` (``puppetcap eval multiview``): for every setup, over the same clips
and seeds, the tracking accuracy (:func:`~puppetcap.evaluation.tracking.evaluate_tracking`,
joint error median / p95 with 0 and 2 hidden segments) and the retrieval accuracy through
the studio (:func:`~puppetcap.evaluation.retrieval.evaluate`, continuous input,
leave-one-out, 0 and 2 hidden segments; hidden segments have all their markers covered);
with ``decompose``, also where those queries lose against the true angles
(:mod:`puppetcap.evaluation.decompose`, ``eval multiview --decompose``).

Angles in degrees in the results; fractions in [0, 1].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from puppetcap.evaluation.decompose import Decomposition, StudioDecomposition
from puppetcap.evaluation.retrieval import EvalRow, evaluate
from puppetcap.evaluation.tracking import (
    SECOND_CAMERA_DEG,
    SECOND_CAMERA_ELEVATION_DEG,
    TrackingScore,
    evaluate_tracking,
)
from puppetcap.io_utils import atomic_path
from puppetcap.retrieval.search import SearchEngine, get_variant
from puppetcap.rig.model import Rig, load_rig
from puppetcap.sim.studio import Studio, StudioSettings
from puppetcap.skeleton.model import Motion


@dataclass(frozen=True)
class Setup:
    """A rig and a number of cameras."""

    rig: str
    cameras: int

    @property
    def label(self) -> str:
        """E.g. ``humanoid-10x2, 2 cameras``."""
        return f"{self.rig}, {self.cameras} camera{'s' if self.cameras > 1 else ''}"


#: The multi-face rig of the comparison unless another is named: a second marker on each
#: segment (``humanoid-10x4``, markers round every segment like a printed band, is the
#: other built-in one).
MULTI_FACE_RIG = "humanoid-10x2"


def four_setups(multi_face_rig: str = MULTI_FACE_RIG) -> tuple[Setup, ...]:
    """Return the four setups of the comparison, today's baseline first.

    ``humanoid-10`` and ``multi_face_rig`` (a rig name or YAML path with humanoid-10's
    segments), each with one camera and with two.
    """
    return (
        Setup("humanoid-10", 1),
        Setup(multi_face_rig, 1),
        Setup("humanoid-10", 2),
        Setup(multi_face_rig, 2),
    )


#: The four setups of the comparison with :data:`MULTI_FACE_RIG`.
SETUPS = four_setups()

#: Tracking clips (shared data): the three of ``eval tracking`` pooled, then run and dance.
TRACKING_GROUPS = {
    "walk+kick+throw": ("cmu/bvh/10_04.bvh", "cmu/bvh/10_01.bvh", "cmu/bvh/79_91.bvh"),
    "run": ("bandai/dataset-1/data/dataset-1_dash_active_001.bvh",),
    "dance": ("cmu/bvh/60_01.bvh",),
}

#: Coverage is measured on frames rendered at this rate (enough for visibility).
COVERAGE_FPS = 10.0


def studio_settings(cameras: int, **changes: object) -> StudioSettings:
    """Studio settings with the comparison's second camera when ``cameras == 2``."""
    settings = replace(StudioSettings(), **changes)  # type: ignore[arg-type]
    if cameras == 2:
        settings = replace(
            settings,
            second_camera_deg=SECOND_CAMERA_DEG,
            second_camera_elevation_deg=SECOND_CAMERA_ELEVATION_DEG,
        )
    return settings


def marker_coverage(
    rig: Rig,
    motion: Motion,
    cameras: int,
    max_frames: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, int]:
    """Per segment the fraction of frames in which no marker of it is visible to any camera.

    Parameters
    ----------
    rig : Rig
    motion : Motion
    cameras : {1, 2}
    max_frames : int
        At most this many frames at :data:`COVERAGE_FPS` (0: the whole motion).
    progress : callable, optional
        ``progress(done, total)`` per rendered frame.

    Returns
    -------
    unseen : ndarray, shape (n_segments,), fraction in [0, 1]
    n_frames : int
        Frames rendered.
    """
    settings = studio_settings(
        cameras, fps=COVERAGE_FPS, blur_samples=1, supersample=1, noise_sigma=0.0
    )
    studio = Studio(rig, motion, settings, max_frames=max_frames)
    for _ in studio.multi_frames(progress):
        pass
    seen = np.zeros((studio.n_frames, rig.n_segments), dtype=bool)
    segments = rig.marker_segments
    for truth in studio.ground_truths:
        for m, s in enumerate(segments.tolist()):
            seen[:, s] |= truth.visible[:, m]
    out: np.ndarray = 1.0 - seen.mean(axis=0)
    return out, studio.n_frames


def plot_coverage(
    path: str | Path, names: Sequence[str], labels: Sequence[str], unseen: np.ndarray, title: str
) -> None:
    """Bars of the unseen fraction per segment (rows) and setup (one colour each), to a PNG.

    Parameters
    ----------
    path : str or Path
    names : sequence of str
        Segment names.
    labels : sequence of str
        Setup labels.
    unseen : ndarray, shape (n_setups, n_segments), fraction
    title : str
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(names) + 2), 3.6))
    width = 0.8 / len(labels)
    x = np.arange(len(names))
    for k, label in enumerate(labels):
        ax.bar(x + (k - (len(labels) - 1) / 2) * width, 100 * unseen[k], width, label=label)
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("frames with no marker seen (%)")
    ax.set_ylim(0, 100)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


@dataclass(frozen=True)
class SetupResult:
    """One setup's figures.

    Attributes
    ----------
    setup : Setup
    tracking : dict of str to list of TrackingScore
        Per clip group (:data:`TRACKING_GROUPS`), one score per hidden count.
    retrieval : list of EvalRow
        Per class, hidden count and retrieval variant (continuous, through the studio;
        every variant searched with the same queries).
    decomposition : Decomposition or None
        Where the retrieval's queries lose (:mod:`puppetcap.evaluation.decompose`), if
        measured.
    """

    setup: Setup
    tracking: dict[str, list[TrackingScore]]
    retrieval: list[EvalRow]
    decomposition: Decomposition | None = field(default=None)

    @property
    def variants(self) -> list[str]:
        """The retrieval variants measured, in the order given."""
        return list(dict.fromkeys(r.variant for r in self.retrieval))

    def retrieval_summary(
        self, occlude: int, label: str | None = None, variant: str | None = None
    ) -> tuple[float, float, int]:
        """Top-1, top-3 over every query (of ``label``'s class if given) and their count.

        ``variant``: that retrieval variant's (default: the first measured).
        """
        names = self.variants
        wanted = variant if variant is not None else (names[0] if names else "")
        rows = [
            r
            for r in self.retrieval
            if r.occlude == occlude and r.variant == wanted and (label is None or r.label == label)
        ]
        n = sum(r.n for r in rows)
        if not n:
            return float("nan"), float("nan"), 0
        return (
            sum(r.top1 * r.n for r in rows) / n,
            sum(r.top3 * r.n for r in rows) / n,
            n,
        )

    def as_dict(self) -> dict[str, object]:
        """Return the JSON form."""
        return {
            "rig": self.setup.rig,
            "cameras": self.setup.cameras,
            "tracking": {g: [s.as_dict() for s in rows] for g, rows in self.tracking.items()},
            "retrieval": [r.to_dict() for r in self.retrieval],
            "retrieval_summary": {
                str(o): dict(zip(("top1", "top3", "n"), self.retrieval_summary(o), strict=True))
                for o in sorted({r.occlude for r in self.retrieval})
            },
            "retrieval_summary_by_variant": {
                v: {
                    str(o): dict(
                        zip(("top1", "top3", "n"), self.retrieval_summary(o, None, v), strict=True)
                    )
                    for o in sorted({r.occlude for r in self.retrieval})
                }
                for v in self.variants
            },
            **(
                {"decomposition": self.decomposition.as_dict()}
                if self.decomposition is not None
                else {}
            ),
        }


def compare_setup(
    setup: Setup,
    data_dir: Path,
    db_path: Path | None,
    classes: Sequence[str],
    *,
    frames: int,
    seed: int,
    max_clips: int | None,
    hidden: tuple[int, ...] = (0, 2),
    progress: Callable[[], None] | None = None,
    variants: Sequence[str] = ("default",),
    exposure_s: float | None = None,
    decompose: bool = False,
) -> SetupResult:
    """Tracking and retrieval figures of one setup (see the module docstring).

    Parameters
    ----------
    setup : Setup
    data_dir : Path
        The shared data folder (for :data:`TRACKING_GROUPS`).
    db_path : Path or None
        The motion database for retrieval (built with the setup's base rig); None: no
        retrieval.
    classes : sequence of str
    frames : int
        Frames tracked per clip.
    seed : int
    max_clips : int or None
        Retrieval: at most this many clips per class.
    hidden : tuple of int
        Hidden segments (0 and 2).
    progress : callable, optional
        Called per tracked frame and per query.
    variants : sequence of str
        Retrieval variants (:data:`~puppetcap.retrieval.search.VARIANTS`), each searched
        with the same studio queries.
    exposure_s : float or None, seconds
        The webcam's exposure time (tracking and retrieval renders); None: the studio's
        (half a frame interval, :class:`~puppetcap.sim.studio.StudioSettings`).
    decompose : bool
        Also search every retrieval query's decomposition
        (:class:`~puppetcap.evaluation.decompose.StudioDecomposition`); the retrieval rows are
        the same.
    """
    from puppetcap.evaluation.studio_input import DEFAULT_SETTINGS
    from puppetcap.motiondb.storage import MotionDb

    rig = load_rig(setup.rig)
    settings = StudioSettings(seed=seed)
    if exposure_s is not None:
        settings = replace(settings, shutter=exposure_shutter(exposure_s, settings.fps))
    tracking = {
        group: evaluate_tracking(
            rig,
            [data_dir / c for c in clips],
            hidden,
            settings=settings,
            max_frames=frames,
            progress=progress,
            cameras=setup.cameras,
        )
        for group, clips in TRACKING_GROUPS.items()
    }
    retrieval: list[EvalRow] = []
    if db_path is not None:
        engine = SearchEngine(MotionDb(db_path))
        studio = None
        if exposure_s is not None:
            # the studio films retrieval queries at the database's rate
            shutter = exposure_shutter(exposure_s, engine.db.fps)
            studio = replace(DEFAULT_SETTINGS, shutter=shutter)
        searched = [get_variant(name) for name in variants]
        observer = StudioDecomposition(engine, searched) if decompose else None
        retrieval = evaluate(
            engine,
            classes,
            ["continuous"],
            hidden,
            searched,
            via="studio",
            seed=seed,
            progress=progress,
            max_clips=max_clips,
            puppet_rig=rig,
            cameras=setup.cameras,
            settings=studio,
            observer=observer,
        )
        if observer is not None:
            return SetupResult(setup, tracking, retrieval, observer.result(classes))
    return SetupResult(setup, tracking, retrieval)


def exposure_shutter(exposure_s: float, fps: float) -> float:
    """Return the studio's shutter (a fraction of the frame interval) for an exposure time.

    Parameters
    ----------
    exposure_s : float, seconds
        E.g. 1/240 s, what ``docs/puppet.md`` asks of a webcam for fast movement.
    fps : float
        Frame rate.

    Returns
    -------
    float
        In (0, 1]; an exposure longer than a frame interval is an error.
    """
    shutter = float(exposure_s) * float(fps)
    if not 0.0 < shutter <= 1.0:
        raise ValueError(
            f"exposure must be in (0, 1/{fps:g}] s at {fps:g} fps, got {exposure_s:g} s"
        )
    return shutter
