"""BVH (Biovision Hierarchy) motion files: read, write, and convert to :class:`Motion`.

Conventions this module relies on (see :mod:`puppetcap`):

- Channel values are kept exactly as the file holds them: degrees for rotation channels,
  file units for position channels, one row per frame, columns in file channel order.
- A joint's rotation channels, in the order they are listed, name its Euler order:
  ``Zrotation Xrotation Yrotation`` means ``parent_from_joint = Rz @ Rx @ Ry``
  (intrinsic, leftmost first), the package-wide Euler order convention. A joint with
  fewer than three rotation channels rotates about the listed axes only.
- Position channels **replace** the matching component of the joint's ``OFFSET`` (the
  components a joint has no channel for keep the ``OFFSET`` value). This is what the
  Bandai Namco files show: every joint has six channels and its position channel values
  equal its ``OFFSET`` (to the file's precision) except on the animated root joints; were
  they added, every bone would be twice as long. The CMU files have position channels on
  the root only, whose values are the root's world position.
- BVH has no units. :func:`guess_metres_per_unit` guesses them from the skeleton's size
  (the longest bone path of a person is about 2.1 m); callers who know better pass
  ``metres_per_unit``.

Parsing reads the hierarchy token by token (it is small) and the MOTION block in bulk:
:func:`numpy.loadtxt`, or for large files, once it pays for its start-up, a compiled reader
(:mod:`puppetcap.formats.bvh_numbers`; see :func:`use_compiled_reader`). Only when that
fails or the frame count is wrong is the block read again line by line, to report the
first bad line as ``FILE:LINE: expected X, found Y``.
"""

from __future__ import annotations

import math
import mmap
import os
import re
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from puppetcap.formats.errors import BvhParseError
from puppetcap.skeleton.model import FloatArray, IntArray, Motion, Skeleton
from puppetcap.skeleton.rotations import quaternions_from_euler_fast

__all__ = [
    "CHANNEL_NAMES",
    "COMPILED_AFTER_BYTES",
    "COMPILED_PARSE_BYTES",
    "POSITION_CHANNELS",
    "ROTATION_CHANNELS",
    "TYPICAL_SPAN_M",
    "UNIT_CANDIDATES",
    "BvhFile",
    "BvhJoint",
    "BvhParseError",
    "guess_metres_per_unit",
    "load_bvh",
    "parse_bvh",
    "read_bvh",
    "skeleton_span",
    "use_compiled_reader",
]

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")

CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS

_CHANNEL_LOOKUP = {name.lower(): name for name in CHANNEL_NAMES}

#: Length units :func:`guess_metres_per_unit` chooses from: name -> metres per file unit.
UNIT_CANDIDATES: Mapping[str, float] = {
    "metres": 1.0,
    "CMU units": 0.0254 / 0.45,
    "inches": 0.0254,
    "centimetres": 0.01,
    "millimetres": 0.001,
}

TYPICAL_SPAN_M = 2.1

#: Files of at least this many bytes may go to the compiled reader
#: (:mod:`puppetcap.formats.bvh_numbers`, 5 to 8x :func:`numpy.loadtxt` on the shared
#: files); smaller ones always use :func:`numpy.loadtxt`. Both give exactly the values
#: ``float(token)`` gives.
COMPILED_PARSE_BYTES = 256 * 1024

COMPILED_AFTER_BYTES = 256 * 1024 * 1024

_MAX_SLOW_NUMBERS = 4096


class _CompiledReader:
    """Whether this process uses the compiled reader yet, and how much it has read."""

    active = False
    bytes_read = 0

    @classmethod
    def wanted(cls, n_bytes: int) -> bool:
        """Count a file of ``n_bytes``; True if it should go to the compiled reader."""
        if n_bytes < COMPILED_PARSE_BYTES:
            return False
        cls.bytes_read += n_bytes
        if not cls.active and cls.bytes_read >= COMPILED_AFTER_BYTES:
            use_compiled_reader()
        return cls.active


