"""DTW options and constants: cost kinds, step patterns, normalisations, block sizes.

Also :func:`_serial_and_parallel`, how the batch kernels are compiled twice (serial and
threaded). Conventions and the method: :mod:`puppetcap.retrieval.dtw`.
"""

from __future__ import annotations

import types
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Local cost names, in kernel code order.
COST_KINDS = ("canberra-paper", "canberra", "l1", "geodesic", "euclidean")

STEPS = ("symmetric", "keyframe")

NORMS = ("none", "query", "sum")

#: Softening of the robust Canberra denominator, radians.
CANBERRA_TAU = 0.35

#: Factor applied to lower bounds so float32 rounding in the kernels never beats them.
BOUND_MARGIN = 1.0 - 1e-4

#: Batches with fewer (query frame x clip frame) cells than this run on one thread: below
#: it, starting the thread pool costs more than it saves on a busy machine.
PARALLEL_WORK = 4_000_000

#: Clip frames per envelope block in :func:`clip_envelopes` and :class:`ClipSet`.
ENVELOPE_BLOCK = 16

FINE_BLOCK = 4

_INF = np.inf


@dataclass(frozen=True)
class DtwOptions:
    """How to compare a query with a clip.

    Attributes
    ----------
    cost : str
        One of :data:`COST_KINDS`.
    step : str
        One of :data:`STEPS`.
    subsequence : bool
        Open begin and end in the clip.
    norm : str
        One of :data:`NORMS`.
    band : int
        Sakoe-Chiba radius in frames for full (non-subsequence) DTW; ``-1`` for none.
    tau : float, radians
        Softening of the robust Canberra denominator.
    step_penalty : float, local-cost units
        Added to every non-diagonal step of the symmetric pattern (a query frame matched
        to the clip frame of the previous query frame, or a clip frame to the query frame of
        the previous clip frame), before normalisation. 0: the plain recursion. With
        ``norm="query"`` a path that squeezes the whole query onto a few clip frames
        otherwise costs no more than the diagonal, so a query can match a nearly still
        stretch of an unrelated clip; the penalty makes a warp pay for itself.
    """

    cost: str = "canberra"
    step: str = "symmetric"
    subsequence: bool = True
    norm: str = "query"
    band: int = -1
    tau: float = CANBERRA_TAU
    step_penalty: float = 0.0

    def __post_init__(self) -> None:
        """Check the fields' shapes and values (an error naming the field otherwise)."""
        if self.cost not in COST_KINDS:
            raise ValueError(f"cost must be one of {', '.join(COST_KINDS)}, got {self.cost!r}")
        if self.step not in STEPS:
            raise ValueError(f"step must be one of {', '.join(STEPS)}, got {self.step!r}")
        if self.norm not in NORMS:
            raise ValueError(f"norm must be one of {', '.join(NORMS)}, got {self.norm!r}")
        if self.band >= 0 and (self.subsequence or self.step != "symmetric"):
            raise ValueError(
                "a warping band applies to full symmetric DTW only (subsequence=False)"
            )
        if not self.tau >= 0:
            raise ValueError(f"tau must be >= 0, got {self.tau}")
        if not 0 <= self.step_penalty < np.inf:
            raise ValueError(f"step_penalty must be finite and >= 0, got {self.step_penalty}")
        if self.step_penalty > 0 and self.step != "symmetric":
            raise ValueError("a step penalty applies to the symmetric step only")

    @property
    def codes(self) -> tuple[int, int, int]:
        """Kernel codes ``(cost, step, norm)``."""
        return (
            COST_KINDS.index(self.cost),
            STEPS.index(self.step),
            NORMS.index(self.norm),
        )


#: 2 pi in float32, for wrapping angle differences in the per-dimension cost loops.
_TWO_PI32 = np.float32(2.0 * np.pi)

_TINY32 = np.float32(np.finfo(np.float32).tiny)


def _serial_and_parallel(impl, **flags):
    """``impl`` compiled twice: serial, and parallel (its ``numba.prange`` spread over threads).

    numba names a function's on-disk cache after its qualified name and keys it by
    signature, not by compile flags, so two builds of one function would load each other's
    machine code. The parallel build is therefore made from a copy of ``impl`` renamed
    ``<name>_parallel``, which gets its own cache files.
    """
    name = impl.__name__ + "_parallel"
    copy = types.FunctionType(impl.__code__, impl.__globals__, name, impl.__defaults__)
    copy.__qualname__ = name
    copy.__doc__ = impl.__doc__
    serial = numba.njit(cache=True, **flags)(impl)
    parallel = numba.njit(cache=True, parallel=True, **flags)(copy)
    return serial, parallel


def _check_inputs(q: np.ndarray, known: np.ndarray, x: np.ndarray | None = None) -> None:
    if q.ndim != 3:
        raise ValueError(f"query must have shape (n, n_joints, n_dims), got {q.shape}")
    if known.shape != q.shape[:2]:
        raise ValueError(f"known must have shape {q.shape[:2]}, got {known.shape}")
    if q.shape[0] == 0:
        raise ValueError("query has no frames")
    if x is not None:
        if x.ndim != 3 or x.shape[1:] != q.shape[1:]:
            raise ValueError(f"clip shape {x.shape} does not match query shape {q.shape}")
        if x.shape[0] == 0:
            raise ValueError("clip has no frames")
