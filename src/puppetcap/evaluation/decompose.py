"""Where the studio's queries lose: each studio query searched again, parts of it the truth.

``puppetcap eval multiview --decompose``. For every query through the studio
(:func:`~puppetcap.evaluation.retrieval.evaluate`, ``via="studio"``) the same search
(variants, excluded records) is run on six queries, :data:`CASES`, in order:

``truth``
    the true angles (the synthetic puppeteer's input the studio filmed), every joint
    known: the ceiling of the search with this input;
``direct``
    direct input: the same input observed without a camera (every marker seen, the
    marker noise of :class:`~puppetcap.evaluation.retrieval.HumanModel`), the query
    ``eval retrieval --via direct`` makes for that clip, seed and hidden count (the same
    random generator key);
``truth-where-known``
    the true angles where the studio knew the joint, unknown elsewhere;
``observed-else-truth``
    the studio's angles where the joint was observed (both its markers seen), the truth
    where it was inferred or predicted, unknown where the studio did not know it;
``studio``
    the studio's query itself (what ``eval multiview`` searches without
    ``--decompose``);
``studio-without-predicted``
    the studio's query with its predicted joints unknown.

Going down the list, each step replaces a part of the truth by what the studio made of it:
the differences say where the top-1 / top-3 accuracy is lost (never knowing a joint, the
inferred and predicted joints' errors, the observed joints' errors).

Beside the ranks, the joint angle error of the studio's joints per joint state
(:class:`~puppetcap.pose.JointState`: observed, inferred, predicted): the geodesic angle
between the true and the tracked joint rotation, over every frame and non-root joint
(the root's orientation depends on the camera, not on the joints), in degrees; and the
share of the non-root joint-frames in each state (unknown too).

Angles in radians in arrays, degrees in the results (as :mod:`puppetcap` states it); the
root's orientation is relative to the world (y up) in every query.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from puppetcap.evaluation.retrieval import (
    EvalRow,
    HumanModel,
    StudioSample,
    evaluate,
    first_right_rank,
    puppet_query,
)
from puppetcap.pose import JointState
from puppetcap.retrieval.search import Query, SearchEngine, Variant
from puppetcap.rig.kinematics import joint_rotations_from_angles
from puppetcap.rig.model import Rig
from puppetcap.sim.studio import StudioSettings
from puppetcap.skeleton.rotations import matrix_angle

#: The six queries of a decomposition, (key, what it is), in the order of the table.
CASES: tuple[tuple[str, str], ...] = (
    ("truth", "the true angles, every joint known (the ceiling of the search)"),
    ("direct", "direct input (every marker seen, marker noise)"),
    ("truth-where-known", "the true angles where the studio knew the joint"),
    (
        "observed-else-truth",
        "the studio's angles where observed, the truth where inferred or predicted",
    ),
    ("studio", "the studio's query"),
    ("studio-without-predicted", "the studio's query without its predicted joints"),
)

#: The joint states whose errors are reported (unknown joints have no angles).
ERROR_STATES = (JointState.OBSERVED, JointState.INFERRED, JointState.PREDICTED)


def decomposition_queries(
    puppet_angles: np.ndarray, observation_angles: np.ndarray, states: np.ndarray, mode: str
) -> dict[str, Query]:
    """Return the queries of :data:`CASES` but ``direct``, made from one studio query.

    Parameters
    ----------
    puppet_angles : ndarray, shape (n_frames, n_segments, 3), radians
        The true input (what the studio filmed).
    observation_angles : ndarray, shape (n_frames, n_segments, 3), radians
        The studio's joint angles, NaN where unknown
        (:attr:`~puppetcap.evaluation.studio_input.StudioObservation.angles`).
    states : ndarray, shape (n_frames, n_segments), int (JointState)
        The studio's joint states.
    mode : {"keyframe", "continuous"}

    Returns
    -------
    dict of str to Query
        Keyed as :data:`CASES`; unknown joints' angles are zero. The studio's two queries
        carry its joint states; the ones with the truth in them none (all joints alike).
    """
    truth = np.asarray(puppet_angles, dtype=np.float64)
    tracked = np.asarray(observation_angles, dtype=np.float64)
    states = np.asarray(states)
    if tracked.shape != truth.shape or states.shape != truth.shape[:2]:
        raise ValueError(
            f"studio angles {tracked.shape} and states {states.shape} must match the "
            f"input's {truth.shape}"
        )
    known = np.all(np.isfinite(tracked), axis=2)
    observed = known & (states == int(JointState.OBSERVED))
    not_predicted = known & (states <= int(JointState.INFERRED))

    def masked(angles: np.ndarray, mask: np.ndarray, with_states: bool = False) -> Query:
        kept = states.copy() if with_states else None
        return Query(np.where(mask[..., None], angles, 0.0), mask.copy(), mode, kept)

    return {
        "truth": Query(truth.copy(), np.ones(known.shape, dtype=bool), mode),
        "truth-where-known": masked(truth, known),
        "observed-else-truth": masked(np.where(observed[..., None], tracked, truth), known),
        # the studio's own query keeps its joint states (the search weights them)
        "studio": masked(tracked, known, with_states=True),
        "studio-without-predicted": masked(tracked, not_predicted, with_states=True),
    }


def joint_errors_deg(
    rig: Rig, puppet_angles: np.ndarray, observation_angles: np.ndarray
) -> np.ndarray:
    """Geodesic angle between the true and the tracked joint rotations.

    Parameters
    ----------
    rig : Rig
    puppet_angles, observation_angles : ndarray, shape (n_frames, n_segments, 3), radians
        The truth and the studio's angles (NaN where unknown).

    Returns
    -------
    ndarray, shape (n_frames, n_segments), degrees
        NaN where the studio did not know the joint.
    """
    tracked = np.asarray(observation_angles, dtype=np.float64)
    known = np.all(np.isfinite(tracked), axis=2)
    true_rotations = joint_rotations_from_angles(rig, puppet_angles)
    tracked_rotations = joint_rotations_from_angles(rig, np.where(known[..., None], tracked, 0.0))
    error = np.degrees(matrix_angle(true_rotations, tracked_rotations))
    return np.asarray(np.where(known, error, np.nan))


@dataclass(frozen=True)
class DecompositionRow:
    """One case's accuracy for one mode, hidden count and variant.

    Attributes
    ----------
    case : str
        A key of :data:`CASES`.
    mode : str
    occlude : int
    variant : str
    n : int
        Queries.
    top1, top3 : float
        Fractions of the queries whose first / first three results hold the clip's class.
    top1_by_class : dict of str to int
        Per query class, how many of its queries had the class first.
    n_by_class : dict of str to int
        Per query class, its queries.
    """

    case: str
    mode: str
    occlude: int
    variant: str
    n: int
    top1: float
    top3: float
    top1_by_class: dict[str, int] = field(default_factory=dict)
    n_by_class: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        """Return the JSON form."""
        return {
            "case": self.case,
            "mode": self.mode,
            "occlude": self.occlude,
            "variant": self.variant,
            "n": self.n,
            "top1": self.top1,
            "top3": self.top3,
            "top1_by_class": dict(self.top1_by_class),
            "n_by_class": dict(self.n_by_class),
        }


@dataclass(frozen=True)
class StateError:
    """The studio's joint angle error in one joint state, over one hidden count's queries.

    Attributes
    ----------
    mode : str
    occlude : int
    state : str
        ``observed``, ``inferred``, ``predicted`` or ``unknown`` (no error).
    n : int
        Non-root joint-frames in that state.
    share : float
        Their fraction of all non-root joint-frames, in [0, 1].
    mean_deg, median_deg : float, degrees
        NaN when ``n`` is 0 or the state is unknown.
    """

    mode: str
    occlude: int
    state: str
    n: int
    share: float
    mean_deg: float
    median_deg: float

    def as_dict(self) -> dict[str, object]:
        """Return the JSON form (NaN as None)."""
        return {
            "mode": self.mode,
            "occlude": self.occlude,
            "state": self.state,
            "n": self.n,
            "share": self.share,
            "mean_deg": None if np.isnan(self.mean_deg) else self.mean_deg,
            "median_deg": None if np.isnan(self.median_deg) else self.median_deg,
        }


@dataclass(frozen=True)
class Decomposition:
    """Every case's accuracy and the joint errors per state (see the module docstring)."""

    rows: list[DecompositionRow]
    errors: list[StateError]

    def row(
        self, case: str, occlude: int, variant: str, mode: str = "continuous"
    ) -> DecompositionRow:
        """Return the row of a case, hidden count and variant; KeyError if not measured."""
        for r in self.rows:
            if (r.case, r.occlude, r.variant, r.mode) == (case, occlude, variant, mode):
                return r
        raise KeyError((case, occlude, variant, mode))

    def as_dict(self) -> dict[str, object]:
        """Return the JSON form."""
        return {
            "cases": dict(CASES),
            "rows": [r.as_dict() for r in self.rows],
            "joint_errors": [e.as_dict() for e in self.errors],
        }


