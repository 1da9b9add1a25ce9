"""Acclaim ASF (skeleton) and AMC (motion) files, as in the CMU motion capture database.

Reading
-------
:func:`read_asf` parses a skeleton file into an :class:`Asf`, :func:`read_amc` parses a
motion file against it into an :class:`Amc`, and :func:`load_amc` converts both into the
common :class:`~puppetcap.skeleton.model.Motion`. :func:`asf_to_skeleton` gives the rest
pose as a :class:`~puppetcap.skeleton.model.Skeleton`.

Syntax accepted (Acclaim ASF definition v1.10 and the VICON/CMU usage): ``#`` starts a
comment; commas and parentheses are whitespace; keywords are case-insensitive.

- ``:units`` -- ``mass`` and ``length`` multipliers and ``angle deg|rad`` (the unit of
  every angle in the ASF, and of the AMC values unless the AMC says ``:DEGREES`` or
  ``:RADIANS``). Missing entries default to 1, 1 and ``deg``.
- ``:documentation`` (and ``:skin``) -- skipped up to the next line starting with one
  of the keywords listed here.
- ``:root`` -- ``order`` (the AMC value order of the root, a subset of
  ``TX TY TZ RX RY RZ``; the rotations are applied about fixed axes in that order),
  ``axis`` (the Euler order of ``orientation``), ``position`` and ``orientation``.
- ``:bonedata`` -- ``begin ... end`` blocks with ``id``, ``name``, ``direction``,
  ``length``, ``axis <x> <y> <z> <order>``, ``dof`` (``rx ry rz tx ty tz`` in any
  order and subset; this is the AMC value order and the order the rotations are
  applied in), ``limits`` (one ``(min max)`` pair per dof), ``bodymass``, ``cofmass``.
  The bone-stretch dof ``l`` is rejected (not supported).
- ``:hierarchy`` -- ``begin``, lines ``parent child child ...``, ``end``; every bone
  must hang, through its parents, on ``root``.
- AMC: optional ``:FULLY-SPECIFIED`` and ``:DEGREES``/``:RADIANS`` header keywords, then
  frames: a line holding the frame number (consecutive) followed by lines
  ``bone v1 v2 ...`` in any order, each with one value per ``dof`` of that bone in the
  ``dof`` order. A bone missing from a frame takes zeros.

Every malformed input raises :class:`AsfAmcParseError` (a ``ValueError``) naming the
file, the 1-based line, the offending token and what was expected.

Units
-----
Lengths stay in file units in every array here. The metre conversion follows the CMU
FAQ: ASF lengths are inches scaled by the ``length`` multiplier, so
``metres_per_unit = 0.0254 / length`` (CMU's ``length 0.45`` gives
``(1 / 0.45) * 0.0254 = 0.05644`` m per unit). Angles are converted to radians on
reading, as everywhere in puppetcap (conventions of :mod:`puppetcap`).

From ASF/AMC to the common model (the maths)
--------------------------------------------
Column vectors; ``R_X(a)`` etc. are the elementary rotations. For a bone ``j`` with
parent ``p`` (``p`` may be the root):

- ``C_j`` is the bone's ``axis`` rotation, given in *world* axes: for ``axis ax ay az
  XYZ`` the rotations are applied about fixed axes in the listed order, so
  ``C_j = R_Z(az) @ R_Y(ay) @ R_X(ax)`` (in puppetcap's Euler naming that is order
  ``"ZYX"`` with the angles reversed). The root's ``C_0`` comes from ``orientation``
  and ``axis`` the same way.
- ``M_j(f)`` is the frame's motion of the bone about its own axis frame: the rotation
  dofs in their listed order about fixed axes, e.g. ``dof rx rz`` gives
  ``M_j = R_Z(rz) @ R_X(rx)``; translation dofs form ``t_j(f)``. The root's motion
  ``M_0`` and ``T_0`` come from its ``order`` channels likewise (about world axes).
- ``v_j = direction_j * length_j`` is the bone vector in world axes at rest.

The world orientation of bone ``j``'s axis frame is
``G_j = G_p @ (C_p^-1 @ C_j) @ M_j`` (so at rest ``G_j = C_j``: the axis frame is where
the ASF says it is), and bone ``j`` runs from its start ``s_j`` (the parent's end) to
``e_j = s_j + G_j @ C_j^-1 @ v_j`` (the bone vector, expressed in its own axis frame,
carried by the bone's motion). The root starts at ``s_0 = position + T_0`` with
``G_0 = C_0 @ M_0`` and has no length, so its children start where it is.

The model's joint ``j`` is bone ``j``'s start with the bone's axis frame, which gives,
in :mod:`puppetcap.skeleton.model` terms:

- ``rest_rotations[j] = C_p^-1 @ C_j`` (and ``C_0`` for the root),
- ``local_rotations[f, j] = M_j(f)``,
- ``offsets[j] = C_p^-1 @ v_p`` (zero for children of the root; ``position`` for the
  root), ``local_translations[f, j] = offsets[j] + C_p^-1 @ C_j @ t_j(f)``
  (``position + T_0(f)`` for the root),
- ``end_sites[j] = C_j^-1 @ v_j`` for bones without children (their far end).

Forward kinematics then reproduces ``G_j`` and ``s_j`` exactly; the test
``tests/test_asfamc_vs_bvh.py`` proves it against CMU's own BVH conversion of trial 01_01.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from puppetcap.formats.errors import AsfAmcParseError
from puppetcap.skeleton.model import FloatArray, IntArray

#: Metres per inch; ASF lengths are inches times the ``:units length`` multiplier (CMU FAQ).
METRES_PER_INCH = 0.0254

#: Frame rate of the CMU database (AMC files do not store one).
CMU_FPS = 120.0

ROOT = "root"

_ROTATION_DOFS = ("rx", "ry", "rz")

_TRANSLATION_DOFS = ("tx", "ty", "tz")

_BONE_DOFS = _ROTATION_DOFS + _TRANSLATION_DOFS

_AXIS_OF = {"x": 0, "y": 1, "z": 2}

_MAX_DIGITS = 12

_SEPARATORS = str.maketrans({",": " ", "(": " ", ")": " "})


@dataclass(frozen=True)
class AsfUnits:
    """The ``:units`` section.

    Attributes
    ----------
    mass : float
        Mass multiplier.
    length : float
        Length multiplier; ``metres_per_unit = 0.0254 / length`` (CMU convention).
    angle : {"deg", "rad"}
        Unit of the angles written in the ASF (and in the AMC, unless it says otherwise).
    """

    mass: float = 1.0
    length: float = 1.0
    angle: str = "deg"

    @property
    def metres_per_unit(self) -> float:
        """Metres per file length unit, ``0.0254 / length``."""
        return METRES_PER_INCH / self.length


@dataclass(frozen=True, eq=False)
class AsfRoot:
    """The ``:root`` section.

    Attributes
    ----------
    order : tuple of str
        AMC channels of the root in file order, upper case (e.g. ``("TX", "TY", "TZ",
        "RX", "RY", "RZ")``); rotations are applied about fixed axes in this order.
    axis : str
        Euler order of ``orientation``, e.g. ``"XYZ"`` (first letter applied first).
    position : ndarray, shape (3,), file units
        Pre-set root position, added to the AMC translation.
    orientation : ndarray, shape (3,), radians
        Pre-set root orientation (x, y, z angles applied in ``axis`` order).
    """

    order: tuple[str, ...]
    axis: str = "XYZ"
    position: FloatArray = field(default_factory=lambda: np.zeros(3))
    orientation: FloatArray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True, eq=False)
class AsfBone:
    """One ``begin ... end`` block of ``:bonedata``.

    Attributes
    ----------
    id : int or None
        The ``id`` field (informative only).
    name : str
    direction : ndarray, shape (3,)
        Bone direction in world axes at rest, as written (CMU writes unit vectors).
    length : float, file units
    axis : ndarray, shape (3,), radians
        x, y, z angles of the bone's axis frame in world axes.
    axis_order : str
        The order those angles are applied in, e.g. ``"XYZ"`` (first letter first).
    dof : tuple of str
        Degrees of freedom in AMC value order, lower case (``rx ry rz tx ty tz``).
    limits : ndarray, shape (n_dof, 2)
        ``(min, max)`` per dof: radians for rotations, file units for translations;
        may be infinite. Empty when the file gives none.
    bodymass : float or None
    cofmass : float or None
    line : int
        Line of the block's ``begin`` (for error messages).
    """

    id: int | None
    name: str
    direction: FloatArray
    length: float
    axis: FloatArray
    axis_order: str
    dof: tuple[str, ...] = ()
    limits: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    bodymass: float | None = None
    cofmass: float | None = None
    line: int = 0

    @property
    def vector(self) -> FloatArray:
        """``direction * length``, shape (3,), file units, world axes at rest."""
        out: FloatArray = self.direction * self.length
        return out


@dataclass(frozen=True, eq=False)
class Asf:
    """A parsed ASF skeleton.

    Attributes
    ----------
    version : str
    name : str
    units : AsfUnits
    root : AsfRoot
    bones : dict of str to AsfBone
        By name, in file order.
    children : dict of str to tuple of str
        The ``:hierarchy``: children of ``"root"`` and of each bone, in file order.
    path : str
        The file it was read from.
    """

    version: str
    name: str
    units: AsfUnits
    root: AsfRoot
    bones: dict[str, AsfBone]
    children: dict[str, tuple[str, ...]]
    path: str = ""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """``"root"`` then every bone in depth-first hierarchy order (parents first)."""
        order: list[str] = []
        stack = [ROOT]
        while stack:
            name = stack.pop()
            order.append(name)
            stack.extend(reversed(self.children.get(name, ())))
        return tuple(order)

    @property
    def parent_of(self) -> dict[str, str]:
        """Parent name of every bone (``"root"`` for the top bones)."""
        return {c: p for p, kids in self.children.items() for c in kids}


@dataclass(frozen=True, eq=False)
class Amc:
    """A parsed AMC motion.

    Attributes
    ----------
    frame_numbers : ndarray, shape (n_frames,), int
        The frame numbers written in the file (consecutive).
    channels : dict of str to ndarray, shape (n_frames, n_dof)
        Values per bone (``"root"`` included) in its ``dof`` (or root ``order``) order:
        rotations in radians, translations in file units; zero where a frame omits
        the bone. Bones without dofs are absent.
    fully_specified : bool
        Whether the file says ``:FULLY-SPECIFIED``.
    angle_unit : {"deg", "rad"}
        How the angles were written in the file.
    path : str
    """

    frame_numbers: IntArray
    channels: dict[str, FloatArray]
    fully_specified: bool
    angle_unit: str
    path: str = ""

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.frame_numbers.shape[0])


def _read_text(path: str | Path) -> str:
    raw = Path(path).read_bytes()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def _tokenised_lines(text: str) -> list[tuple[int, list[str]]]:
    """Non-empty lines as ``(line_number, tokens)``, comments and separators removed."""
    out = []
    for number, raw in enumerate(text.split("\n"), start=1):
        hash_at = raw.find("#")
        content = raw if hash_at < 0 else raw[:hash_at]
        tokens = content.translate(_SEPARATORS).split()
        if tokens:
            out.append((number, tokens))
    return out


class _Context:
    """The file being parsed, for building errors."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)

    def error(self, message: str, line: int | None, token: str | None = None) -> AsfAmcParseError:
        return AsfAmcParseError(message, path=self.path, line=line, token=token)

    def number(self, token: str, line: int, what: str, allow_inf: bool = False) -> float:
        try:
            value = float(token)
        except ValueError:
            raise self.error(
                f"expected a number for {what}, found {token!r}", line, token
            ) from None
        if math.isnan(value) or (math.isinf(value) and not allow_inf):
            raise self.error(f"expected a finite number for {what}, found {token!r}", line, token)
        return value

    def numbers(self, tokens: list[str], count: int, line: int, what: str) -> FloatArray:
        if len(tokens) != count:
            found = " ".join(tokens) if tokens else "nothing"
            raise self.error(
                f"expected {count} numbers after '{what}', found {found!r}",
                line,
                what,
            )
        return np.array([self.number(t, line, what) for t in tokens])