def use_compiled_reader() -> None:
    """Start the compiled MOTION reader now (1 to 5 s once; compiles on first ever use).

    Worth it before reading many or large files (a motion database, a benchmark);
    otherwise it starts by itself after :data:`COMPILED_AFTER_BYTES`.
    """
    from puppetcap.formats.bvh_numbers import parse_rows

    parse_rows(b"0\n", 1, 1)
    _CompiledReader.active = True


_MOTION_LINE = re.compile(rb"^[ \t]*MOTION[ \t\r]*$", re.MULTILINE)

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")

_FRAMES = re.compile(r"frames\s*:?\s*(?P<value>.*)", re.IGNORECASE)

_FRAME_TIME = re.compile(r"frame\s*time\s*:?\s*(?P<value>.*)", re.IGNORECASE)


@dataclass(frozen=True, eq=False)
class BvhJoint:
    """One ``ROOT`` or ``JOINT`` of a BVH hierarchy.

    Attributes
    ----------
    name : str
    parent : int
        Index of the parent joint in :attr:`BvhFile.joints`, ``-1`` for the root.
    offset : ndarray, shape (3,), file units
        ``OFFSET``: the joint's rest position in its parent's frame.
    channels : tuple of str
        The joint's ``CHANNELS`` in file order, canonical spelling (``"Zrotation"``, ...).
    end_site : ndarray, shape (3,), file units, or None
        ``OFFSET`` of the joint's ``End Site``, in the joint's frame.
    """

    name: str
    parent: int
    offset: FloatArray
    channels: tuple[str, ...]
    end_site: FloatArray | None = None

    @property
    def rotation_order(self) -> str:
        """The rotation axes in channel order, e.g. ``"ZXY"``; ``""`` if none."""
        return "".join(c[0] for c in self.channels if c in ROTATION_CHANNELS)

    @property
    def position_axes(self) -> str:
        """The position axes in channel order, e.g. ``"XYZ"``; ``""`` if none."""
        return "".join(c[0] for c in self.channels if c in POSITION_CHANNELS)


