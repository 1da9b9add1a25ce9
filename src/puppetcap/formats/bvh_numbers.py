"""A compiled reader for the MOTION block of a BVH file: decimal numbers in rows.

:func:`parse_rows` reads whitespace-separated decimal numbers, one row per line, with a
fixed number of values per row, into a float64 array. It gives exactly the values
``float(token)`` gives: a number whose digits form an integer ``m < 2**53`` with a
decimal exponent ``|e| <= 22`` is ``m * 10**e`` or ``m / 10**-e``, a single correctly
rounded IEEE operation on two exactly representable numbers (Clinger's fast path).
Other numbers (more than 15 significant digits, huge exponents) and every malformed
row make it report failure; the caller then uses a slower exact path that also says
where the problem is. It is compiled with numba on first use (cached on disk).
"""

from __future__ import annotations

import numba
import numpy as np

from puppetcap.skeleton.model import FloatArray

__all__ = ["MALFORMED", "NOT_FAST", "OK", "parse_rows"]

#: Status codes of :func:`parse_rows`.
OK = 0
MALFORMED = 1
NOT_FAST = 2

_POW10 = np.array([10.0**k for k in range(23)])
_MAX_EXACT = 2**53


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _parse(
    buf: np.ndarray, start: int, out: np.ndarray, pow10: np.ndarray
) -> int:  # pragma: no cover
    """Fill ``out`` from ``buf[start:]``, whose last byte is ``\\n``; returns a status.

    The final newline stops every digit loop, so none of them needs a bounds test.
    """
    n_rows, n_cols = out.shape
    total = n_rows * n_cols
    flat = out.reshape(total)
    n = buf.shape[0]
    k = 0  # values stored
    row_start = 0  # k at the start of the current row
    i = start
    while i < n:
        c = buf[i]
        if c == 13 and buf[i + 1] != 10:
            return MALFORMED  # a lone CR breaks the line in the general path: leave it to it
        if c == 32 or c == 9 or c == 13 or c == 11 or c == 12:
            i += 1
            continue
        if c == 10:  # a line ends: a non-empty row must be complete
            if k != row_start:
                if k - row_start != n_cols:
                    return MALFORMED
                row_start = k
            i += 1
            continue
        if k - row_start >= n_cols or k >= total:
            return MALFORMED
        negative = c == 45  # -
        if c == 45 or c == 43:  # - +
            i += 1
        begin = i
        mantissa = 0
        d = np.uint8(buf[i] - 48)
        while d < 10:
            mantissa = mantissa * 10 + int(d)
            i += 1
            d = np.uint8(buf[i] - 48)
        digits = i - begin
        frac_digits = 0
        if buf[i] == 46:  # .
            i += 1
            frac_begin = i
            d = np.uint8(buf[i] - 48)
            while d < 10:
                mantissa = mantissa * 10 + int(d)
                i += 1
                d = np.uint8(buf[i] - 48)
            frac_digits = i - frac_begin
            digits += frac_digits
        if digits == 0:
            return MALFORMED
        exponent = 0
        if buf[i] == 101 or buf[i] == 69:  # e E
            i += 1
            exp_negative = buf[i] == 45
            if buf[i] == 45 or buf[i] == 43:
                i += 1
            exp_begin = i
            d = np.uint8(buf[i] - 48)
            while d < 10:
                if exponent < 100000:
                    exponent = exponent * 10 + int(d)
                i += 1
                d = np.uint8(buf[i] - 48)
            if i == exp_begin:
                return MALFORMED
            if exp_negative:
                exponent = -exponent
        c = buf[i]
        if not (c == 32 or c == 10 or c == 9 or c == 13 or c == 11 or c == 12):
            return MALFORMED
        # More than 18 digits may have overflowed the mantissa: it is not used then.
        if digits > 18 or mantissa > _MAX_EXACT:
            return NOT_FAST
        scale = exponent - frac_digits
        if scale == 0:
            value = float(mantissa)
        elif -22 <= scale < 0:
            value = float(mantissa) / pow10[-scale]
        elif 0 < scale <= 22:
            value = float(mantissa) * pow10[scale]
        elif mantissa == 0:
            value = 0.0
        else:
            return NOT_FAST
        flat[k] = -value if negative else value
        k += 1
    return OK if k == total and row_start == k else MALFORMED


def parse_rows(data: bytes, n_rows: int, n_cols: int, start: int = 0) -> tuple[int, FloatArray]:
    """Parse ``n_rows`` lines of ``n_cols`` decimal numbers each.

    Parameters
    ----------
    data : bytes
        ASCII text; lines end with ``\\n`` (a ``\\r`` before it is whitespace; any other
        ``\\r`` makes the text count as malformed); blank lines are skipped.
    n_rows, n_cols : int
    start : int
        Offset in ``data`` where the rows begin.

    Returns
    -------
    status : int
        :data:`OK`, or non-zero when the text is malformed or holds a number outside
        the exact fast path (the array is then meaningless).
    values : ndarray, shape (n_rows, n_cols)
    """
    size = len(data) - start
    # Each value takes at least two bytes (a digit and a separator), which bounds a
    # plausible row count before any memory is allocated for it.
    if n_rows * n_cols > size // 2 + 1:
        return MALFORMED, np.zeros((0, n_cols))
    if not data.endswith(b"\n"):
        data += b"\n"  # the one case that copies: a file without a final newline
    buf = np.frombuffer(data, dtype=np.uint8)
    out = np.empty((n_rows, n_cols), dtype=np.float64)
    status = int(_parse(buf, start, out, _POW10))
    return status, out
