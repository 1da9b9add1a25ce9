"""Checked numbers for command-line options and file fields, and allocation estimates.

Every numeric option of the command line goes through one of the argparse types made here
(:func:`int_option`, :func:`float_option`, :func:`size_option`): a value that is not a
number, not finite or outside the option's bounds is refused by the parser with one line
naming the option, what was expected and what was found (exit code 2). Library code checks
numbers read from files with :func:`check_int` and :func:`check_float`.

Where a number sets the size of an allocation (frames after resampling, pixels of an
enlarged image, a rendered frame), the caller estimates the bytes first and calls
:func:`check_allocation`, which refuses with a line giving the estimate and the limit,
before anything is allocated. The limit (:func:`memory_limit`) is
``$PUPPETCAP_MEMORY_LIMIT`` (bytes, or with a suffix ``K``, ``M``, ``G``), else
:data:`DEFAULT_MEMORY_LIMIT`, and never more than half the process's address-space limit
(``RLIMIT_AS``) or half the machine's memory.

This module sits at the bottom of the layering (it imports only :mod:`puppetcap.errors`).
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable

from puppetcap.errors import PuppetcapError

#: Default bound on one estimated allocation, bytes (2 GiB).
DEFAULT_MEMORY_LIMIT = 2 * 1024**3
#: Environment variable overriding :data:`DEFAULT_MEMORY_LIMIT`.
MEMORY_LIMIT_ENV = "PUPPETCAP_MEMORY_LIMIT"
#: Largest seed any command takes (NumPy's seeds are non-negative; 2**32 - 1 keeps every
#: generator in range).
MAX_SEED = 2**32 - 1

_UNITS = {"": 1, "K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}


class OptionError(PuppetcapError, ValueError):
    """A number outside what an option or field accepts, or an allocation over the limit."""


def _format_number(value: float) -> str:
    if isinstance(value, int) or (float(value).is_integer() and abs(value) < 1e15):
        return str(int(value))
    return f"{value:g}"


def _range_text(low: float | None, high: float | None, low_open: bool) -> str:
    if low is not None and high is not None:
        if low_open:
            return f"a number above {_format_number(low)} and at most {_format_number(high)}"
        return f"from {_format_number(low)} to {_format_number(high)}"
    if low is not None:
        return f"{'above' if low_open else 'at least'} {_format_number(low)}"
    if high is not None:
        return f"at most {_format_number(high)}"
    return "any value"


def _short(text: str) -> str:
    return text if len(text) <= 40 else text[:37] + "..."


def check_int(value: object, name: str, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int within ``[low, high]``.

    Raises
    ------
    OptionError
        Naming ``name``, the bounds and the value found.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise OptionError(f"{name}: expected an integer, found {_short(repr(value))}", token=name)
    if (low is not None and value < low) or (high is not None and value > high):
        raise OptionError(
            f"{name}: expected an integer {_range_text(low, high, False)}, found {value}",
            token=name,
        )
    return value


def check_float(
    value: object,
    name: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
) -> float:
    """Return ``value`` as a finite float within the bounds (``low`` excluded if ``low_open``).

    Raises
    ------
    OptionError
        Naming ``name``, the bounds and the value found.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise OptionError(f"{name}: expected a number, found {_short(repr(value))}", token=name)
    number = float(value)
    bad = not math.isfinite(number)
    if low is not None:
        bad = bad or (number <= low if low_open else number < low)
    if high is not None:
        bad = bad or number > high
    if bad:
        raise OptionError(
            f"{name}: expected {_range_text(low, high, low_open)}, found {_format_number(number)}",
            token=name,
        )
    return number


def int_option(
    low: int | None = None, high: int | None = None, name: str = "value"
) -> Callable[[str], int]:
    """Make an argparse ``type`` for an integer option within ``[low, high]``."""

    def parse(text: str) -> int:
        try:
            value = int(text.strip(), 10)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer {_range_text(low, high, False)}, found {_short(text)!r}"
            ) from None
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(
                f"expected an integer {_range_text(low, high, False)}, found {_short(text)}"
            )
        return value

    parse.__name__ = name
    return parse


