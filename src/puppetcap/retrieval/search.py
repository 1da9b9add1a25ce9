"""Search a motion database with a puppet query: index, bounded DTW, rank, shard and merge.

The pipeline (the paper's Section 4, with the variants the evaluation compares):

1. The query's **moved joints** select candidate motions through the affected-joints index
   (:mod:`puppetcap.motiondb.index`), if the variant uses it.
2. The joints compared are the query's known joints, restricted (``joints="moved"``) to
   the moved ones or (``"all"``) every non-root joint; unknown joints are skipped per frame.
   The root segment's rotation (where the puppet faces) is never compared.
3. Every candidate gets a lower bound from per-block envelopes; candidates are visited in
   increasing bound order, in batches each compared in database order (forward through
   memory), and the compiled DTW kernel abandons a candidate as soon as it cannot beat the
   current k-th best. Visiting stops when the next bound exceeds it.
   With few candidates (``direct_below``) all are compared in full instead: faster there.
4. Results are ranked by (cost, motion id); each carries the matched segment ``[start, end]``
   (database frames at the database rate).

Pruning is exact: the top-k list equals the one from comparing every candidate in full.
:func:`search_sharded` splits the database rows into shards, searches each on its own and
merges the per-shard top-k lists (:func:`merge_top`), which gives the same list: the form a
distributed search takes.

The named variants (:data:`VARIANTS`, :class:`Variant`, :func:`get_variant`), the query
:data:`MODES` and :class:`RetrievalError` are defined in :mod:`puppetcap.retrieval.variants`
(cheap to import, for the command line) and re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from puppetcap.motiondb.index import (
    affected_joints,
    candidate_mask,
    judged_joints,
    moved_joints,
)
from puppetcap.motiondb.storage import MotionDb
from puppetcap.pose.states import JointState
from puppetcap.retrieval.dtw import ClipSet, DtwOptions, PreparedQuery, prepare_query
from puppetcap.retrieval.errors import RetrievalError
from puppetcap.retrieval.features import CENTER_WINDOW_S, EULER_PARTS, compute_features

# The variants, modes and the stage's error live in the light module the command line
# imports; they are re-exported here, where they have always been used from.
from puppetcap.retrieval.variants import DEFAULT as DEFAULT
from puppetcap.retrieval.variants import DEFAULT_VARIANT as DEFAULT_VARIANT
from puppetcap.retrieval.variants import MODES as MODES
from puppetcap.retrieval.variants import VARIANTS as VARIANTS
from puppetcap.retrieval.variants import Variant as Variant
from puppetcap.retrieval.variants import get_variant as get_variant
from puppetcap.rig.model import Rig, load_rig

if TYPE_CHECKING:
    from puppetcap.retrieval.reference import ReferenceResult

#: The :class:`~puppetcap.pose.states.JointState` values a query's ``states`` hold.
PREDICTED_STATE, UNKNOWN_STATE = int(JointState.PREDICTED), int(JointState.UNKNOWN)

#: Candidate counts up to which a search compares every candidate in full (no bounds).
DIRECT_BELOW = 400
#: Most candidates compared in one batch of the bounded search (batches double from 4): big
#: enough for the kernel's threads (measured: 5-keyframe queries on 1M frames 70 -> 42 ms from
#: 64, before their bounds were computed from finer envelopes, which leave few candidates),
#: small enough that the k-th best tightens in between.
MAX_CHUNK = 1024


@dataclass(frozen=True)
class Query:
    """Puppet input in the rig's joint representation.

    Attributes
    ----------
    angles : ndarray, shape (n_frames, n_segments, 3), radians
        Rig joint angles (see :mod:`puppetcap.retrieval.features`); at the database rate for
        continuous queries, any spacing for key poses. The root's orientation is relative to
        the world (y up), like the database's (its heading is never compared, its lean with
        ``Variant.root_tilt``).
    known : ndarray, shape (n_frames, n_segments), bool
        False where a joint could not be measured in that frame.
    mode : {"keyframe", "continuous"}
    states : ndarray, shape (n_frames, n_segments), int, optional
        How the pose stage determined each joint (:class:`~puppetcap.pose.states.JointState`
        values: observed 0, inferred 1, predicted 2, unknown 3); with them a variant's
        ``state_weights`` weight each known joint's terms (a known joint the pose stage
        calls unknown counts as predicted). None: every known joint counts alike.
    """

    angles: np.ndarray
    known: np.ndarray
    mode: str
    states: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Check the fields' shapes and values (an error naming the field otherwise)."""
        if self.mode not in MODES:
            raise RetrievalError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.angles.ndim != 3 or self.angles.shape[2] != 3 or self.angles.shape[0] == 0:
            raise RetrievalError(
                f"query angles of shape (n_frames > 0, n_segments, 3) expected, "
                f"got {self.angles.shape}"
            )
        if self.known.shape != self.angles.shape[:2]:
            raise RetrievalError(
                f"query mask of shape {self.angles.shape[:2]} expected, got {self.known.shape}"
            )
        if self.states is not None:
            states = np.asarray(self.states)
            if states.shape != self.angles.shape[:2]:
                raise RetrievalError(
                    f"query states of shape {self.angles.shape[:2]} expected, got {states.shape}",
                    token="states",
                )
            if not np.issubdtype(states.dtype, np.integer) or (
                states.size and (states.min() < 0 or states.max() > UNKNOWN_STATE)
            ):
                raise RetrievalError(
                    f"query states must be integers 0-{UNKNOWN_STATE} (JointState), "
                    f"got {states.dtype} in [{states.min()}, {states.max()}]",
                    token="states",
                )