class StudioDecomposition:
    """The observer of :func:`evaluate` that searches every studio query's cases.

    Parameters
    ----------
    engine : SearchEngine
        The engine :func:`evaluate` searches with.
    variants : sequence of Variant
        The variants it searches with.
    model : HumanModel, optional
        The synthetic puppeteer :func:`evaluate` uses (for the direct query).
    """

    def __init__(
        self, engine: SearchEngine, variants: Sequence[Variant], model: HumanModel | None = None
    ) -> None:
        self.engine = engine
        self.variants = list(variants)
        self.model = model
        self._labels = {r.id: r.label for r in engine.db.records}
        # (case, mode, occlude, variant, class) -> [queries, top-1, top-3]
        self._hits: dict[tuple[str, str, int, str, str], list[int]] = {}
        # (mode, occlude) -> [per state errors], state counts
        self._errors: dict[tuple[str, int], dict[int, list[np.ndarray]]] = {}
        self._counts: dict[tuple[str, int], np.ndarray] = {}

    def __call__(self, sample: StudioSample) -> None:
        """Search one studio query's cases and add the studio's joint errors."""
        obs = sample.observation
        queries = decomposition_queries(sample.puppet_angles, obs.angles, obs.states, sample.mode)
        queries["direct"] = puppet_query(
            self.engine.rig,
            sample.clip_angles,
            obs.fps,
            sample.mode,
            sample.occlude,
            "direct",
            np.random.default_rng(list(sample.rng_key)),
            self.model,
        )
        for case, _ in CASES:
            for v in self.variants:
                found = self.engine.search(queries[case], v, 3, exclude=set(sample.exclude))
                rank = first_right_rank([self._labels[m.motion_id] for m in found], sample.label)
                key = (case, sample.mode, sample.occlude, v.name, sample.label)
                h = self._hits.setdefault(key, [0, 0, 0])
                h[0] += 1
                h[1] += rank == 1
                h[2] += rank is not None and rank <= 3
        error = joint_errors_deg(self.engine.rig, sample.puppet_angles, obs.angles)[:, 1:]
        states = obs.states[:, 1:]
        where = (sample.mode, sample.occlude)
        per_state = self._errors.setdefault(where, {int(s): [] for s in ERROR_STATES})
        for s in ERROR_STATES:
            per_state[int(s)].append(error[states == int(s)])
        counts = np.bincount(states.ravel(), minlength=len(JointState))[: len(JointState)]
        self._counts[where] = self._counts.get(where, np.zeros(len(JointState), int)) + counts

    def result(self, classes: Iterable[str] | None = None) -> Decomposition:
        """Return the accuracies and errors so far (classes in the order given, else seen)."""
        order = list(classes) if classes is not None else []
        for key in self._hits:
            if key[4] not in order:
                order.append(key[4])
        rows = []
        for mode, occlude in sorted({(k[1], k[2]) for k in self._hits}):
            for case, _ in CASES:
                for v in self.variants:
                    per_class = {
                        label: self._hits[(case, mode, occlude, v.name, label)]
                        for label in order
                        if (case, mode, occlude, v.name, label) in self._hits
                    }
                    n = sum(h[0] for h in per_class.values())
                    if not n:
                        continue
                    rows.append(
                        DecompositionRow(
                            case,
                            mode,
                            occlude,
                            v.name,
                            n,
                            sum(h[1] for h in per_class.values()) / n,
                            sum(h[2] for h in per_class.values()) / n,
                            {label: h[1] for label, h in per_class.items()},
                            {label: h[0] for label, h in per_class.items()},
                        )
                    )
        errors = []
        for (mode, occlude), per_state in sorted(self._errors.items()):
            counts = self._counts[(mode, occlude)]
            total = max(int(counts.sum()), 1)
            for state in JointState:
                values = (
                    np.concatenate(per_state[int(state)])
                    if int(state) in per_state
                    else np.zeros(0)
                )
                errors.append(
                    StateError(
                        mode,
                        occlude,
                        state.name.lower(),
                        int(counts[int(state)]),
                        float(counts[int(state)]) / total,
                        float(values.mean()) if values.size else float("nan"),
                        float(np.median(values)) if values.size else float("nan"),
                    )
                )
        return Decomposition(rows, errors)


