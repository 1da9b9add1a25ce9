"""A set of database clips ready for batched DTW: frames, envelopes, and the batch search.

:class:`ClipSet` keeps coarse envelopes for long queries and fine ones for key poses
(see :mod:`puppetcap.retrieval.dtw`).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from puppetcap.retrieval.dtw.bounds import (
    ROW_BOUNDS_BELOW,
    FineEnvelopes,
    _batch_block_bounds,
    _batch_bounds_parallel,
    _batch_bounds_serial,
    _block_minmax,
    _clip_ranges,
    _untranspose,
    remaining_bounds,
)
from puppetcap.retrieval.dtw.options import (
    ENVELOPE_BLOCK,
    FINE_BLOCK,
    PARALLEL_WORK,
    DtwOptions,
    FloatArray,
    _serial_and_parallel,
)
from puppetcap.retrieval.dtw.query import PreparedQuery
from puppetcap.retrieval.dtw.recurrence import _dtw_kernel


def _batch_dtw(
    q, w, cols, frames_t, offsets, lengths, clips, codes, tau, threshold, rests, penalty
):
    """:func:`_dtw_kernel` of the query against each listed clip: (costs, starts, ends), (k,)."""
    k = clips.shape[0]
    costs = np.empty(k, dtype=np.float64)
    starts = np.empty(k, dtype=np.int64)
    ends = np.empty(k, dtype=np.int64)
    kind, step, subsequence, norm, band = codes[0], codes[1], codes[2] != 0, codes[3], codes[4]
    for c in numba.prange(k):
        clip = clips[c]
        costs[c], starts[c], ends[c] = _dtw_kernel(
            q,
            w,
            cols,
            frames_t,
            offsets[clip],
            lengths[clip],
            kind,
            step,
            subsequence,
            norm,
            band,
            tau,
            threshold,
            rests[c],
            penalty,
        )
    return costs, starts, ends


_batch_dtw_serial, _batch_dtw_parallel = _serial_and_parallel(_batch_dtw, error_model="numpy")


def _envelopes(
    frames: np.ndarray, offsets: np.ndarray, lengths: np.ndarray, block: int
) -> tuple[NDArray[np.int64], NDArray[np.float32], NDArray[np.float32]]:
    """Per-block envelopes of clips stored back to back (see :class:`ClipSet`).

    Returns ``block_offsets`` (n_clips + 1,): the first block of each clip, and ``lo_t``,
    ``hi_t`` of shape (n_groups, n_dims, n_blocks) float32.
    """
    counts = (lengths + block - 1) // block
    block_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if lengths.size:
        starts = np.concatenate(
            [off + np.arange(0, n, block) for off, n in zip(offsets, lengths, strict=True)]
        )
        ends = np.minimum(starts + block, np.repeat(offsets + lengths, counts))
    else:
        starts = ends = np.zeros(0, dtype=np.int64)
    lo_t = np.empty(frames.shape[1:] + (starts.size,), dtype=np.float32)
    hi_t = np.empty_like(lo_t)
    _block_minmax(frames, starts, ends, lo_t, hi_t)
    return block_offsets, lo_t, hi_t


class ClipSet:
    """Many clips in one array, with per-block envelopes, for batched bounded DTW.

    Parameters
    ----------
    frames : ndarray, shape (total_frames, n_groups, n_dims)
        Clips stored back to back (float32 or float64).
    offsets, lengths : ndarray, shape (n_clips,), int
        Row of each clip's first frame and its number of frames.
    block : int
        Frames per envelope block.
    fine_block : int
        Frames per block of the finer envelopes that bound short queries (fewer than
        :data:`ROW_BOUNDS_BELOW` frames, per-dimension costs).
    fine_groups : int, optional
        Leading groups given fine envelopes (default: all); short queries comparing others
        take the coarse ones.
    """

    def __init__(
        self,
        frames: np.ndarray,
        offsets: np.ndarray,
        lengths: np.ndarray,
        block: int = ENVELOPE_BLOCK,
        fine_block: int = FINE_BLOCK,
        fine_groups: int | None = None,
    ) -> None:
        if block < 1 or fine_block < 1:
            raise ValueError(f"blocks must be >= 1 frame, got {block} and {fine_block}")
        self.offsets = np.ascontiguousarray(offsets, dtype=np.int64)
        self.lengths = np.ascontiguousarray(lengths, dtype=np.int64)
        if frames.ndim != 3:
            raise ValueError(
                f"frames must have shape (total, n_groups, n_dims), got {frames.shape}"
            )
        #: Leading groups with fine envelopes.
        self.fine_groups = frames.shape[1] if fine_groups is None else fine_groups
        if not 0 <= self.fine_groups <= frames.shape[1]:
            raise ValueError(f"fine_groups must be in [0, {frames.shape[1]}], got {fine_groups}")
        if np.any(self.lengths < 1):
            raise ValueError("every clip needs at least one frame")
        if self.lengths.size and int((self.offsets + self.lengths).max()) > frames.shape[0]:
            raise ValueError("clip offsets and lengths run past the frames array")
        #: Clips transposed to (n_groups, n_dims, total_frames), float32: the kernels' layout.
        self.frames_t = np.ascontiguousarray(np.transpose(frames, (1, 2, 0)), dtype=np.float32)
        contiguous = np.ascontiguousarray(frames)
        self.block = block
        #: Per-block envelopes, shape (n_groups, n_dims, n_blocks), float32: clip ``c`` has
        #: blocks ``block_offsets[c] .. block_offsets[c + 1] - 1``, of ``block`` frames each
        #: from its first frame (the last may be shorter).
        self.block_offsets, self.lo_t, self.hi_t = _envelopes(
            contiguous, self.offsets, self.lengths, block
        )
        #: Each clip's smallest and largest value per row (group * n_dims + dim), shape
        #: (n_clips, n_groups * n_dims), float32.
        self.low, self.high = _clip_ranges(self.lo_t, self.hi_t, self.block_offsets)
        self.fine_block = fine_block
        #: Envelopes of the leading ``fine_groups`` groups at ``fine_block`` frames per
        #: block, clip-major: the bounds of short queries.
        fine_offsets, fine_lo_t, fine_hi_t = _envelopes(
            contiguous[:, : self.fine_groups], self.offsets, self.lengths, fine_block
        )
        self.fine = FineEnvelopes.build(fine_lo_t, fine_hi_t, fine_offsets, self.low, self.high)
        self._lo_hi: tuple[FloatArray, FloatArray] | None = None

    @property
    def lo_hi(self) -> tuple[FloatArray, FloatArray]:
        """Envelopes as (n_blocks, n_groups, n_dims) float64, made on first use.

        Only the per-joint costs (geodesic, euclidean) need this layout.
        """
        if self._lo_hi is None:
            self._lo_hi = (_untranspose(self.lo_t), _untranspose(self.hi_t))
        return self._lo_hi

    def leading_groups(self, count: int) -> ClipSet:
        """Return these clips restricted to their first ``count`` groups, sharing this memory.

        For feature kinds that extend another (e.g. angles followed by their velocities):
        the shorter kind's set costs no second copy of the frames.

        Parameters
        ----------
        count : int
            Number of leading groups kept, 1 <= count <= n_groups.

        Returns
        -------
        ClipSet
        """
        if not 1 <= count <= self.frames_t.shape[0]:
            raise ValueError(f"count must be in [1, {self.frames_t.shape[0]}], got {count}")
        view = object.__new__(ClipSet)
        view.offsets = self.offsets
        view.lengths = self.lengths
        view.block = self.block
        view.block_offsets = self.block_offsets
        view.low = self.low
        view.high = self.high
        view.fine_block = self.fine_block
        # clip-major, row by row: the view reads the leading rows of each clip's stretch
        view.fine_groups = min(self.fine_groups, count)
        view.fine = self.fine
        # slices along the first axis of C-ordered arrays stay C-contiguous views
        view.frames_t = self.frames_t[:count]
        view.lo_t = self.lo_t[:count]
        view.hi_t = self.hi_t[:count]
        view._lo_hi = None
        return view

    @property
    def n_clips(self) -> int:
        """Number of clips."""
        return int(self.offsets.shape[0])

    def _parallel(self, query: PreparedQuery, clips: np.ndarray, per_frame: int) -> bool:
        """Whether a batch is worth the thread start-up (serial below ~PARALLEL_WORK)."""
        work = int(self.lengths[clips].sum()) * query.n_frames * per_frame
        return work >= PARALLEL_WORK and numba.get_num_threads() > 1

    def frame_bounds(
        self, query: PreparedQuery, clips: np.ndarray, options: DtwOptions
    ) -> FloatArray:
        """Per-frame lower bounds of the query against each listed clip, shape (k, n)."""
        if clips.size == 0:
            return np.zeros((0, query.n_frames))
        clips = np.ascontiguousarray(clips, dtype=np.int64)
        kind = options.codes[0]
        if kind <= 2:
            args = (query.values, query.weights, query.columns)
            fine = query.n_frames < ROW_BOUNDS_BELOW and (
                query.columns.size == 0 or int(query.columns.max()) < self.fine_groups
            )
            if fine:
                out = self.fine.bounds(query, clips, kind, options.tau)
            else:
                out = _batch_block_bounds(
                    *args,
                    self.lo_t,
                    self.hi_t,
                    self.block_offsets,
                    self.low,
                    self.high,
                    clips,
                    kind,
                    options.tau,
                )
            return np.asarray(out)
        run = (
            _batch_bounds_parallel
            if self._parallel(query, clips, 1) and self.block > 1
            else _batch_bounds_serial
        )
        lo, hi = self.lo_hi
        return np.asarray(
            run(
                query.values,
                query.weights,
                query.columns,
                lo,
                hi,
                self.block_offsets,
                clips,
                options.codes[0],
                options.tau,
            )
        )

    def dtw_many(
        self,
        query: PreparedQuery,
        clips: np.ndarray,
        options: DtwOptions,
        threshold: float = np.inf,
        frame_bounds: np.ndarray | None = None,
    ) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64]]:
        """Bounded DTW of the query against each listed clip (in parallel for big batches).

        Parameters
        ----------
        query : PreparedQuery
        clips : ndarray, shape (k,), int
            Clip indices.
        options : DtwOptions
        threshold : float
            Clips whose normalised cost exceeds it get ``inf`` (abandoned as soon as it must).
        frame_bounds : ndarray, shape (k, n), optional

        Returns
        -------
        costs : ndarray, shape (k,)
        starts, ends : ndarray, shape (k,), int
        """
        kind, step, norm = options.codes
        clips = np.ascontiguousarray(clips, dtype=np.int64)
        rests: np.ndarray = (
            np.zeros((clips.shape[0], query.n_frames))
            if frame_bounds is None
            else remaining_bounds(frame_bounds)
        )
        codes = np.array([kind, step, int(options.subsequence), norm, options.band], dtype=np.int64)
        run = _batch_dtw_parallel if self._parallel(query, clips, self.block) else _batch_dtw_serial
        costs, starts, ends = run(
            query.values,
            query.weights,
            query.columns,
            self.frames_t,
            self.offsets,
            self.lengths,
            clips,
            codes,
            options.tau,
            float(threshold),
            np.ascontiguousarray(rests),
            float(options.step_penalty),
        )
        return np.asarray(costs), np.asarray(starts), np.asarray(ends)
