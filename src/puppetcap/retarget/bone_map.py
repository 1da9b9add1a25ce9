"""Map a skeleton's bones to a canonical humanoid joint set.

Names are only used for what they say reliably: the side (``Left``/``Right``, ``_L``,
``.L``, ``L`` suffix, ``L`` prefix, ASF's ``l`` prefix) and a few body parts (hand, foot,
head, and the leg/arm segment words). The rest comes from the hierarchy: the hips are the
common ancestor of the two upper legs, the chest the common ancestor of the two upper
arms, the spine the first joint from the hips towards the chest, the neck the first joint
from the chest towards the head. This covers Mixamo (``mixamorig:LeftForeArm``), VRM
(``leftLowerArm``, ``J_Bip_L_LowerArm``), CMU BVH (``LeftForeArm``) and ASF (``lradius``),
Bandai Namco (``LowerArm_L``) and plain names (``LowerArmL``, ``forearm.L``, ``Arm_L``).

A mapping file (YAML, ``canonical_joint: bone name``, optionally in ``source:`` and
``target:`` sections) overrides any entry.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

import yaml

from puppetcap.retarget.errors import RetargetError
from puppetcap.skeleton.model import Skeleton

SIDES = ("left", "right")
LIMB_PARTS = (
    "shoulder",
    "upper_arm",
    "lower_arm",
    "hand",
    "upper_leg",
    "lower_leg",
    "foot",
    "toes",
)
#: The canonical joints, parents before children.
CANONICAL_JOINTS: tuple[str, ...] = ("hips", "spine", "chest", "neck", "head") + tuple(
    f"{side}_{part}" for side in SIDES for part in LIMB_PARTS
)
#: Joints a retarget cannot do without.
REQUIRED_JOINTS: tuple[str, ...] = ("hips",) + tuple(
    f"{side}_{part}"
    for side in SIDES
    for part in ("upper_arm", "lower_arm", "upper_leg", "lower_leg")
)
#: The canonical parent of each canonical joint (``None`` for the hips).
CANONICAL_PARENT: dict[str, str | None] = {
    "hips": None,
    "spine": "hips",
    "chest": "spine",
    "neck": "chest",
    "head": "neck",
    **{
        f"{s}_{p}": f"{s}_{q}" if q else parent
        for s in SIDES
        for p, q, parent in (
            ("shoulder", "", "chest"),
            ("upper_arm", "shoulder", ""),
            ("lower_arm", "upper_arm", ""),
            ("hand", "lower_arm", ""),
            ("upper_leg", "", "hips"),
            ("lower_leg", "upper_leg", ""),
            ("foot", "lower_leg", ""),
            ("toes", "foot", ""),
        )
    },
}

_WORDS: dict[str, tuple[str, ...]] = {
    "shoulder": ("shoulder", "clavicle", "collar", "collarbone"),
    "upper_arm": ("upperarm", "arm", "humerus", "uparm"),
    "lower_arm": ("lowerarm", "forearm", "radius", "elbow", "lowarm"),
    "hand": ("hand", "wrist"),
    "upper_leg": ("upperleg", "upleg", "thigh", "femur"),
    "lower_leg": ("lowerleg", "leg", "shin", "calf", "tibia", "knee", "lowleg"),
    "foot": ("foot", "ankle"),
    "toes": ("toes", "toe", "toebase", "ball"),
    "head": ("head",),
    "hips": ("hips", "hip", "pelvis"),
}
_ALL_WORDS = {w for words in _WORDS.values() for w in words}
_NOISE = re.compile(r"^(mixamorig\d*|bip\d*|def|jnt|b)[_\-.\s]", re.I)


def split_name(name: str) -> tuple[str | None, str]:
    """Return the side and body-part word of a bone name.

    Parameters
    ----------
    name : str
        E.g. ``"mixamorig:LeftForeArm"``, ``"UpperArm_L"``, ``"lfemur"``.

    Returns
    -------
    side : {"left", "right"} or None
    core : str
        Lower-case letters only, side and namespace removed (``"forearm"``).
    """
    base = name.rsplit(":", 1)[-1].rsplit("|", 1)[-1]
    side: str | None = None
    vrm = re.match(r"^J_Bip_([LRC])_(.*)$", base, re.I)
    if vrm:
        base = vrm.group(2)
        side = {"l": "left", "r": "right"}.get(vrm.group(1).lower())
    base = _NOISE.sub("", base) or base
    low = base.lower()
    for word in SIDES:
        if word in low:
            side = side or word
            i = low.index(word)
            base = base[:i] + base[i + len(word) :]
            low = base.lower()
            break
    else:
        patterns = (
            r"(?:^|[._\-\s])([LRlr])(?:[._\-\s]|$)",
            r"(?<=[a-z0-9])([LR])$",
            r"^([LR])(?=[A-Z])",
        )
        for pattern in patterns:
            match = re.search(pattern, base)
            if match:
                side = side or ("left" if match.group(1).lower() == "l" else "right")
                base = base[: match.start(1)] + base[match.end(1) :]
                break
        else:
            stripped = re.sub(r"[^a-z]", "", low)
            if stripped[:1] in ("l", "r") and stripped[1:] in _ALL_WORDS | {"hipjoint"}:
                side = side or ("left" if stripped[0] == "l" else "right")
                base = base[1:]
    return side, re.sub(r"[^a-z]", "", base.lower())


def _depth(skeleton: Skeleton, j: int) -> int:
    return len(skeleton.chain_to_root(j))


def _common_ancestor(skeleton: Skeleton, a: int, b: int) -> int:
    chain_a = skeleton.chain_to_root(a)
    chain_b = set(skeleton.chain_to_root(b))
    return next(j for j in chain_a if j in chain_b)


def _path_down(skeleton: Skeleton, top: int, bottom: int) -> list[int]:
    """Joints strictly below ``top`` down to ``bottom`` (empty if ``bottom`` is not below)."""
    chain = skeleton.chain_to_root(bottom)
    if top not in chain:
        return []
    return chain[: chain.index(top)][::-1]


def automatic_bone_map(skeleton: Skeleton) -> dict[str, str]:
    """Return the canonical joints found in ``skeleton`` (canonical name -> bone name).

    Joints that cannot be found are left out; see :func:`bone_map` for the checked version.
    """
    found: dict[str, int] = {}
    parts: dict[tuple[str | None, str], list[int]] = {}
    for j, name in enumerate(skeleton.names):
        side, core = split_name(name)
        for part, words in _WORDS.items():
            if core in words:
                parts.setdefault((side, part), []).append(j)
    for side in SIDES:
        for part in LIMB_PARTS:
            cands = parts.get((side, part), [])
            if cands:
                found[f"{side}_{part}"] = min(cands, key=lambda j: _depth(skeleton, j))
        # A lower-leg word that is really an upper leg ("Leg" above "Knee"), or a missing
        # segment: use the hierarchy above the hand / foot.
        for upper, lower, end in (
            ("upper_arm", "lower_arm", "hand"),
            ("upper_leg", "lower_leg", "foot"),
        ):
            u, lo, e = (found.get(f"{side}_{p}") for p in (upper, lower, end))
            if lo is None and u is not None and e is not None:
                between = _path_down(skeleton, u, e)[:-1]
                if between:
                    found[f"{side}_{lower}"] = between[0]
            if u is None and lo is not None:
                parent = int(skeleton.parents[lo])
                if parent >= 0:
                    found[f"{side}_{upper}"] = parent
        hand, lower_arm = found.get(f"{side}_hand"), found.get(f"{side}_lower_arm")
        if hand is not None and lower_arm is not None and not _path_down(skeleton, lower_arm, hand):
            del found[f"{side}_hand"]
    legs = [found.get(f"{s}_upper_leg") for s in SIDES]
    arms = [found.get(f"{s}_shoulder", found.get(f"{s}_upper_arm")) for s in SIDES]
    if legs[0] is not None and legs[1] is not None:
        found["hips"] = _common_ancestor(skeleton, legs[0], legs[1])
    elif parts.get((None, "hips")):
        found["hips"] = min(parts[(None, "hips")], key=lambda j: _depth(skeleton, j))
    if arms[0] is not None and arms[1] is not None:
        chest = _common_ancestor(skeleton, arms[0], arms[1])
        if "hips" in found and _path_down(skeleton, found["hips"], chest):
            found["chest"] = chest
            found["spine"] = _path_down(skeleton, found["hips"], chest)[0]
            if found["spine"] == chest:
                del found["spine"]
    heads = [j for j in parts.get((None, "head"), []) if "chest" in found]
    heads = [j for j in heads if _path_down(skeleton, found["chest"], j)]
    if heads:
        head = min(heads, key=lambda j: _depth(skeleton, j))
        found["head"] = head
        below = _path_down(skeleton, found["chest"], head)
        if below[0] != head:
            found["neck"] = below[0]
    for side in SIDES:
        shoulder, upper_arm = found.get(f"{side}_shoulder"), found.get(f"{side}_upper_arm")
        if shoulder is not None and (
            shoulder == upper_arm or ("chest" in found and shoulder == found["chest"])
        ):
            del found[f"{side}_shoulder"]
    return {k: skeleton.names[found[k]] for k in CANONICAL_JOINTS if k in found}


def load_map_file(path: str | Path) -> dict[str, dict[str, str]]:
    """Read a YAML mapping file.

    Either flat, ``canonical_joint: bone name`` lines for the target model, or with
    ``source:`` and/or ``target:`` sections holding such lines for each skeleton.

    Returns
    -------
    dict
        ``{"source": {...}, "target": {...}}`` (each possibly empty).

    Raises
    ------
    RetargetError
        If the file is not such a mapping or names an unknown canonical joint.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise RetargetError(
            f"not valid YAML: {exc}", path=path, line=mark.line + 1 if mark else None
        ) from None
    if not isinstance(data, dict):
        raise RetargetError(
            "expected a mapping 'canonical_joint: bone name' (e.g. 'left_hand: Hand_L')",
            path=path,
        )
    lines = text.splitlines()

    def line_of(key: str) -> int | None:
        return next((i + 1 for i, t in enumerate(lines) if t.strip().startswith(f"{key}:")), None)

    sections = (
        {k: data.get(k) or {} for k in ("source", "target")}
        if set(data) <= {"source", "target"}
        else {"source": {}, "target": data}
    )
    out: dict[str, dict[str, str]] = {"source": {}, "target": {}}
    for section, entries in sections.items():
        if not isinstance(entries, dict):
            raise RetargetError(
                f"{section}: expected 'canonical_joint: bone name' lines",
                path=path,
                line=line_of(section),
                token=section,
            )
        for key, value in entries.items():
            if key not in CANONICAL_JOINTS:
                raise RetargetError(
                    f"unknown canonical joint {key!r}; expected one of "
                    f"{', '.join(CANONICAL_JOINTS)}",
                    path=path,
                    line=line_of(str(key)),
                    token=str(key),
                )
            if not isinstance(value, str):
                raise RetargetError(
                    f"{key}: expected a bone name, got {value!r}",
                    path=path,
                    line=line_of(str(key)),
                    token=str(key),
                )
            out[section][str(key)] = value
    return out