@dataclass(frozen=True)
class Match:
    """One ranked result.

    Attributes
    ----------
    motion_id : int
    score : float
        Normalised DTW dissimilarity (lower is better).
    start, end : int
        Matched database frames, inclusive (whole clip for whole-clip variants).
    trial : str
        The motion's trial id: one recording stored from two files (a CMU trial as BVH and
        as ASF/AMC) is listed once, by its best match (:func:`merge_top`).
    """

    motion_id: int
    score: float
    start: int
    end: int
    trial: str = ""


@dataclass
class SearchStats:
    """What the search did, for benchmarks and reports."""

    candidates: int = 0
    pruned_by_bound: int = 0
    abandoned: int = 0
    completed: int = 0
    compared_joints: list[str] = field(default_factory=list)


def state_weighted(
    prepared: PreparedQuery,
    states: np.ndarray,
    column_joint: np.ndarray,
    state_weights: tuple[float, ...],
) -> PreparedQuery:
    """Return the query with each joint's terms weighted by how the pose stage found it.

    A frame's local cost stays a weighted mean over its known groups (its weights still sum
    to 1), so a predicted joint counts less than an observed one beside it, and a frame of
    predicted joints alone counts as much as any other.

    Parameters
    ----------
    prepared : PreparedQuery
        Its frames the query's kept ones.
    states : ndarray, shape (n_frames, n_segments), int
        :class:`~puppetcap.pose.states.JointState` values of those frames.
    column_joint : ndarray, shape (n_active,), int
        The joint of each of the prepared query's groups.
    state_weights : tuple of float
        Weights of observed, inferred and predicted joints, each > 0 (a known joint in
        state unknown counts as predicted).
    """
    table = np.asarray(state_weights, dtype=np.float64)
    if table.shape != (PREDICTED_STATE + 1,) or not np.all(table > 0):
        raise RetrievalError(
            f"state_weights must be {PREDICTED_STATE + 1} weights > 0 (observed, inferred, "
            f"predicted), got {tuple(state_weights)}",
            token="state_weights",
        )
    per_joint = table[np.minimum(states, PREDICTED_STATE)]
    weights = prepared.weights * per_joint[:, column_joint]
    total = weights.sum(axis=1, keepdims=True)
    weights = np.where(total > 0, weights / np.maximum(total, 1e-30), 0.0)
    return PreparedQuery(
        prepared.values, np.ascontiguousarray(weights, dtype=np.float32), prepared.columns
    )


def merge_top(lists: list[list[Match]], top: int) -> list[Match]:
    """Merge top-k lists into one, ordered by (score, motion id), one match per trial.

    A trial stored twice (the same recording from two files) keeps its best match, so it
    takes one place in the list, not two; matches without a trial are all kept.
    """
    merged = sorted((m for lst in lists for m in lst), key=lambda m: (m.score, m.motion_id))
    out: list[Match] = []
    seen: set[str] = set()
    for m in merged:
        if m.trial and m.trial in seen:
            continue
        seen.add(m.trial)
        out.append(m)
        if len(out) == top:
            break
    return out