def _euler_order(ctx: _Context, token: str, line: int, what: str) -> str:
    up = token.upper()
    if len(up) != 3 or sorted(up) != ["X", "Y", "Z"]:
        raise ctx.error(
            f"expected a rotation order such as XYZ for {what}, found {token!r}", line, token
        )
    return up


def _angle_scale(unit: str) -> float:
    return math.pi / 180.0 if unit == "deg" else 1.0


def _split_sections(
    ctx: _Context, lines: list[tuple[int, list[str]]]
) -> dict[str, tuple[int, list[str], list[tuple[int, list[str]]]]]:
    """Group lines by keyword: ``{keyword: (line, rest_of_keyword_line, body_lines)}``."""
    known = {
        ":version",
        ":name",
        ":units",
        ":documentation",
        ":skin",
        ":root",
        ":bonedata",
        ":hierarchy",
    }
    sections: dict[str, tuple[int, list[str], list[tuple[int, list[str]]]]] = {}
    current: list[tuple[int, list[str]]] | None = None
    free_text = False
    for number, tokens in lines:
        head = tokens[0]
        if head.startswith(":") and not (free_text and head.lower() not in known):
            keyword = head.lower()
            if keyword not in known:
                raise ctx.error(
                    f"expected an ASF keyword ({', '.join(sorted(known))}), found {head!r}",
                    number,
                    head,
                )
            if keyword in sections:
                raise ctx.error(f"expected one {keyword} section, found a second", number, head)
            current = []
            sections[keyword] = (number, tokens[1:], current)
            free_text = keyword in (":documentation", ":skin")
        elif current is None:
            raise ctx.error(
                f"expected a keyword such as :version or :units, found {head!r}", number, head
            )
        else:
            current.append((number, tokens))
    return sections