def bone_map(
    skeleton: Skeleton,
    overrides: Mapping[str, str] | None = None,
    *,
    source: str | Path | None = None,
    map_path: str | Path | None = None,
) -> dict[str, int]:
    """Canonical joint -> joint index, automatic with overrides, checked for completeness.

    Parameters
    ----------
    skeleton : Skeleton
    overrides : mapping of str to str, optional
        Canonical joint -> bone name entries that win over the automatic ones.
    source : str or Path, optional
        The file the skeleton came from (for the error message).
    map_path : str or Path, optional
        The mapping file ``overrides`` came from (for the error message).

    Returns
    -------
    dict of str to int
        In :data:`CANONICAL_JOINTS` order.

    Raises
    ------
    RetargetError
        If a required joint is missing (the message lists them and the unmapped bones), or
        an override names a bone the skeleton does not have.
    """
    names = automatic_bone_map(skeleton)
    for key, bone in (overrides or {}).items():
        if bone not in skeleton.names:
            raise RetargetError(
                f"{key}: no bone named {bone!r} in {source or 'the skeleton'}",
                path=map_path,
                token=key,
            )
        names[key] = bone
    missing = [k for k in REQUIRED_JOINTS if k not in names]
    if missing:
        used = set(names.values())
        unmapped = [n for n in skeleton.names if n not in used]
        raise RetargetError(
            f"could not map {', '.join(missing)}; bones left unmapped: "
            f"{', '.join(unmapped[:40])}{' ...' if len(unmapped) > 40 else ''}; "
            "give them in a --map MAP.yaml ('left_upper_arm: BoneName')",
            path=source,
            token=missing[0],
        )
    return {k: skeleton.index(names[k]) for k in CANONICAL_JOINTS if k in names}