@dataclass(frozen=True, eq=False)
class BvhFile:
    """The full content of a BVH file, kept as written.

    Attributes
    ----------
    joints : tuple of BvhJoint
        In file order (depth first), so a joint's parent always comes before it.
    frame_time : float, seconds
    values : ndarray, shape (n_frames, n_channels), degrees and file units
        The channel values, one row per frame, columns in the file's channel order.
    path : Path or None
        The file this was read from.
    """

    joints: tuple[BvhJoint, ...]
    frame_time: float
    values: FloatArray
    path: Path | None = None
    _columns: tuple[int, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Check the fields' shapes and values (an error naming the field otherwise)."""
        starts = np.cumsum([0] + [len(j.channels) for j in self.joints])
        object.__setattr__(self, "_columns", tuple(int(s) for s in starts))
        if self.values.ndim != 2 or self.values.shape[1] != self.n_channels:
            raise ValueError(
                f"values must have shape (n_frames, {self.n_channels}), got {self.values.shape}"
            )
        if not self.frame_time > 0:
            raise ValueError(f"frame_time must be positive, got {self.frame_time}")

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.values.shape[0])

    @property
    def n_channels(self) -> int:
        """Total number of channels (columns of :attr:`values`)."""
        return sum(len(j.channels) for j in self.joints)

    @property
    def fps(self) -> float:
        """Frames per second."""
        return 1.0 / self.frame_time

    @property
    def names(self) -> tuple[str, ...]:
        """Joint names in file order."""
        return tuple(j.name for j in self.joints)

    def columns(self, joint: int) -> slice:
        """Return the columns of :attr:`values` that hold joint ``joint``'s channels."""
        return slice(self._columns[joint], self._columns[joint + 1])

    def channel_values(self, joint: int, channel: str) -> FloatArray:
        """Values of one channel of one joint.

        Parameters
        ----------
        joint : int
        channel : str
            E.g. ``"Zrotation"``.

        Returns
        -------
        ndarray, shape (n_frames,), degrees or file units

        Raises
        ------
        KeyError
            If the joint has no such channel.
        """
        channels = self.joints[joint].channels
        if channel not in channels:
            raise KeyError(f"joint {self.joints[joint].name!r} has no {channel} channel")
        column: FloatArray = self.values[:, self._columns[joint] + channels.index(channel)]
        return column

    def free_joints(self) -> list[int]:
        """Joints (other than the root) whose position channels really move them.

        A position channel counts as moving when its values span more than 1 % of the
        median bone length; the Bandai files' position channels on the limbs repeat the
        ``OFFSET`` to within 1e-4 units and do not count.
        """
        bones = np.array([np.linalg.norm(j.offset) for j in self.joints[1:]])
        bones = bones[bones > 0]
        scale = 0.01 * float(np.median(bones)) if len(bones) else 0.0
        free = []
        for j, joint in enumerate(self.joints[1:], start=1):
            block = self.values[:, self.columns(j)]
            cols = [k for k, c in enumerate(joint.channels) if c in POSITION_CHANNELS]
            if cols and self.n_frames and float(np.ptp(block[:, cols], axis=0).max()) > scale:
                free.append(j)
        return free

    def skeleton(self, metres_per_unit: float | None = None) -> Skeleton:
        """Return the hierarchy as a :class:`Skeleton` (identity rest rotations).

        Parameters
        ----------
        metres_per_unit : float, optional
            Default: :func:`guess_metres_per_unit`.
        """
        n = len(self.joints)
        rest = np.zeros((n, 4))
        rest[:, 0] = 1.0
        parents: IntArray = np.array([j.parent for j in self.joints], dtype=np.int64)
        offsets: FloatArray = np.array([j.offset for j in self.joints], dtype=np.float64)
        skeleton = Skeleton(
            names=self.names,
            parents=parents.reshape(n),
            offsets=offsets.reshape(n, 3),
            rest_rotations=rest,
            end_sites={
                i: j.end_site.copy() for i, j in enumerate(self.joints) if j.end_site is not None
            },
        )
        if metres_per_unit is None:
            metres_per_unit = guess_metres_per_unit(skeleton, self.free_joints())
        elif not metres_per_unit > 0:
            raise ValueError(f"metres_per_unit must be positive, got {metres_per_unit}")
        return Skeleton(
            skeleton.names,
            skeleton.parents,
            skeleton.offsets,
            skeleton.rest_rotations,
            skeleton.end_sites,
            float(metres_per_unit),
        )

    def to_motion(self, metres_per_unit: float | None = None, name: str | None = None) -> Motion:
        """Convert to a :class:`Motion`.

        Rotation channels become quaternions in the joint's own Euler order; position
        channels replace the matching ``OFFSET`` components (module docstring).

        Parameters
        ----------
        metres_per_unit : float, optional
            Length unit of the file; default: :func:`guess_metres_per_unit`.
        name : str, optional
            Label for the motion; default: the file stem, or ``""``.

        Returns
        -------
        Motion
        """
        skeleton = self.skeleton(metres_per_unit)
        n_f, n_j = self.n_frames, skeleton.n_joints
        translations = np.broadcast_to(skeleton.offsets, (n_f, n_j, 3)).copy()
        position_joints, position_axes, position_columns = [], [], []
        # Joints grouped by Euler order (completed to three axes; missing ones are 0),
        # so that each order takes one vectorised conversion.
        by_order: dict[str, tuple[list[int], list[list[int]]]] = {}
        for j, joint in enumerate(self.joints):
            first = self._columns[j]
            angle_columns = {
                c[0]: first + k for k, c in enumerate(joint.channels) if c[1:] == "rotation"
            }
            for k, channel in enumerate(joint.channels):
                if channel in POSITION_CHANNELS:
                    position_joints.append(j)
                    position_axes.append("XYZ".index(channel[0]))
                    position_columns.append(first + k)
            order = joint.rotation_order
            if order:
                full_order = order + "".join(a for a in "XYZ" if a not in order)
                joints, columns = by_order.setdefault(full_order, ([], []))
                joints.append(j)
                # Column n_channels of the padded table below is all zeros.
                columns.append([angle_columns.get(a, self.n_channels) for a in full_order])
        translations[:, position_joints, position_axes] = self.values[:, position_columns]
        rotations = np.zeros((n_f, n_j, 4))
        rotations[..., 0] = 1.0
        if by_order:
            padded = np.concatenate([self.values, np.zeros((n_f, 1))], axis=1)
            for full_order, (joints, columns) in by_order.items():
                angles_rad = np.deg2rad(padded[:, np.array(columns)])
                rotations[:, joints] = quaternions_from_euler_fast(angles_rad, full_order)
        if name is None:
            name = self.path.stem if self.path is not None else ""
        return Motion(skeleton, rotations, translations, self.frame_time, name)