def _parse_units(ctx: _Context, body: list[tuple[int, list[str]]]) -> AsfUnits:
    values: dict[str, float | str] = {}
    for number, tokens in body:
        key = tokens[0].lower()
        if key not in ("mass", "length", "angle"):
            raise ctx.error(
                f"expected 'mass', 'length' or 'angle' in :units, found {tokens[0]!r}",
                number,
                tokens[0],
            )
        if len(tokens) != 2:
            raise ctx.error(f"expected one value after '{key}'", number, key)
        if key == "angle":
            unit = tokens[1].lower()
            if unit not in ("deg", "rad"):
                raise ctx.error(
                    f"expected 'deg' or 'rad' for angle, found {tokens[1]!r}", number, tokens[1]
                )
            values[key] = unit
        else:
            value = ctx.number(tokens[1], number, key)
            if value <= 0:
                raise ctx.error(
                    f"expected a positive {key} multiplier, found {tokens[1]!r}", number, tokens[1]
                )
            values[key] = value
    return AsfUnits(
        mass=float(values.get("mass", 1.0)),
        length=float(values.get("length", 1.0)),
        angle=str(values.get("angle", "deg")),
    )


def _parse_root(
    ctx: _Context, line: int, body: list[tuple[int, list[str]]], angle_scale: float
) -> AsfRoot:
    order: tuple[str, ...] | None = None
    axis = "XYZ"
    position: FloatArray = np.zeros(3)
    orientation: FloatArray = np.zeros(3)
    for number, tokens in body:
        key = tokens[0].lower()
        if key == "order":
            channels = tuple(t.upper() for t in tokens[1:])
            for t in channels:
                if t not in ("TX", "TY", "TZ", "RX", "RY", "RZ"):
                    raise ctx.error(
                        f"expected root channels from TX TY TZ RX RY RZ, found {t!r}", number, t
                    )
            if len(set(channels)) != len(channels):
                raise ctx.error("expected each root channel once in 'order'", number, "order")
            order = channels
        elif key == "axis":
            if len(tokens) != 2:
                raise ctx.error("expected one rotation order after 'axis'", number, "axis")
            axis = _euler_order(ctx, tokens[1], number, "the root axis")
        elif key == "position":
            position = ctx.numbers(tokens[1:], 3, number, "position")
        elif key == "orientation":
            orientation = ctx.numbers(tokens[1:], 3, number, "orientation") * angle_scale
        else:
            raise ctx.error(
                "expected 'order', 'axis', 'position' or 'orientation' in :root, "
                f"found {tokens[0]!r}",
                number,
                tokens[0],
            )
    if order is None:
        raise ctx.error("expected an 'order' line in :root", line, ":root")
    return AsfRoot(order=order, axis=axis, position=position, orientation=orientation)


