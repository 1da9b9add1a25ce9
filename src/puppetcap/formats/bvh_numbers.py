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

Digits are read eight at a time: eight bytes loaded as one little-endian 64-bit word,
the length of the digit run found from a per-byte "not a digit" mask (its trailing zero
bits), and the run's value computed with three multiplications (the SWAR method of
D. Lemire's fast_float). That leaves about one hard-to-predict branch per number instead
of one per digit. It is compiled with numba on first use (cached on disk).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.core.extending import intrinsic
from numba.cpython.unsafe.numbers import trailing_zeros

from puppetcap.skeleton.model import FloatArray

__all__ = ["MALFORMED", "NOT_FAST", "OK", "parse_rows"]

#: Status codes of :func:`parse_rows`.
OK = 0
MALFORMED = 1
NOT_FAST = 2

_POW10 = np.array([10.0**k for k in range(23)])
_POW10_INT = np.array([10**k for k in range(9)], dtype=np.uint64)
_MAX_EXACT = np.uint64(2**53)
_LOW_NIBBLES = np.uint64(0x0F0F0F0F0F0F0F0F)
_HIGH_NIBBLES = np.uint64(0xF0F0F0F0F0F0F0F0)
_THREES = np.uint64(0x3030303030303030)
_SIXES = np.uint64(0x0606060606060606)
_PAIR_MASK = np.uint64(0x000000FF000000FF)
_MUL_HIGH_PAIRS = np.uint64(100 + (1000000 << 32))
_MUL_LOW_PAIRS = np.uint64(1 + (10000 << 32))
_ONES_33 = np.uint64(0x2121212121212121)
_HIGH_BITS = np.uint64(0x8080808080808080)
_U3 = np.uint64(3)
_U8 = np.uint64(8)
_U10 = np.uint64(10)
_U16 = np.uint64(16)
_U32 = np.uint64(32)


@intrinsic
def _load_u64(typingctx, buf, index):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The eight bytes ``buf[index:index + 8]`` as a little-endian uint64 (unaligned load).

    The caller guarantees ``index + 8 <= len(buf)``.
    """
    if not (
        isinstance(buf, types.Array)
        and buf.dtype == types.uint8
        and buf.layout == "C"
        and isinstance(index, types.Integer)
    ):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        array = context.make_array(signature.args[0])(context, builder, args[0])
        address = builder.gep(array.data, [args[1]])
        word = builder.bitcast(address, ir.IntType(64).as_pointer())
        return builder.load(word, align=1)

    return types.uint64(buf, index), codegen


@numba.njit(nogil=True)
def _not_digits(word):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Per byte of ``word``: non-zero exactly where the byte is not an ASCII digit.

    Exact up to the first non-digit byte, which is all that is used (a carry out of a
    byte >= 0xFA can only disturb the bytes above it).
    """
    return ((word & _HIGH_NIBBLES) ^ _THREES) | (((word + _SIXES) & _HIGH_NIBBLES) ^ _THREES)


@numba.njit(nogil=True)
def _below_33(word):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Per byte: 0x80 where the byte is < 33 (space, tab, line breaks, controls).

    Exact up to the first such byte (a borrow only disturbs the bytes above it).
    """
    return (word - _ONES_33) & ~word & _HIGH_BITS


@numba.njit(nogil=True)
def _first_byte(mask):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Index (0 to 7) of the lowest non-zero byte of ``mask``; 8 if there is none."""
    return np.int64(trailing_zeros(mask) >> _U3)  # trailing_zeros(0) is 64