def guess_metres_per_unit(skeleton: Skeleton, free_joints: Sequence[int] = ()) -> float:
    """Guess a skeleton's length unit from its size, assuming it is a person.

    The size is :func:`skeleton_span`: the longest path along the bones between two
    joints or end sites (fingertip to fingertip or head to toe). The unit of
    :data:`UNIT_CANDIDATES` that brings it closest (in ratio) to :data:`TYPICAL_SPAN_M`
    wins. On the shared data: CMU BVH (spans of 36 to 43 units) -> 0.0254 / 0.45,
    Bandai Namco (197 to 207) -> 0.01 (centimetres). Neighbouring candidates differ by
    a factor of 2.2 or more, so only a skeleton of about human size gets the right
    unit; anything else (a puppet, a dog) should pass the unit explicitly. A skeleton of
    size 0 gives 1.

    Parameters
    ----------
    skeleton : Skeleton
    free_joints : sequence of int
        Joints whose offset is not a bone but a free, animated translation (e.g. the
        hips under a floor-level root); their offsets are left out of the size.

    Returns
    -------
    float
        Metres per file unit.
    """
    size = skeleton_span(skeleton, free_joints)
    if not size > 0 or not np.isfinite(size):
        return 1.0
    best = min(
        UNIT_CANDIDATES.values(),
        key=lambda unit: abs(np.log(size * unit / TYPICAL_SPAN_M)),
    )
    return float(best)


def skeleton_span(skeleton: Skeleton, free_joints: Sequence[int] = ()) -> float:
    """Return the longest path between two joints or end sites along the bones, file units.

    Parameters
    ----------
    skeleton : Skeleton
    free_joints : sequence of int
        Joints whose offsets count as length 0 (see :func:`guess_metres_per_unit`).

    Returns
    -------
    float
        Sum of bone lengths (offset norms) on the longest path through the tree.
    """
    n = skeleton.n_joints
    bone = np.linalg.norm(skeleton.offsets, axis=1)
    bone[list(free_joints)] = 0.0
    best_two = np.zeros((n, 2))
    for j, offset in skeleton.end_sites.items():
        _push(best_two, j, float(np.linalg.norm(offset)))
    for j in range(n - 1, 0, -1):
        _push(best_two, int(skeleton.parents[j]), best_two[j, 0] + bone[j])
    return float(np.max(best_two.sum(axis=1))) if n else 0.0


def _push(best_two: FloatArray, j: int, length: float) -> None:
    if length > best_two[j, 0]:
        best_two[j, 1] = best_two[j, 0]
        best_two[j, 0] = length
    elif length > best_two[j, 1]:
        best_two[j, 1] = length