_BONE_KEYS = (
    "id",
    "name",
    "direction",
    "length",
    "axis",
    "dof",
    "limits",
    "bodymass",
    "cofmass",
)


def _parse_limits(
    ctx: _Context,
    block: list[tuple[int, list[str]]],
    i: int,
    number: int,
    args: list[str],
    dof: tuple[str, ...],
    angle_scale: float,
) -> tuple[FloatArray, int]:
    """Parse ``limits`` pairs starting on ``block[i - 1]``; return them and the next index."""
    needed = 2 * len(dof)
    values = list(args)
    while len(values) < needed and i < len(block) and block[i][1][0].lower() not in _BONE_KEYS:
        number, more = block[i]
        values.extend(more)
        i += 1
    if len(values) != needed:
        raise ctx.error(
            f"expected {needed} limit values for {len(dof)} dofs, found {len(values)}",
            number,
            "limits",
        )
    pairs = np.array([ctx.number(t, number, "limits", allow_inf=True) for t in values])
    pairs = pairs.reshape(-1, 2)
    rotational = np.array([d in _ROTATION_DOFS for d in dof], dtype=bool)
    pairs[rotational] *= angle_scale
    if np.any(pairs[:, 0] > pairs[:, 1]):
        raise ctx.error("expected limits as (min max) with min <= max", number, "limits")
    return pairs, i


