"""Load and save motions by file extension, and find motion files in folders.

Supported extensions (case-insensitive): ``.bvh`` (read and write, :mod:`.bvh`) and
``.amc`` (read, with its ``.asf`` skeleton, :mod:`.asfamc`). Lengths stay in file units;
``Motion.skeleton.metres_per_unit`` converts them (see :mod:`puppetcap.skeleton.model`).
"""

from __future__ import annotations

import errno
import os
from collections.abc import Iterable
from pathlib import Path

from puppetcap.formats.bvh import load_bvh
from puppetcap.formats.bvh_write import write_bvh
from puppetcap.formats.errors import FormatError
from puppetcap.skeleton.model import Motion

__all__ = [
    "MOTION_EXTENSIONS",
    "FormatError",
    "asf_beside",
    "find_motion_files",
    "load_motion",
    "save_motion",
]

#: Extensions :func:`load_motion` reads and :func:`find_motion_files` collects.
MOTION_EXTENSIONS = (".bvh", ".amc")
#: Extensions :func:`save_motion` writes.
WRITE_EXTENSIONS = (".bvh",)


def _missing(path: Path) -> FileNotFoundError:
    return FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), str(path))


def asf_beside(amc_path: str | Path) -> Path:
    """Return the ASF skeleton of a CMU AMC trial: ``NN.asf`` beside ``NN_MM.amc``.

    Parameters
    ----------
    amc_path : str or Path

    Returns
    -------
    Path
        ``NN.asf`` in the AMC's folder if it exists, otherwise the folder's only ``.asf``.

    Raises
    ------
    FormatError
        If neither exists.
    """
    amc = Path(amc_path)
    subject = amc.stem.split("_")[0]
    candidate = amc.with_name(f"{subject}.asf")
    if candidate.is_file():
        return candidate
    others = sorted(p for p in amc.parent.glob("*") if p.suffix.lower() == ".asf")
    if len(others) == 1:
        return others[0]
    raise FormatError(
        f"expected the skeleton {candidate.name} beside the AMC file (or pass --asf ASF), "
        f"found {'none' if not others else ', '.join(p.name for p in others)}",
        path=amc,
        token=candidate.name,
    )


def load_motion(
    path: str | Path, asf: str | Path | None = None, metres_per_unit: float | None = None
) -> Motion:
    """Read a motion file, choosing the reader by extension.

    Parameters
    ----------
    path : str or Path
        A ``.bvh`` or ``.amc`` file.
    asf : str or Path, optional
        The ASF skeleton for an ``.amc`` file; default: :func:`asf_beside`. Ignored for BVH.
    metres_per_unit : float, optional
        BVH only: the file's length unit (default: guessed from the skeleton's size).

    Returns
    -------
    Motion

    Raises
    ------
    FormatError
        For an unknown extension or a missing ASF.
    BvhParseError, AsfAmcParseError
        For a malformed file.
    FileNotFoundError
        If the file does not exist.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MOTION_EXTENSIONS:
        raise FormatError(
            f"expected a motion file ({', '.join(MOTION_EXTENSIONS)}), "
            f"found extension {path.suffix or '(none)'!r}",
            path=path,
            token=path.suffix,
        )
    if not path.is_file():
        raise _missing(path)
    if suffix == ".bvh":
        return load_bvh(path, metres_per_unit)
    asf_path = asf_beside(path) if asf is None else Path(asf)
    if not asf_path.is_file():
        raise _missing(asf_path)
    from puppetcap.formats.asfamc_motion import load_amc

    motion: Motion = load_amc(path, asf_path)
    return motion


def save_motion(path: str | Path, motion: Motion, precision: int | None = 6) -> None:
    """Write a motion, choosing the writer by extension (atomically).

    Parameters
    ----------
    path : str or Path
        A ``.bvh`` file.
    motion : Motion
    precision : int, optional
        Decimal places of the channel values (see :func:`puppetcap.formats.bvh_write.write_bvh`).

    Raises
    ------
    FormatError
        For an extension there is no writer for.
    """
    path = Path(path)
    if path.suffix.lower() not in WRITE_EXTENSIONS:
        raise FormatError(
            f"expected an output file ending in {', '.join(WRITE_EXTENSIONS)}, "
            f"found {path.suffix or '(no extension)'!r}",
            path=path,
            token=path.suffix,
        )
    write_bvh(path, motion, precision=precision)


def find_motion_files(paths: Iterable[str | Path]) -> list[Path]:
    """Motion files among ``paths``: files as given, folders searched recursively.

    Parameters
    ----------
    paths : iterable of str or Path
        Files (which must have a motion extension) and folders.

    Returns
    -------
    list of Path
        Each file once, in the order given, folder contents sorted by path.

    Raises
    ------
    FormatError
        If a file given explicitly is not a motion file.
    FileNotFoundError
        If a path does not exist.
    """
    found: list[Path] = []
    seen: set[Path] = set()
    for item in paths:
        path = Path(item)
        if path.is_dir():
            candidates = sorted(
                p for p in path.rglob("*") if p.suffix.lower() in MOTION_EXTENSIONS and p.is_file()
            )
        elif path.is_file():
            if path.suffix.lower() not in MOTION_EXTENSIONS:
                raise FormatError(
                    f"expected a motion file ({', '.join(MOTION_EXTENSIONS)}) or a folder, "
                    f"found extension {path.suffix or '(none)'!r}",
                    path=path,
                    token=path.suffix,
                )
            candidates = [path]
        else:
            raise _missing(path)
        for candidate in candidates:
            key = candidate.resolve()
            if key not in seen:
                seen.add(key)
                found.append(candidate)
    return found
