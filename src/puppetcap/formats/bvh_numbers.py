"""A compiled reader for the MOTION block of a BVH file: decimal numbers in rows.

:func:`parse_rows` reads whitespace-separated decimal numbers, one row per line, with a
fixed number of values per row, into a float64 array. It gives exactly the values
``float(token)`` gives: a number whose digits form an integer ``m <= 2**53`` with a
decimal exponent ``|e| <= 22`` is ``m * 10**e`` or ``m / 10**-e``, a single correctly
rounded IEEE operation on two exactly representable numbers (Clinger's fast path).
Every other well-formed number (more than 18 significant digits, huge or tiny
exponents, subnormals) is noted by position and converted afterwards with ``float()``
itself, up to ``max_slow`` of them; past that, and on every malformed row, it reports
failure and the caller uses a slower exact path that also says where the problem is.

The loop is byte-wise and branchy, which suits the branch predictor on the regular text
of a MOTION block (word-wise SWAR digit parsing was tried and was slower: it chains
each number's end to the next number's start through loads and bit counts, where
predicted branches let the processor run ahead). Array items are loaded and stored
through two small intrinsics, without numba's negative-index wraparound (7 % of the
time). It is compiled with numba on first use (cached on disk).
"""

from __future__ import annotations

import math
import mmap
from collections.abc import Callable
from typing import Any, cast

import numba
import numpy as np
import numpy.typing as npt
from numba.core import types
from numba.core.extending import intrinsic

from puppetcap.skeleton.model import FloatArray

__all__ = ["MALFORMED", "NOT_FAST", "OK", "parse_rows"]

#: Status codes of :func:`parse_rows`.
OK = 0
MALFORMED = 1
NOT_FAST = 2

_POW10 = np.array([10.0**k for k in range(23)])
_MAX_EXACT = np.uint64(2**53)
_U10 = np.uint64(10)


def _is_flat_array(array: Any) -> bool:
    return isinstance(array, types.Array) and array.ndim == 1 and array.layout == "C"