def _parse_dof(ctx: _Context, number: int, args: list[str]) -> tuple[str, ...]:
    dof = tuple(t.lower() for t in args)
    for t in dof:
        if t == "l":
            raise ctx.error("the bone-stretch dof 'l' is not supported", number, t)
        if t not in _BONE_DOFS:
            raise ctx.error(f"expected dofs from rx ry rz tx ty tz, found {t!r}", number, t)
    if not dof or len(set(dof)) != len(dof):
        raise ctx.error("expected each dof once after 'dof'", number, "dof")
    return dof


def _parse_bone(
    ctx: _Context, begin_line: int, block: list[tuple[int, list[str]]], angle_scale: float
) -> AsfBone:
    seen: set[str] = set()
    bone_id: int | None = None
    name: str | None = None
    direction: FloatArray | None = None
    length: float | None = None
    axis: FloatArray | None = None
    axis_order = "XYZ"
    dof: tuple[str, ...] = ()
    limits: FloatArray = np.zeros((0, 2))
    masses: dict[str, float] = {}
    i = 0
    while i < len(block):
        number, tokens = block[i]
        key = tokens[0].lower()
        args = tokens[1:]
        i += 1
        if key not in _BONE_KEYS:
            raise ctx.error(
                f"expected a bone field ({', '.join(_BONE_KEYS)}) or 'end', found {tokens[0]!r}",
                number,
                tokens[0],
            )
        if key in seen:
            raise ctx.error(f"expected one '{key}' per bone, found a second", number, key)
        seen.add(key)
        if key == "id":
            if len(args) != 1 or not (
                args[0].isascii() and args[0].isdecimal() and len(args[0]) <= _MAX_DIGITS
            ):
                raise ctx.error("expected a whole number after 'id'", number, "id")
            bone_id = int(args[0])
        elif key == "name":
            if len(args) != 1:
                raise ctx.error("expected one name after 'name'", number, "name")
            if args[0].lower() == ROOT:
                raise ctx.error("expected a bone name other than 'root'", number, args[0])
            name = args[0]
        elif key == "direction":
            direction = ctx.numbers(args, 3, number, "direction")
        elif key == "length":
            length = float(ctx.numbers(args, 1, number, "length")[0])
            if length < 0:
                raise ctx.error(f"expected a length >= 0, found {args[0]!r}", number, args[0])
        elif key in ("bodymass", "cofmass"):
            masses[key] = float(ctx.numbers(args, 1, number, key)[0])
        elif key == "axis":
            if len(args) != 4:
                raise ctx.error(
                    "expected three angles and a rotation order after 'axis'", number, "axis"
                )
            axis = ctx.numbers(args[:3], 3, number, "axis") * angle_scale
            axis_order = _euler_order(ctx, args[3], number, "the bone axis")
        elif key == "dof":
            dof = _parse_dof(ctx, number, args)
        else:
            if not dof:
                raise ctx.error("expected 'dof' before 'limits'", number, "limits")
            limits, i = _parse_limits(ctx, block, i, number, args, dof, angle_scale)
    if name is None or direction is None or length is None or axis is None:
        missing = next(
            k
            for k, v in (
                ("name", name),
                ("direction", direction),
                ("length", length),
                ("axis", axis),
            )
            if v is None
        )
        raise ctx.error(f"expected a '{missing}' line in this bone", begin_line, missing)
    return AsfBone(
        id=bone_id,
        name=name,
        direction=direction,
        length=length,
        axis=axis,
        axis_order=axis_order,
        dof=dof,
        limits=limits,
        bodymass=masses.get("bodymass"),
        cofmass=masses.get("cofmass"),
        line=begin_line,
    )