class _Tokens:
    """Whitespace-separated tokens of the hierarchy, with 1-based line numbers."""

    def __init__(self, lines: Sequence[str], path: str) -> None:
        self._lines = lines
        self._path = path
        self._iter = self._generate()
        self._peeked: tuple[str, int] | None = None
        self.line = 1

    def _generate(self) -> Iterator[tuple[str, int]]:
        for number, text in enumerate(self._lines, start=1):
            for token in text.split():
                yield token, number

    def next(self, expected: str) -> str:
        """Return the next token; a :class:`BvhParseError` naming ``expected`` at end of file."""
        if self._peeked is not None:
            token, self.line = self._peeked
            self._peeked = None
            return token
        item = next(self._iter, None)
        if item is None:
            self.line = _last_content_line(self._lines)
            raise self.error(expected, None)
        token, self.line = item
        return token

    def peek(self) -> str | None:
        """Return the next token without consuming it (``None`` at end of file)."""
        if self._peeked is None:
            self._peeked = next(self._iter, None)
        return None if self._peeked is None else self._peeked[0]

    def expect(self, keyword: str) -> None:
        """Consume the next token, which must be ``keyword`` (case-insensitive)."""
        token = self.next(repr(keyword))
        if token.lower() != keyword.lower():
            raise self.error(repr(keyword), token)

    def number(self, what: str) -> float:
        """Consume a finite decimal number."""
        token = self.next(what)
        value = _finite_number(token)
        if value is None:
            raise self.error(what, token)
        return value

    def error(self, expected: str, found: str | None) -> BvhParseError:
        return _error(self._path, self.line, expected, found)


def _finite_number(token: str) -> float | None:
    """``float(token)`` if it is a plain decimal number with a finite value, else None."""
    if not _NUMBER.fullmatch(token):
        return None
    value = float(token)
    return value if math.isfinite(value) else None


def _error(
    path: str, line: int, expected: str, found: str | None, shown: str | None = None
) -> BvhParseError:
    """``FILE:LINE: expected X, found Y``; ``shown`` replaces the quoted ``found``."""
    if shown is None:
        shown = "end of file" if found is None else repr(_shorten(found))
    return BvhParseError(f"expected {expected}, found {shown}", path=path, line=line, token=found)


def _shorten(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _decode(raw: bytes) -> str:
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return _normalize_newlines(text)


def _normalize_newlines(text: str) -> str:
    if text.startswith("\ufeff"):
        text = text[1:]
    return text.replace("\r\n", "\n").replace("\r", "\n")


def read_bvh(path: str | Path, reader: str = "auto") -> BvhFile:
    """Read a BVH file.

    Accepts any channel order and subset per joint, ``End Site`` blocks, CRLF, LF, CR or
    mixed line endings, tabs or spaces, trailing whitespace, ``Frame Time:`` with or
    without a space or colon, and a missing final newline.

    Parameters
    ----------
    path : str or Path
    reader : {"auto", "compiled", "numpy"}
        How to read the MOTION block: ``"numpy"`` (:func:`numpy.loadtxt`),
        ``"compiled"`` (:mod:`puppetcap.formats.bvh_numbers`, started if need be), or
        ``"auto"``: compiled for files of :data:`COMPILED_PARSE_BYTES` or more once it
        has started (see :data:`COMPILED_AFTER_BYTES`). All give identical results.

    Returns
    -------
    BvhFile

    Raises
    ------
    BvhParseError
        If the file is truncated or malformed (message ``FILE:LINE: expected X, found Y``).
    FileNotFoundError
        If there is no such file.
    """
    path = Path(path)
    with path.open("rb") as file:
        size = os.fstat(file.fileno()).st_size
        compiled = _want_compiled(reader, size)
        if compiled and size > 0:
            # The compiled reader reads the file's pages in place: copying the file into
            # fresh memory first took about half as long as the whole parse.
            quick = _parse_mapped(file, str(path))
            if quick is not None:
                return BvhFile(quick[0], quick[1], quick[2], path)
        data = file.read()
    return _parse_bvh(data, path, compiled)


def _parse_mapped(
    file: BinaryIO, where: str
) -> tuple[tuple[BvhJoint, ...], float, FloatArray] | None:
    """:func:`_parse_large` on the memory-mapped file; None if it declines or cannot map."""
    try:
        mapped = mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ)
    except (OSError, ValueError):  # not a regular file (a pipe, a device)
        return None
    try:
        return _parse_large(mapped, where)
    except BvhParseError:
        return None  # the general path reports it, with the same location
    finally:
        mapped.close()