@numba.njit(nogil=True)
def _digits_value(word, count):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The value of the decimal digits in the first ``count`` (0 to 8) bytes of ``word``.

    ``word`` holds the bytes little-endian (first byte lowest). The bytes are moved to
    the top with zeros below (two shifts, as a shift by 64 is undefined), then combined
    into pairs and the pairs into one number with three multiplications.
    """
    half_shift = np.uint64(32 - 4 * count)
    digits = ((word << half_shift) << half_shift) & _LOW_NIBBLES
    digits = digits * _U10 + (digits >> _U8)  # even bytes: digit pairs 0..99
    return (
        (digits & _PAIR_MASK) * _MUL_HIGH_PAIRS + ((digits >> _U16) & _PAIR_MASK) * _MUL_LOW_PAIRS
    ) >> _U32


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _parse(buf, start, out, pow10, pow10_int, slow):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Fill ``out`` from ``buf[start:]``, whose last byte is ``\\n``.

    Returns ``(status, n_slow)``: numbers outside the fast path are left in ``out`` as
    0 and listed in ``slow[:n_slow]`` as rows ``(flat index, first byte, end byte)``;
    more than ``len(slow)`` of them give :data:`NOT_FAST`.

    A number of the form ``[+-]digits[.digits]`` with at most 8 digits on either side
    of the point and at most 15 bytes in all takes the word-wise path, whose only
    dependency from one number to the next is the position of its end (found with one
    mask over 16 bytes); everything else (exponents, long numbers, errors, the last 32
    bytes) is read byte by byte.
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
        c = buf[i]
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
        if c == 13 or c == 11 or c == 12:
            if c == 13 and buf[i + 1] != 10:
                return MALFORMED, n_slow  # a lone CR breaks the line in the general path
            i += 1
            continue
        if k >= row_end:  # a row too long, or one row too many
            return MALFORMED, n_slow
        negative = c == 45  # -
        sign = -1.0 if negative else 1.0
        if i + 32 <= n:
            # The token ends at the first byte < 33 within 16 bytes.
            end0 = _first_byte(_below_33(_load_u64(buf, i)))
            end1 = _first_byte(_below_33(_load_u64(buf, i + 8)))
            length = end0 if end0 < 8 else 8 + end1
            signed = np.int64(negative) + np.int64(c == 43)  # + or -
            first = i + signed
            n_body = length - signed
            int_word = _load_u64(buf, first)
            int_digits = _first_byte(_not_digits(int_word))
            has_point = int_digits < n_body
            frac_digits = n_body - int_digits - 1 if has_point else 0
            frac_word = _load_u64(buf, first + int_digits + 1)
            frac_run = _first_byte(_not_digits(frac_word))
            well_formed = (
                (length < 16)
                & (int_digits + frac_digits > 0)
                & ((int_digits == n_body) | ((buf[first + int_digits] == 46) & (frac_run == frac_digits)))
            )
            if well_formed:
                mantissa = _digits_value(int_word, int_digits) * pow10_int[frac_digits] + _digits_value(
                    frac_word, frac_digits
                )
                if mantissa <= _MAX_EXACT:
                    # m / 10**f with m < 2**53 and f <= 8: one correctly rounded division.
                    flat[k] = sign * (float(mantissa) / pow10[frac_digits])
                    k += 1
                    i += length + np.int64(buf[i + length] == 32)  # and a space after it
                    continue
        token_start = i
        i += np.int64(negative) + np.int64(c == 43)
        mantissa = np.uint64(0)  # modulo 2**64: used only if no digit was lost
        digits = 0
        d = np.uint8(buf[i] - 48)
        while d < 10:
            mantissa = mantissa * _U10 + np.uint64(d)
            digits += 1
            i += 1
            d = np.uint8(buf[i] - 48)
        frac_digits = 0
        if buf[i] == 46:  # .
            i += 1
            d = np.uint8(buf[i] - 48)
            while d < 10:
                mantissa = mantissa * _U10 + np.uint64(d)
                frac_digits += 1
                i += 1
                d = np.uint8(buf[i] - 48)
            digits += frac_digits
        if digits == 0:
            return MALFORMED, n_slow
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
                    exponent = exponent * 10 + np.int64(d)
                i += 1
                d = np.uint8(buf[i] - 48)
            if i == exp_begin:
                return MALFORMED, n_slow
            if exp_negative:
                exponent = -exponent
        c = buf[i]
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
                value = float(mantissa) / pow10[-scale]
            elif 0 < scale <= 22:
                value = float(mantissa) * pow10[scale]
            elif mantissa != np.uint64(0):
                fast = False
        if not fast:
            if n_slow == capacity:
                return NOT_FAST, n_slow
            slow[n_slow, 0] = k
            slow[n_slow, 1] = token_start
            slow[n_slow, 2] = i
            n_slow += 1
        flat[k] = sign * value  # -1.0 * 0.0 is -0.0, as float("-0") is
        k += 1
    return (OK if k == total and row_start == k else MALFORMED), n_slow


def parse_rows(
    data: bytes, n_rows: int, n_cols: int, start: int = 0, max_slow: int = 0
) -> tuple[int, FloatArray]:
    """Parse ``n_rows`` lines of ``n_cols`` decimal numbers each.

    Parameters
    ----------
    data : bytes
        ASCII text; lines end with ``\\n`` (a ``\\r`` before it is whitespace; any other
        ``\\r`` makes the text count as malformed); blank lines are skipped.
    n_rows, n_cols : int
    start : int
        Offset in ``data`` where the rows begin.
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
    slow = np.empty((max(max_slow, 0), 3), dtype=np.int64)
    status, n_slow = _parse(buf, start, out, _POW10, _POW10_INT, slow)
    if status != OK:
        return int(status), out
    flat = out.reshape(-1)
    for index, first, end in slow[:n_slow].tolist():
        value = float(data[first:end])
        if not math.isfinite(value):
            return MALFORMED, out
        flat[index] = value
    return OK, out