def _parse_bonedata(
    ctx: _Context, line: int, body: list[tuple[int, list[str]]], angle_scale: float
) -> dict[str, AsfBone]:
    bones: dict[str, AsfBone] = {}
    i = 0
    while i < len(body):
        number, tokens = body[i]
        if tokens[0].lower() != "begin" or len(tokens) != 1:
            raise ctx.error(f"expected 'begin' of a bone, found {tokens[0]!r}", number, tokens[0])
        j = i + 1
        while j < len(body) and body[j][1][0].lower() not in ("end", "begin"):
            j += 1
        if j == len(body) or body[j][1][0].lower() != "end":
            where = body[j][0] if j < len(body) else body[-1][0]
            raise ctx.error("expected 'end' to close the bone opened by 'begin'", where, "end")
        if len(body[j][1]) != 1:
            raise ctx.error("expected nothing after 'end'", body[j][0], body[j][1][1])
        bone = _parse_bone(ctx, number, body[i + 1 : j], angle_scale)
        if bone.name in bones:
            raise ctx.error(f"expected unique bone names, {bone.name!r} appears twice", number)
        bones[bone.name] = bone
        i = j + 1
    if not bones:
        raise ctx.error("expected at least one bone in :bonedata", line, ":bonedata")
    return bones


def _parse_hierarchy(
    ctx: _Context, line: int, body: list[tuple[int, list[str]]], bones: Mapping[str, AsfBone]
) -> dict[str, tuple[str, ...]]:
    if not body or [t.lower() for t in body[0][1]] != ["begin"]:
        raise ctx.error("expected 'begin' after :hierarchy", body[0][0] if body else line, "begin")
    if len(body) < 2 or [t.lower() for t in body[-1][1]] != ["end"]:
        raise ctx.error("expected 'end' to close :hierarchy", body[-1][0], "end")
    children: dict[str, list[str]] = {}
    parent_of: dict[str, str] = {}
    for number, tokens in body[1:-1]:
        parent = ROOT if tokens[0].lower() == ROOT else tokens[0]
        if parent != ROOT and parent not in bones:
            raise ctx.error(f"expected a bone name or 'root', found {parent!r}", number, parent)
        if len(tokens) < 2:
            raise ctx.error(f"expected children after {parent!r}", number, parent)
        for child in tokens[1:]:
            if child not in bones:
                raise ctx.error(
                    f"expected a bone name from :bonedata, found {child!r}", number, child
                )
            if child in parent_of:
                raise ctx.error(
                    f"expected one parent per bone; {child!r} already hangs on "
                    f"{parent_of[child]!r}",
                    number,
                    child,
                )
            parent_of[child] = parent
            children.setdefault(parent, []).append(child)
    reached = {ROOT}
    stack = [ROOT]
    while stack:
        for child in children.get(stack.pop(), []):
            reached.add(child)
            stack.append(child)
    for name, bone in bones.items():
        if name not in reached:
            why = "has no parent" if name not in parent_of else "is in a cycle"
            raise ctx.error(
                f"expected every bone to hang on root in :hierarchy; {name!r} {why}",
                bone.line,
                name,
            )
    return {p: tuple(c) for p, c in children.items()}