@intrinsic
def _load_item(typingctx: Any, array: Any, index: Any) -> Any:  # pragma: no cover
    """``array[index]`` for a 1-D C-contiguous array, with no index wraparound or check.

    Numba's own indexing adds a test for negative indices to every access (and its
    stores are slower still); the loops below only use indices they have checked.
    """
    if not (_is_flat_array(array) and isinstance(index, types.Integer)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        return builder.load(builder.gep(data, [args[1]]))

    return array.dtype(array, index), codegen


@intrinsic
def _store_item(typingctx: Any, array: Any, index: Any, value: Any) -> Any:  # pragma: no cover
    """``array[index] = value`` for a 1-D C-contiguous array (see :func:`_load_item`)."""
    if not (_is_flat_array(array) and isinstance(index, types.Integer) and value == array.dtype):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        builder.store(args[2], builder.gep(data, [args[1]]))
        return context.get_dummy_value()

    return types.none(array, index, value), codegen


# As called from compiled code (the intrinsics' Python signatures include the typing
# context).
_byte = cast(Callable[[npt.NDArray[np.uint8], int], int], _load_item)
_item = cast(Callable[[FloatArray, int], float], _load_item)
_set_item = cast(Callable[[FloatArray, int, float], None], _store_item)


@numba.njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _parse(
    buf: npt.NDArray[np.uint8],
    start: int,
    out: FloatArray,
    pow10: FloatArray,
    slow: npt.NDArray[np.int64],
) -> tuple[int, int]:  # pragma: no cover
    r"""Fill ``out`` from ``buf[start:]``, whose last byte is ``\\n``.

    Returns ``(status, n_slow)``: numbers outside the fast path are left in ``out`` as
    0 and listed in ``slow[:n_slow]`` as rows ``(flat index, first byte, end byte)``;
    more than ``len(slow)`` of them give :data:`NOT_FAST`. The final newline stops every
    digit loop, so none of them needs a bounds test.
    """
    n_rows, n_cols = out.shape
    total = n_rows * n_cols
    flat = out.reshape(total)
    n = buf.shape[0]
    capacity = slow.shape[0]
    n_slow = 0
    k = 0  # values stored
    row_start = 0  # k at the start of the current row
    row_end = min(n_cols, total)  # k at its end
    i = start
    while i < n:
        c = _byte(buf, i)
        if c <= 32:  # whitespace: one test for the common case, a number
            if c == 32 or c == 9:
                i += 1
                continue
            if c == 10:  # a line ends: a non-empty row must be complete
                if k != row_start:
                    if k != row_end:
                        return MALFORMED, n_slow
                    row_start = k
                    row_end = min(k + n_cols, total)
                i += 1
                continue
            if c == 11 or c == 12 or (c == 13 and _byte(buf, i + 1) == 10):
                i += 1
                continue
            return MALFORMED, n_slow  # a lone CR (a line break for the general path), NUL, ...
        if k >= row_end:  # a row too long, or one row too many
            return MALFORMED, n_slow
        negative = c == 45  # -
        sign = -1.0 if negative else 1.0
        token_start = i
        i += int(negative) + int(c == 43)
        mantissa = np.uint64(0)  # modulo 2**64: used only if no digit was lost
        begin = i
        d = np.uint8(_byte(buf, i) - 48)
        while d < 10:
            mantissa = mantissa * _U10 + np.uint64(d)
            i += 1
            d = np.uint8(_byte(buf, i) - 48)
        digits = i - begin
        frac_digits = 0
        if _byte(buf, i) == 46:  # .
            i += 1
            begin = i
            d = np.uint8(_byte(buf, i) - 48)
            while d < 10:
                mantissa = mantissa * _U10 + np.uint64(d)
                i += 1
                d = np.uint8(_byte(buf, i) - 48)
            frac_digits = i - begin
            digits += frac_digits
        if digits == 0:
            return MALFORMED, n_slow
        exponent = 0
        if _byte(buf, i) == 101 or _byte(buf, i) == 69:  # e E
            i += 1
            exp_negative = _byte(buf, i) == 45
            if _byte(buf, i) == 45 or _byte(buf, i) == 43:
                i += 1
            exp_begin = i
            d = np.uint8(_byte(buf, i) - 48)
            while d < 10:
                if exponent < 100000:
                    exponent = exponent * 10 + int(d)
                i += 1
                d = np.uint8(_byte(buf, i) - 48)
            if i == exp_begin:
                return MALFORMED, n_slow
            if exp_negative:
                exponent = -exponent
        c = _byte(buf, i)
        if not (c == 32 or c == 10 or c == 9 or c == 13 or c == 11 or c == 12):
            return MALFORMED, n_slow
        scale = exponent - frac_digits
        # More than 18 digits may have overflowed the mantissa: it is not used then.
        fast = digits <= 18 and mantissa <= _MAX_EXACT
        value = 0.0
        if fast:
            if scale == 0:
                value = float(mantissa)
            elif -22 <= scale < 0:
                value = float(mantissa) / _item(pow10, -scale)
            elif 0 < scale <= 22:
                value = float(mantissa) * _item(pow10, scale)
            elif mantissa != np.uint64(0):
                fast = False
        if not fast:
            if n_slow == capacity:
                return NOT_FAST, n_slow
            slow[n_slow, 0] = k
            slow[n_slow, 1] = token_start
            slow[n_slow, 2] = i
            n_slow += 1
        _set_item(flat, k, sign * value)  # -1.0 * 0.0 is -0.0, as float("-0") is
        k += 1
        if c == 32:  # the usual separator: skip it here rather than in a loop trip
            i += 1
    return (OK if k == total and row_start == k else MALFORMED), n_slow


def parse_rows(
    data: bytes | mmap.mmap,
    n_rows: int,
    n_cols: int,
    start: int = 0,
    max_slow: int = 0,
) -> tuple[int, FloatArray]:
    r"""Parse ``n_rows`` lines of ``n_cols`` decimal numbers each.

    Parameters
    ----------
    data : bytes or mmap.mmap
        ASCII text; lines end with ``\\n`` (a ``\\r`` before it is whitespace; any other
        ``\\r`` makes the text count as malformed); blank lines are skipped.
    n_rows, n_cols : int
    start : int
        Offset in ``data`` where the rows begin (0 to ``len(data)``).
    max_slow : int
        How many numbers outside the exact fast path (see the module docstring) are
        converted one by one with ``float()``; with more, the status is
        :data:`NOT_FAST`. A number that ``float()`` makes infinite (``1e999``) makes
        the text count as malformed, as BVH values must be finite.

    Returns
    -------
    status : int
        :data:`OK`, or non-zero when the text is malformed (:data:`MALFORMED`) or holds
        more than ``max_slow`` numbers outside the fast path (:data:`NOT_FAST`); the
        array is then meaningless.
    values : ndarray, shape (n_rows, n_cols)
        Exactly ``float(token)`` for every number.

    Raises
    ------
    ValueError
        If ``start`` is outside ``data``.
    """
    size = len(data) - start
    if start < 0 or size < 0:
        raise ValueError(f"start must be in 0..{len(data)}, got {start}")
    # Each value takes at least two bytes (a digit and a separator), which bounds a
    # plausible row count before any memory is allocated for it.
    if n_rows * n_cols > size // 2 + 1:
        return MALFORMED, np.zeros((0, n_cols))
    if not data or data[-1] != ord("\n"):
        data = bytes(data) + b"\n"  # the one case that copies: a file without a final newline
    buf = np.frombuffer(data, dtype=np.uint8)
    out = np.empty((n_rows, n_cols), dtype=np.float64)
    slow = np.empty((max(max_slow, 0), 3), dtype=np.int64)
    status, n_slow = _parse(buf, start, out, _POW10, slow)
    if status != OK:
        return int(status), out
    flat = out.reshape(-1)
    for index, first, end in slow[:n_slow].tolist():
        value = float(data[first:end])
        if not math.isfinite(value):
            return MALFORMED, out
        flat[index] = value
    return OK, out