def parse_bvh(data: bytes | str, path: str | Path = "<bvh>", reader: str = "auto") -> BvhFile:
    """Parse BVH text (the content of a file); see :func:`read_bvh`.

    Parameters
    ----------
    data : bytes or str
        The file content.
    path : str or Path
        Name used in error messages and kept in :attr:`BvhFile.path`.
    reader : {"auto", "compiled", "numpy"}
        See :func:`read_bvh`.

    Returns
    -------
    BvhFile
    """
    return _parse_bvh(data, path, _want_compiled(reader, len(data)))


def _want_compiled(reader: str, n_bytes: int) -> bool:
    """Whether to read the MOTION block with the compiled reader (see :func:`read_bvh`)."""
    if reader == "auto":
        return _CompiledReader.wanted(n_bytes)
    if reader == "compiled":
        if not _CompiledReader.active:
            use_compiled_reader()
        return True
    if reader == "numpy":
        return False
    raise ValueError(f"reader must be auto, compiled or numpy, got {reader!r}")


def _parse_bvh(data: bytes | str, path: str | Path, compiled: bool) -> BvhFile:
    where = str(path)
    if compiled and isinstance(data, bytes):
        try:
            quick = _parse_large(data, where)
        except BvhParseError:
            quick = None  # the general path below reports it, with the same location
        if quick is not None:
            return BvhFile(quick[0], quick[1], quick[2], Path(path))
    text = _decode(data) if isinstance(data, bytes) else _normalize_newlines(data)
    lines = text.split("\n")
    tokens = _Tokens(lines, where)
    joints = _parse_hierarchy(tokens)
    n_channels = sum(len(j.channels) for j in joints)
    if n_channels == 0:
        raise _error(where, tokens.line, "at least one joint with channels", "none")
    tokens.expect("MOTION")
    motion_line = tokens.line
    n_frames, frame_time, data_start = _parse_motion_header(lines, motion_line, where)
    values = _parse_frames(lines, data_start, n_frames, n_channels, where, compiled)
    return BvhFile(joints, frame_time, values, Path(path))


def _parse_large(
    raw: bytes | mmap.mmap, where: str
) -> tuple[tuple[BvhJoint, ...], float, FloatArray] | None:
    """Joints, frame time and values of a large, well-formed file, or None.

    Decodes only the hierarchy and hands the MOTION block's bytes to the compiled
    reader. Anything unusual (no plain ``MOTION`` line, a bad frame line, old Mac line
    endings, more than ``_MAX_SLOW_NUMBERS`` numbers outside the reader's exact fast path)
    returns None and the caller takes the general path, which also gives the located
    error message (a BvhParseError raised here is discarded by the caller for the same
    reason).
    """
    match = _MOTION_LINE.search(raw)
    if match is None:
        return None
    # The match ends the MOTION line, keeping any "\r" a CRLF line ending leaves.
    lines = _decode(raw[: match.end()]).rstrip(" \t\n").split("\n")
    tokens = _Tokens(lines, where)
    joints = _parse_hierarchy(tokens)
    n_channels = sum(len(j.channels) for j in joints)
    tokens.expect("MOTION")
    if n_channels == 0 or tokens.line != len(lines) or tokens.peek() is not None:
        return None
    # Append the lines after MOTION up to the frame time line ("Frames:" and "Frame
    # Time:", with any blank lines between), remembering where each one ends.
    newline = match.end()
    if newline >= len(raw) or raw[newline] != ord("\n"):
        return None
    content_lines = 0
    while content_lines < 2:
        following = raw.find(b"\n", newline + 1)
        if following < 0 or len(lines) > tokens.line + 64:
            return None
        piece = raw[newline + 1 : following].removesuffix(b"\r")
        if b"\r" in piece:
            return None
        lines.append(_decode(piece))
        content_lines += bool(piece.strip())
        newline = following
    n_frames, frame_time, data_start = _parse_motion_header(lines, tokens.line, where)
    if n_frames == 0 or data_start != len(lines):
        return None
    from puppetcap.formats.bvh_numbers import OK, parse_rows

    status, values = parse_rows(
        raw,
        n_frames,
        n_channels,
        start=newline + 1,
        max_slow=_MAX_SLOW_NUMBERS,
    )
    return (joints, frame_time, values) if status == OK else None