def read_asf(path: str | Path) -> Asf:
    """Read an ASF skeleton file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Asf
        Angles in radians, lengths in file units.

    Raises
    ------
    AsfAmcParseError
        If the file is malformed (the message names line, token and expectation).
    """
    ctx = _Context(path)
    lines = _tokenised_lines(_read_text(path))
    if not lines:
        raise ctx.error("expected an ASF skeleton, found an empty file", None)
    sections = _split_sections(ctx, lines)
    for required in (":root", ":bonedata", ":hierarchy"):
        if required not in sections:
            raise ctx.error(f"expected a {required} section, found none", None, required)
    version = " ".join(sections[":version"][1]) if ":version" in sections else ""
    name = " ".join(sections[":name"][1]) if ":name" in sections else ""
    for keyword in (":version", ":name"):
        if keyword in sections and sections[keyword][2]:
            number, tokens = sections[keyword][2][0]
            raise ctx.error(f"expected a keyword after {keyword}, found {tokens[0]!r}", number)
    for keyword, (number, rest, _) in sections.items():
        if rest and keyword not in (":version", ":name", ":documentation", ":skin"):
            raise ctx.error(f"expected nothing after {keyword}, found {rest[0]!r}", number, rest[0])
    units = _parse_units(ctx, sections[":units"][2]) if ":units" in sections else AsfUnits()
    scale = _angle_scale(units.angle)
    root_line, _, root_body = sections[":root"]
    root = _parse_root(ctx, root_line, root_body, scale)
    bone_line, _, bone_body = sections[":bonedata"]
    bones = _parse_bonedata(ctx, bone_line, bone_body, scale)
    hier_line, _, hier_body = sections[":hierarchy"]
    children = _parse_hierarchy(ctx, hier_line, hier_body, bones)
    return Asf(
        version=version,
        name=name,
        units=units,
        root=root,
        bones=bones,
        children=children,
        path=str(path),
    )


def _channel_layout(asf: Asf) -> dict[str, tuple[int, int, tuple[str, ...]]]:
    """``{bone: (first column, n_values, dof)}`` for the root and every bone with dofs."""
    layout: dict[str, tuple[int, int, tuple[str, ...]]] = {}
    column = 0
    root_dof = tuple(c.lower() for c in asf.root.order)
    layout[ROOT] = (column, len(root_dof), root_dof)
    column += len(root_dof)
    for name, bone in asf.bones.items():
        if bone.dof:
            layout[name] = (column, len(bone.dof), bone.dof)
            column += len(bone.dof)
    return layout