class SearchEngine:
    """A database ready to search: features and envelopes computed once, on first use.

    Parameters
    ----------
    db : MotionDb
    rig : Rig, optional
        Default: the database's rig, by name.
    direct_below : int
        With at most this many candidates every one is compared in full, without bounds
        (measured faster for small databases: ``benchmarks/bench_retrieval.py``); the
        result is the same either way.
    """

    def __init__(
        self, db: MotionDb, rig: Rig | None = None, direct_below: int = DIRECT_BELOW
    ) -> None:
        self.db = db
        self.direct_below = direct_below
        self.rig = rig if rig is not None else load_rig(db.rig)
        if self.rig.n_segments != db.n_joints:
            raise RetrievalError(
                f"rig {self.rig.name!r} has {self.rig.n_segments} segments, the database "
                f"{db.n_joints} joints",
                path=db.path,
            )
        self.ids = np.array([r.id for r in db.records], dtype=np.int64)
        self.trials = [r.trial for r in db.records]
        self.offsets = np.array([r.frame_offset for r in db.records], dtype=np.int64)
        self.lengths = np.array([r.n_frames for r in db.records], dtype=np.int64)
        self._clipsets: dict[str, ClipSet] = {}
        #: Clip frames over which the ``centered`` feature part takes its local mean.
        self.center_window = max(2, round(CENTER_WINDOW_S * db.fps))
        self._affected: dict[float, np.ndarray] = {}

    def clip_set(self, kind: str) -> ClipSet:
        """All clips as features of ``kind``, computed on first use.

        Euler kinds (:data:`~puppetcap.retrieval.features.EULER_PARTS`) have one group per
        Euler angle and part, part ``p`` of joint ``j``'s angle ``d`` in group
        ``3 (p n_joints + j) + d`` (shape (total, n_joints * 3 * n_parts, 1)), so a hinge
        compares only its one angle; the others have one group per joint. ``euler`` is the
        memory-mapped database itself; ``euler-centered`` the leading groups of
        ``euler-centered-velocity``: one copy serves both modes of the default variant.
        """
        if kind in self._clipsets:
            return self._clipsets[kind]
        widest = "euler-centered-velocity"
        n_groups = self.db.n_joints * 3
        if kind in EULER_PARTS and kind not in ("euler", widest):
            parts = EULER_PARTS[kind]
            if parts == EULER_PARTS[widest][: len(parts)]:
                view = self.clip_set(widest).leading_groups(n_groups * len(parts))
                self._clipsets[kind] = view
                return view
        fine_groups = None
        if kind == "euler":
            frames = np.asarray(self.db.frames).reshape(-1, n_groups, 1)
        elif kind in EULER_PARTS:
            values = compute_features(
                self.rig,
                self.db.frames,
                kind,
                (self.offsets, self.lengths),
                center_window=self.center_window,
            )
            parts = EULER_PARTS[kind]
            frames = np.concatenate(np.split(values, len(parts), axis=2), axis=1)
            frames = frames.reshape(-1, n_groups * len(parts), 1).astype(np.float32)
            # velocities serve continuous input only (key poses have none), whose long
            # queries take the coarse envelopes: the fine ones cover the parts before them
            fine_groups = n_groups * (
                parts.index("velocity") if "velocity" in parts else len(parts)
            )
        else:
            frames = compute_features(
                self.rig, self.db.frames, kind, (self.offsets, self.lengths)
            ).astype(np.float32)
            # compared by per-joint costs, which bound from the coarse envelopes only
            fine_groups = 0
        self._clipsets[kind] = ClipSet(frames, self.offsets, self.lengths, fine_groups=fine_groups)
        return self._clipsets[kind]

    def prepared_query(
        self,
        query: Query,
        chosen: np.ndarray,
        kind: str,
        options: DtwOptions,
        root_tilt: bool = False,
        part_weights: tuple[float, ...] = (),
        state_weights: tuple[float, ...] = (),
    ) -> PreparedQuery:
        """Return the query in the kernels' layout, comparing only the ``chosen`` joints.

        Frames with none of the chosen joints known are dropped. With ``root_tilt`` (``euler``
        features only) the root's pitch and roll (its 2nd and 3rd Euler YXZ angles, which do
        not depend on the heading) are compared too, wherever the root is known.
        ``part_weights`` weight the parts of Euler kinds (see ``Variant.part_weights``),
        ``state_weights`` each joint by its state in the query's ``states`` (see
        ``Variant.state_weights``).
        """
        known = query.known & chosen[None, :]
        keep = known.any(axis=1)
        if not keep.any():
            raise RetrievalError("the query has no known joints to compare")
        states = None
        if state_weights and query.states is not None:
            states = np.asarray(query.states)[keep]
        if kind not in EULER_PARTS:
            features = compute_features(self.rig, query.angles[keep], kind)
            known = known[keep]
            joints = np.flatnonzero(chosen)
            prepared = prepare_query(features[:, joints], known[:, joints], options, joints)
            if states is None:
                return prepared
            return state_weighted(prepared, states, joints, state_weights)
        if root_tilt:
            known = known.copy()
            known[:, 0] = query.known[:, 0]
        known = known[keep]
        features = compute_features(self.rig, query.angles[keep], kind, known=known)
        columns = [1, 2] if root_tilt else []
        for j in np.flatnonzero(chosen):
            dims = 1 if self.rig.segments[j].dof == 1 else 3
            columns += [3 * j + d for d in range(dims)]
        cols = np.asarray(columns, dtype=np.int64)
        n_frames = features.shape[0]
        n_parts = len(EULER_PARTS[kind])
        # part p of group 3 j + d is clip group 3 (p n_joints + j) + d (see clip_set)
        parts = np.split(features, n_parts, axis=2)
        values = np.concatenate([p.reshape(n_frames, -1, 1)[:, cols] for p in parts], axis=1)
        part_cols = np.concatenate([cols + 3 * self.db.n_joints * p for p in range(n_parts)])
        part_known = np.concatenate([known[:, cols // 3]] * n_parts, axis=1)
        prepared = prepare_query(values, part_known, options, part_cols)
        if part_weights:
            prepared = self.part_weighted(prepared, part_weights)
        if states is None:
            return prepared
        # part p of group 3 j + d is clip group 3 (p n_joints + j) + d
        column_joint = (part_cols % (3 * self.db.n_joints)) // 3
        return state_weighted(prepared, states, column_joint, state_weights)

    def variant_query(
        self, query: Query, variant: Variant, chosen: np.ndarray
    ) -> tuple[PreparedQuery, DtwOptions, str]:
        """Return the query as ``variant`` compares it: prepared, its DTW options, its kind.

        :meth:`prepared_query` with the variant's feature kind, options, root tilt, part and
        state weights for the query's mode.
        """
        options = variant.dtw_options(query.mode)
        kind = variant.feature_kind(query.mode)
        prepared = self.prepared_query(
            query,
            chosen,
            kind,
            options,
            variant.root_tilt,
            variant.part_weights,
            variant.state_weights,
        )
        return prepared, options, kind

    def part_weighted(
        self, prepared: PreparedQuery, part_weights: tuple[float, ...]
    ) -> PreparedQuery:
        """Return the query with each feature part's groups weighted (see ``Variant.part_weights``).

        A frame's local cost stays a weighted mean over its known groups: the weights of a
        frame still sum to 1.
        """
        part = prepared.columns // (3 * self.db.n_joints)
        if part.max() >= len(part_weights):
            raise RetrievalError(
                f"part_weights needs {part.max() + 1} weights, got {len(part_weights)}",
                token="part_weights",
            )
        weights = prepared.weights * np.asarray(part_weights, dtype=np.float64)[part][None, :]
        total = weights.sum(axis=1, keepdims=True)
        weights = np.where(total > 0, weights / np.maximum(total, 1e-30), 0.0)
        return PreparedQuery(
            prepared.values, np.ascontiguousarray(weights, dtype=np.float32), prepared.columns
        )

    def affected(self, threshold: float) -> np.ndarray:
        """Affected joints of every stored motion, shape (n_motions, n_joints), bool."""
        if threshold not in self._affected:
            self._affected[threshold] = affected_joints(self.db.ranges, threshold)
        return self._affected[threshold]

    @staticmethod
    def moved(query: Query, variant: Variant) -> np.ndarray:
        """Return the joints the query moves, shape (n_joints,), bool.

        By the variant's threshold and spread percentile
        (:func:`~puppetcap.motiondb.index.moved_joints`).
        """
        return moved_joints(
            query.angles, query.known, variant.threshold, variant.moved_percentile(query.mode)
        )

    def joint_selection(
        self, query: Query, variant: Variant, joints: str | list[str] = "auto"
    ) -> np.ndarray:
        """Joints to compare, shape (n_joints,), bool (root never)."""
        n = self.db.n_joints
        if isinstance(joints, str) and joints != "auto":
            joints = [j.strip() for j in joints.split(",") if j.strip()]
        if isinstance(joints, list):
            chosen: np.ndarray = np.zeros(n, dtype=bool)
            for name in joints:
                if name not in self.db.joint_names:
                    raise RetrievalError(
                        f"joint must be one of {', '.join(self.db.joint_names[1:])}, got {name!r}",
                        token="joints",
                    )
                chosen[self.db.joint_names.index(name)] = True
        elif (
            variant.continuous_joints
            if query.mode == "continuous" and variant.continuous_joints
            else variant.joints
        ) == "moved":
            chosen = np.asarray(self.moved(query, variant), dtype=bool)
            if not chosen.any():
                chosen = np.ones(n, dtype=bool)
        else:
            chosen = np.ones(n, dtype=bool)
        chosen[0] = False
        return chosen

    def candidate_rows(
        self, query: Query, variant: Variant, chosen: np.ndarray, rows: np.ndarray
    ) -> np.ndarray:
        """Return the database rows the affected-joints index keeps for a query.

        Parameters
        ----------
        query : Query
        variant : Variant
        chosen : ndarray, shape (n_joints,), bool
            Compared joints (:meth:`joint_selection`); only these count as moved.
        rows : ndarray, shape (n_rows,), int
            Rows to choose from.

        Returns
        -------
        ndarray, shape (n_kept,), int
            ``rows`` itself when the variant does not use the index for this mode.
        """
        if not (variant.use_index and query.mode in variant.index_modes and rows.size):
            return rows
        moved = self.moved(query, variant)
        moved[~chosen] = False
        if query.mode in variant.index_moved_only:
            judged: np.ndarray | None = moved
        elif variant.index_judged:
            judged = judged_joints(query.known, moved)
        else:
            judged = None
        return rows[
            candidate_mask(
                self.affected(variant.threshold)[rows],
                moved,
                variant.min_similarity,
                variant.min_candidates,
                judged,
            )
        ]

    def begin(
        self,
        query: Query,
        variant: Variant,
        top: int = 5,
        *,
        joints: str | list[str] = "auto",
        exclude: frozenset[int] | set[int] = frozenset(),
        shard: tuple[int, int] = (0, 1),
        stats: SearchStats | None = None,
        candidates: np.ndarray | None = None,
        direct_below: int | None = None,
    ) -> BoundedSearch:
        """Begin a search for the ``top`` best motions (:meth:`search` runs it to the end).

        Parameters are those of :meth:`search`; ``candidates`` (motion ids, optional) are
        the motions an index over a larger database chose (a sharded database's client
        applies the index over all shards, whose candidate floor is global): this engine's
        index is then not applied again. ``direct_below`` overrides the engine's (a shard
        follows the whole database's candidate count).

        Returns
        -------
        BoundedSearch
        """
        if top < 1:
            raise RetrievalError(f"top must be >= 1, got {top}", token="top")
        shard_index, shard_count = shard
        if not 0 <= shard_index < shard_count:
            raise RetrievalError(f"shard index in [0, {shard_count}) expected, got {shard_index}")
        stats = stats if stats is not None else SearchStats()
        chosen = self.joint_selection(query, variant, joints)
        stats.compared_joints = [self.db.joint_names[j] for j in np.flatnonzero(chosen)]
        prepared, options, kind = self.variant_query(query, variant, chosen)
        rows = np.array_split(np.arange(len(self.ids)), shard_count)[shard_index]
        if exclude:
            rows = rows[~np.isin(self.ids[rows], np.fromiter(exclude, dtype=np.int64))]
        if candidates is None:
            rows = self.candidate_rows(query, variant, chosen, rows)
        else:
            rows = rows[np.isin(self.ids[rows], np.asarray(candidates, dtype=np.int64))]
        stats.candidates = int(rows.size)
        direct = self.direct_below if direct_below is None else direct_below
        return BoundedSearch(self, prepared, options, kind, rows, top, stats, direct)

    def search(
        self,
        query: Query,
        variant: Variant,
        top: int = 5,
        *,
        joints: str | list[str] = "auto",
        exclude: frozenset[int] | set[int] = frozenset(),
        shard: tuple[int, int] = (0, 1),
        stats: SearchStats | None = None,
    ) -> list[Match]:
        """Return the ``top`` best motions for a query.

        Parameters
        ----------
        query : Query
        variant : Variant
        top : int
            Number of results (>= 1).
        joints : "auto", comma-separated names or list of names
            Joints to compare; ``auto`` follows the variant.
        exclude : set of int
            Motion ids never returned (leave-one-out evaluation).
        shard : (index, count)
            Search only the ``index``-th of ``count`` contiguous parts of the database rows.
        stats : SearchStats, optional
            Filled with counts of what was pruned.

        Returns
        -------
        list of Match
            Best first, at most ``top``.
        """
        run = self.begin(
            query, variant, top, joints=joints, exclude=exclude, shard=shard, stats=stats
        )
        return run.advance()

    def match_path(
        self, query: Query, variant: Variant, match: Match, joints: str | list[str] = "auto"
    ) -> tuple[ReferenceResult, np.ndarray, np.ndarray]:
        """Compute the warping path of a match :meth:`search` returned, for figures.

        Computed by the reference DTW (:mod:`puppetcap.retrieval.reference`) on exactly the
        features, weights and options :meth:`search` compared, with the path's end fixed
        at the match's last frame: a figure of it shows the listed result.

        Returns
        -------
        result : ReferenceResult
            Its ``path``, shape (path_length, 2), int: (query frame, clip frame) pairs,
            query frames counting only the kept ones; ``cost``, ``start`` and ``end`` equal
            the match's (to float32 rounding).
        keep : ndarray, shape (n_frames,), bool
            Query frames compared (those with a compared joint known).
        chosen : ndarray, shape (n_joints,), bool
            Joints compared.
        """
        from puppetcap.retrieval.reference import dtw_from_costs, prepared_cost_matrix

        chosen = self.joint_selection(query, variant, joints)
        prepared, options, kind = self.variant_query(query, variant, chosen)
        row = int(np.flatnonzero(self.ids == match.motion_id)[0])
        clips = self.clip_set(kind)
        first, length = int(clips.offsets[row]), int(clips.lengths[row])
        clip = np.transpose(clips.frames_t[:, :, first : first + length], (2, 0, 1))
        costs = prepared_cost_matrix(prepared, clip, options.cost, options.tau)
        result = dtw_from_costs(costs, options, end=match.end)
        keep = (query.known & chosen[None, :]).any(axis=1)
        return result, keep, chosen


class BoundedSearch:
    """A search in progress over its candidate rows (pipeline step 3), resumable.

    :meth:`advance` visits candidates in increasing lower-bound order until none can beat
    the k-th best; it can stop early (``until_full``: once it holds ``top`` matches) and
    resume with a tighter ``threshold`` learnt elsewhere (the k-th best over other shards),
    which prunes as a single search over all of them would.

    Parameters
    ----------
    engine : SearchEngine
    prepared : PreparedQuery
    options : DtwOptions
    kind : str
        Feature kind of the clips.
    rows : ndarray, shape (n_candidates,), int
        Candidate database rows.
    top : int
    stats : SearchStats
    direct_below : int
        With at most this many candidates, every one is compared in full (no bounds).
    """

    def __init__(
        self,
        engine: SearchEngine,
        prepared: PreparedQuery,
        options: DtwOptions,
        kind: str,
        rows: np.ndarray,
        top: int,
        stats: SearchStats,
        direct_below: int,
    ) -> None:
        self.engine = engine
        self.prepared = prepared
        self.options = options
        self.rows = rows
        self.top = top
        self.stats = stats
        #: Best matches so far, ranked (at most ``top``).
        self.best: list[Match] = []
        self._direct = rows.size <= direct_below
        self._pos = 0
        self._chunk = 4
        self._clips = engine.clip_set(kind) if rows.size else None
        self._bounds: np.ndarray = np.zeros((0, prepared.n_frames))
        self._lower: np.ndarray = np.zeros(0)
        self._order: np.ndarray = np.zeros(0, dtype=np.int64)
        if rows.size and not self._direct and self._clips is not None:
            self._bounds = self._clips.frame_bounds(prepared, rows, options)
            n = prepared.n_frames
            if options.norm == "query":
                scale = np.full(rows.size, float(n))
            elif options.norm == "sum":
                scale = n + engine.lengths[rows].astype(np.float64)
            else:
                scale = np.ones(rows.size)
            self._lower = self._bounds.sum(axis=1) / scale
            self._order = np.argsort(self._lower, kind="stable")
        self.done = rows.size == 0

    def _threshold(self, threshold: float) -> float:
        if len(self.best) >= self.top:
            return min(threshold, self.best[self.top - 1].score)
        return threshold

    def _keep(
        self, costs: np.ndarray, starts: np.ndarray, ends: np.ndarray, rows: np.ndarray
    ) -> None:
        e = self.engine
        for c, s, end, row in zip(costs, starts, ends, rows, strict=True):
            if np.isfinite(c):
                self.stats.completed += 1
                self.best.append(Match(int(e.ids[row]), float(c), int(s), int(end), e.trials[row]))
            else:
                self.stats.abandoned += 1
        self.best = merge_top([self.best], self.top)

    def advance(self, threshold: float = np.inf, until_full: bool = False) -> list[Match]:
        """Visit candidates and return the best matches found.

        Parameters
        ----------
        threshold : float
            A score that ``top`` matches elsewhere already reach: candidates that cannot
            reach it are pruned (matches scoring above it may be missing from the result).
        until_full : bool
            Stop as soon as ``top`` matches are held (or every candidate is visited).

        Returns
        -------
        list of Match
            Best first, at most ``top``; exact (equal to comparing every candidate in full)
            for every match scoring at most ``threshold`` once :attr:`done`.
        """
        clips = self._clips
        if self.done or clips is None:
            return list(self.best)
        if self._direct:
            costs, starts, ends = clips.dtw_many(self.prepared, self.rows, self.options, threshold)
            self._keep(costs, starts, ends, self.rows)
            self.done = True
            return list(self.best)
        order, lower = self._order, self._lower
        while self._pos < order.size:
            if until_full and len(self.best) >= self.top:
                return list(self.best)
            limit = self._threshold(threshold)
            if lower[order[self._pos]] > limit:
                self.stats.pruned_by_bound += int(order.size - self._pos)
                self._pos = int(order.size)
                break
            take = order[self._pos : self._pos + self._chunk]
            within = lower[take] <= limit
            self.stats.pruned_by_bound += int(take.size - within.sum())
            # in database order: the batch's clips are read forward through memory
            take = np.sort(take[within])
            self._pos += self._chunk
            self._chunk = min(self._chunk * 2, MAX_CHUNK)
            costs, starts, ends = clips.dtw_many(
                self.prepared, self.rows[take], self.options, limit, self._bounds[take]
            )
            self._keep(costs, starts, ends, self.rows[take])
        self.done = True
        return list(self.best)


def search_sharded(
    engine: SearchEngine,
    query: Query,
    variant: Variant,
    top: int,
    n_shards: int,
    *,
    joints: str | list[str] = "auto",
    exclude: frozenset[int] | set[int] = frozenset(),
) -> list[Match]:
    """Search each of ``n_shards`` shards on its own and merge their top-k lists.

    Equal to ``engine.search(query, variant, top, joints=joints, exclude=exclude)``; each
    shard's search could run on another machine over its part of the database.
    """
    lists = [
        engine.search(query, variant, top, joints=joints, exclude=exclude, shard=(s, n_shards))
        for s in range(n_shards)
    ]
    return merge_top(lists, top)