def _parse_hierarchy(tokens: _Tokens) -> tuple[BvhJoint, ...]:
    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    joints: list[BvhJoint] = []
    seen: set[str] = set()
    # Parsed iteratively (a stack of open joints) so that no nesting depth can exhaust
    # the interpreter's recursion limit. ``pending`` holds the parent of a joint whose
    # ROOT/JOINT keyword has been read.
    end_sites: dict[int, FloatArray] = {}
    stack: list[int] = []
    pending: list[int] = [-1]
    while pending or stack:
        if pending:
            parent = pending.pop()
            name = tokens.next("a joint name")
            if name in ("{", "}"):
                raise tokens.error("a joint name", name)
            if name in seen:
                raise tokens.error("a joint name not used before", name)
            seen.add(name)
            tokens.expect("{")
            tokens.expect("OFFSET")
            offset = np.array([tokens.number("an OFFSET value") for _ in range(3)])
            channels = _parse_channels(tokens)
            joints.append(BvhJoint(name, parent, offset, channels))
            stack.append(len(joints) - 1)
            continue
        current = stack[-1]
        token = tokens.next("JOINT, End Site or '}'")
        keyword = token.upper()
        if keyword == "JOINT":
            pending.append(current)
        elif keyword == "END":
            site = tokens.next("'Site'")
            if site.lower() != "site":
                raise tokens.error("'Site'", site)
            if current in end_sites:
                raise tokens.error("at most one End Site per joint", "End Site")
            tokens.expect("{")
            tokens.expect("OFFSET")
            end_sites[current] = np.array([tokens.number("an OFFSET value") for _ in range(3)])
            tokens.expect("}")
        elif token == "}":
            stack.pop()
        else:
            raise tokens.error("JOINT, End Site or '}'", token)
    return tuple(
        BvhJoint(j.name, j.parent, j.offset, j.channels, end_sites.get(i))
        for i, j in enumerate(joints)
    )


def _parse_channels(tokens: _Tokens) -> tuple[str, ...]:
    tokens.expect("CHANNELS")
    count_token = tokens.next("a channel count")
    if not count_token.isdigit() or not count_token.isascii() or int(count_token) > 6:
        raise tokens.error("a channel count from 0 to 6", count_token)
    channels: list[str] = []
    for _ in range(int(count_token)):
        token = tokens.next("a channel name")
        channel = _CHANNEL_LOOKUP.get(token.lower())
        if channel is None:
            raise tokens.error("a channel name (Xposition ... Zrotation)", token)
        if channel in channels:
            raise tokens.error("each channel at most once per joint", token)
        channels.append(channel)
    return tuple(channels)


def _last_content_line(lines: Sequence[str]) -> int:
    """1-based number of the last non-blank line (1 for an empty file)."""
    last = len(lines) - 1
    while last > 0 and not lines[last].strip():
        last -= 1
    return last + 1


def _next_content_line(lines: Sequence[str], start: int) -> int:
    """Index of the first non-blank line at or after ``start`` (``len(lines)`` if none)."""
    i = start
    while i < len(lines) and not lines[i].strip():
        i += 1
    return i