def read_amc(path: str | Path, asf: Asf) -> Amc:
    """Read an AMC motion file against its skeleton.

    Parameters
    ----------
    path : str or Path
    asf : Asf
        The skeleton the motion was written for (gives each bone's dofs).

    Returns
    -------
    Amc
        Values per bone in ``dof`` order; rotations in radians.

    Raises
    ------
    AsfAmcParseError
        On unknown bones, wrong value counts, non-consecutive frame numbers, values
        before the first frame, a bone twice in one frame, or an empty motion.
    """
    ctx = _Context(path)
    layout = _channel_layout(asf)
    n_columns = sum(n for _, n, _ in layout.values())
    dofless = {name for name, bone in asf.bones.items() if not bone.dof}
    rows: list[list[float]] = []
    frame_numbers: list[int] = []
    fully_specified = False
    angle_unit: str | None = None
    row: list[float] = []
    seen: set[str] = set()
    for number, raw in enumerate(_read_text(path).split("\n"), start=1):
        hash_at = raw.find("#")
        tokens = (raw if hash_at < 0 else raw[:hash_at]).split()
        if not tokens:
            continue
        head = tokens[0]
        if head.startswith(":"):
            keyword = head.upper()
            if frame_numbers:
                raise ctx.error(f"expected bone data, found the keyword {head!r}", number, head)
            if len(tokens) != 1:
                raise ctx.error(f"expected nothing after {head}", number, tokens[1])
            if keyword == ":FULLY-SPECIFIED":
                fully_specified = True
            elif keyword in (":DEGREES", ":RADIANS"):
                unit = "deg" if keyword == ":DEGREES" else "rad"
                if angle_unit is not None and angle_unit != unit:
                    raise ctx.error(
                        "expected one of :DEGREES or :RADIANS, found both", number, head
                    )
                angle_unit = unit
            else:
                raise ctx.error(
                    f"expected :FULLY-SPECIFIED, :DEGREES or :RADIANS, found {head!r}", number, head
                )
            continue
        if len(tokens) == 1 and head.isascii() and head.isdecimal():
            if len(head) > _MAX_DIGITS:
                raise ctx.error(f"expected a frame number, found {head[:20]!r}...", number, head)
            frame = int(head)
            if frame_numbers and frame != frame_numbers[-1] + 1:
                raise ctx.error(
                    f"expected frame {frame_numbers[-1] + 1}, found frame {frame}", number, head
                )
            frame_numbers.append(frame)
            row = [0.0] * n_columns
            rows.append(row)
            seen = set()
            continue
        if not frame_numbers:
            raise ctx.error(f"expected a frame number, found {head!r}", number, head)
        slot = layout.get(head)
        if slot is None:
            if head in dofless and len(tokens) == 1:
                continue
            if head in dofless:
                raise ctx.error(f"expected no values for {head!r} (it has no dof)", number, head)
            raise ctx.error(
                f"expected a frame number or a bone of {Path(asf.path).name or 'the ASF'}, "
                f"found {head!r}",
                number,
                head,
            )
        start, count, dof = slot
        if len(tokens) - 1 != count:
            raise ctx.error(
                f"expected {count} values for {head!r} ({' '.join(dof)}), found {len(tokens) - 1}",
                number,
                head,
            )
        if head in seen:
            raise ctx.error(f"expected {head!r} once per frame, found it again", number, head)
        seen.add(head)
        try:
            values = [float(t) for t in tokens[1:]]
        except ValueError:
            bad = next(t for t in tokens[1:] if not _is_float(t))
            raise ctx.error(f"expected a number for {head!r}, found {bad!r}", number, bad) from None
        if not math.isfinite(math.fsum(values)) and not all(map(math.isfinite, values)):
            bad = next(t for t, v in zip(tokens[1:], values, strict=True) if not math.isfinite(v))
            raise ctx.error(f"expected a finite number for {head!r}, found {bad!r}", number, bad)
        row[start : start + count] = values
    if not frame_numbers:
        raise ctx.error("expected at least one frame, found none", None)
    unit = angle_unit if angle_unit is not None else asf.units.angle
    table = np.array(rows, dtype=np.float64).reshape(len(rows), n_columns)
    channels: dict[str, FloatArray] = {}
    scale = _angle_scale(unit)
    for name, (start, count, dof) in layout.items():
        bone_values = table[:, start : start + count].copy()
        rotational = np.array([d in _ROTATION_DOFS for d in dof], dtype=bool)
        bone_values[:, rotational] *= scale
        channels[name] = bone_values
    return Amc(
        frame_numbers=np.array(frame_numbers, dtype=np.int64),
        channels=channels,
        fully_specified=fully_specified,
        angle_unit=unit,
        path=str(path),
    )


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True