def float_option(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    name: str = "value",
) -> Callable[[str], float]:
    """Make an argparse ``type`` for a finite number option within the bounds."""

    def parse(text: str) -> float:
        try:
            value = float(text.strip())
        except ValueError:
            value = math.nan
        try:
            return check_float(value, "x", low, high, low_open=low_open)
        except OptionError:
            raise argparse.ArgumentTypeError(
                f"expected {_range_text(low, high, low_open)}, found {_short(text)!r}"
            ) from None

    parse.__name__ = name
    return parse


#: The argparse type of every ``--seed`` option.
seed_option = int_option(0, MAX_SEED, name="seed")


def parse_size(
    text: str, name: str = "--size", low: int = 16, high: int = 8192, even: bool = False
) -> tuple[int, int]:
    """Parse ``"640x480"`` as ``(640, 480)``, each side within ``[low, high]`` (and even).

    Raises
    ------
    OptionError
        Naming the option and what was expected.
    """
    match = re.fullmatch(r"\s*(\d{1,9})\s*[xX]\s*(\d{1,9})\s*", text)
    if not match:
        raise OptionError(
            f"{name}: expected WIDTHxHEIGHT such as 640x480, found {_short(text)!r}", token=name
        )
    width, height = int(match.group(1)), int(match.group(2))
    if not (low <= width <= high and low <= height <= high) or (even and (width % 2 or height % 2)):
        parity = "even, " if even else ""
        raise OptionError(
            f"{name}: expected each side {parity}from {low} to {high} pixels, found {text.strip()}",
            token=name,
        )
    return width, height


def parse_bytes(text: str) -> int:
    """Parse ``"512M"``, ``"2G"``, ``"1048576"`` as bytes.

    Raises
    ------
    OptionError
    """
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([KMGT]?)(?:i?B)?\s*", text.upper())
    if not match:
        raise OptionError(
            f"{MEMORY_LIMIT_ENV}: expected bytes such as 2G or 512M, found {_short(text)!r}",
            token=MEMORY_LIMIT_ENV,
        )
    return int(float(match.group(1)) * _UNITS[match.group(2)])


def format_bytes(n_bytes: float) -> str:
    """Format ``2147483648`` as ``"2.0 GiB"``."""
    value = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if value < 1024 or unit == "TiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} TiB"  # pragma: no cover


def memory_limit() -> int:
    """Return the bound on one estimated allocation, bytes (see the module docstring)."""
    text = os.environ.get(MEMORY_LIMIT_ENV)
    limit = parse_bytes(text) if text else DEFAULT_MEMORY_LIMIT
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY and soft > 0:
            limit = min(limit, soft // 2)
    except (ImportError, ValueError, OSError):
        pass
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        if physical > 0:
            limit = min(limit, physical // 2)
    except (ValueError, OSError, AttributeError):
        pass
    return int(limit)


def check_allocation(n_bytes: float, what: str, token: str | None = None) -> None:
    """Refuse, before allocating, when ``n_bytes`` is over :func:`memory_limit`.

    Parameters
    ----------
    n_bytes : float
        The estimate.
    what : str
        What would be allocated and why, e.g. ``"--fps 1e9: 3.6e9 resampled frames"``.
    token : str, optional
        The option or field responsible.

    Raises
    ------
    OptionError
        ``"{what} would take about 22.4 GiB; the limit is 2.0 GiB (PUPPETCAP_MEMORY_LIMIT)"``.
    """
    limit = memory_limit()
    if not n_bytes <= limit:
        raise OptionError(
            f"{what} would take about {format_bytes(n_bytes)}; the limit is "
            f"{format_bytes(limit)} (${MEMORY_LIMIT_ENV})",
            token=token,
        )