def _parse_motion_header(
    lines: Sequence[str], motion_line: int, where: str
) -> tuple[int, float, int]:
    """Frame count, frame time, and the 0-based index of the first frame line."""
    parts = lines[motion_line - 1].split()
    after = parts[[p.upper() for p in parts].index("MOTION") + 1 :]
    if after:
        raise _error(where, motion_line, "a line break after MOTION", after[0])
    i = _next_content_line(lines, motion_line)
    if i == len(lines):
        raise _error(where, _last_content_line(lines), "'Frames:'", None)
    match = _FRAMES.fullmatch(lines[i].strip())
    value = "" if match is None else match["value"]
    if match is None or not value.isdigit() or not value.isascii():
        expected = "'Frames:' and a frame count" if match is None else "a frame count"
        raise _error(where, i + 1, expected, lines[i].strip() if match is None else value)
    n_frames = int(value)
    i = _next_content_line(lines, i + 1)
    if i == len(lines):
        raise _error(where, _last_content_line(lines), "'Frame Time:'", None)
    match = _FRAME_TIME.fullmatch(lines[i].strip())
    value = "" if match is None else match["value"]
    frame_time = None if match is None else _finite_number(value)
    if frame_time is None or not frame_time > 0:
        expected = "'Frame Time:' and a value" if match is None else "a positive frame time"
        raise _error(where, i + 1, expected, lines[i].strip() if match is None else value)
    return n_frames, frame_time, i + 1


def _parse_frames(
    lines: Sequence[str],
    start: int,
    n_frames: int,
    n_channels: int,
    where: str,
    compiled: bool = False,
) -> FloatArray:
    """Return the channel values; bulk parse first, line-by-line only to locate an error."""
    body = lines[start:]
    if n_frames > 0:
        try_loadtxt = True
        if compiled:
            from puppetcap.formats.bvh_numbers import NOT_FAST, OK, parse_rows

            status, table = parse_rows(
                "\n".join(body).encode("utf-8"), n_frames, n_channels, max_slow=_MAX_SLOW_NUMBERS
            )
            if status == OK:
                return table
            try_loadtxt = status == NOT_FAST
        if try_loadtxt:
            values = _loadtxt(body)
            if values is not None and values.shape == (n_frames, n_channels):
                return values
    return _parse_frames_slowly(lines, start, n_frames, n_channels, where)


def _loadtxt(body: Sequence[str]) -> FloatArray | None:
    """All numbers of ``body`` as rows, or None if they are not a finite table."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            values: FloatArray = np.loadtxt(body, dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        return None
    return values if np.isfinite(values).all() else None


def _parse_frames_slowly(
    lines: Sequence[str], start: int, n_frames: int, n_channels: int, where: str
) -> FloatArray:
    rows: list[list[float]] = []
    for index in range(start, len(lines)):
        tokens = lines[index].split()
        if not tokens:
            continue
        if len(rows) == n_frames:
            raise _error(
                where,
                index + 1,
                f"end of file after {n_frames} frame lines (Frames: {n_frames})",
                tokens[0],
                "another frame line",
            )
        row = [_finite_number(token) for token in tokens]
        for token, value in zip(tokens, row, strict=True):
            if value is None:
                raise _error(where, index + 1, "a finite number", token)
        if len(tokens) != n_channels:
            raise _error(
                where,
                index + 1,
                f"{n_channels} values (one per channel) on frame line {len(rows) + 1}",
                tokens[-1],
                f"{len(tokens)}",
            )
        rows.append([float(t) for t in tokens])
    if len(rows) < n_frames:
        raise _error(
            where,
            _last_content_line(lines),
            f"{n_frames} frame lines (Frames: {n_frames})",
            None,
            f"{len(rows)}",
        )
    return np.array(rows, dtype=np.float64).reshape(n_frames, n_channels)


def load_bvh(path: str | Path, metres_per_unit: float | None = None) -> Motion:
    """Read a BVH file as a :class:`Motion` (``read_bvh(path).to_motion(...)``).

    Parameters
    ----------
    path : str or Path
    metres_per_unit : float, optional
        Default: :func:`guess_metres_per_unit`.

    Returns
    -------
    Motion
    """
    return read_bvh(path).to_motion(metres_per_unit)