def decompose_studio(
    engine: SearchEngine,
    classes: Sequence[str],
    occlusions: Iterable[int],
    variants: Sequence[Variant],
    *,
    seed: int = 0,
    max_clips: int | None = None,
    model: HumanModel | None = None,
    puppet_rig: Rig | None = None,
    cameras: int = 1,
    settings: StudioSettings | None = None,
    progress: Callable[[], None] | None = None,
) -> tuple[list[EvalRow], Decomposition]:
    """Continuous retrieval through the studio (leave-one-out), and its decomposition.

    The arguments are :func:`~puppetcap.evaluation.retrieval.evaluate`'s, with
    ``modes=["continuous"]`` and ``via="studio"``.

    Returns
    -------
    rows : list of EvalRow
        What :func:`evaluate` returns for the same arguments (the ``studio`` case).
    decomposition : Decomposition
    """
    variants = list(variants)
    observer = StudioDecomposition(engine, variants, model)
    rows = evaluate(
        engine,
        classes,
        ["continuous"],
        occlusions,
        variants,
        via="studio",
        seed=seed,
        model=model,
        progress=progress,
        max_clips=max_clips,
        puppet_rig=puppet_rig,
        cameras=cameras,
        settings=settings,
        observer=observer,
    )
    return rows, observer.result(classes)
