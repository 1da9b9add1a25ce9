"""Named retrieval variants and query modes: pure data, cheap to import.

What the command line lists in its options (``puppetcap search --variant``) lives here,
apart from :mod:`puppetcap.retrieval.search`, which loads the compiled DTW kernels and
re-exports the variants, modes and error. It imports only
numpy (through :mod:`puppetcap.motiondb.index`); :class:`Variant`'s methods import the DTW
options and feature kinds when called. It holds:

- :data:`MODES`, the query modes;
- :class:`Variant` (one retrieval method), :data:`DEFAULT`, the named :data:`VARIANTS`,
  :data:`DEFAULT_VARIANT` and :func:`get_variant`;

Conventions: angles (``Variant.threshold``) in radians; DTW bands in frames.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from puppetcap.motiondb.index import AFFECTED_THRESHOLD, MIN_SIMILARITY
from puppetcap.retrieval.errors import RetrievalError

if TYPE_CHECKING:
    from puppetcap.retrieval.dtw import DtwOptions

#: Query modes: a handful of key poses, or a continuous window of frames.
MODES = ("keyframe", "continuous")


@dataclass(frozen=True)
class Variant:
    """One retrieval method: local cost, alignment and candidate selection.

    Attributes
    ----------
    name : str
    cost : str
        A :data:`puppetcap.retrieval.dtw.COST_KINDS` name.
    subsequence : bool
        Match the best segment inside each clip (else the whole clip).
    norm : str
        DTW cost normalisation.
    band : int
        Sakoe-Chiba radius for whole-clip DTW, frames (``-1``: none).
    keyframe_step : bool
        In keyframe mode, match each key pose to one clip frame (strictly increasing),
        skipping the frames between (else the symmetric DTW steps).
    use_index : bool
        Select candidates with the affected-joints index ...
    index_modes : tuple of str
        ... in these query modes.
    joints : {"moved", "all"}
        Joints compared when the user asks for ``auto``.
    root_tilt : bool
        Also compare the root's pitch and roll (``euler`` features): how the pelvis leans,
        which the query gives relative to gravity
        (:class:`~puppetcap.retrieval.search.Query`).
    continuous_joints : {"", "moved", "all"}
        The same for continuous queries; empty: as ``joints``.
    threshold : float, radians
        Affected-joint threshold of the index.
    min_similarity : float
        Jaccard similarity of moved and affected joints for a candidate (the index).
    min_candidates : int
        If fewer motions pass the index, the most similar ones up to this many are taken.
    feature : str
        A :data:`puppetcap.retrieval.features.FEATURES` kind compared by ``cost``;
        empty: the cost's own (:data:`~puppetcap.retrieval.features.COST_FEATURE`).
    continuous_feature : str
        The kind for continuous queries; empty: as ``feature``.
    part_weights : tuple of float
        For kinds made of several Euler parts (:data:`~puppetcap.retrieval.features.
        EULER_PARTS`), the weight of each part's terms in the local cost's mean (angle,
        centered, velocity ...); empty: all equal.
    index_judged : bool
        The index compares only the joints the query tells about
        (:func:`puppetcap.motiondb.index.judged_joints`): a joint the tracker rarely saw
        counts neither as moved nor as still. Off: an unseen joint counts as still.
    index_moved_only : tuple of str
        Query modes in which the index judges only the moved joints: a candidate must move
        at least ``min_similarity`` of them (containment), and the joints the user held
        count neither way. In continuous input a person moves a limb or two at a time and
        holds the rest, which says nothing about the motion.
    continuous_moved_percentile : float
        A continuous query's moved joints are those whose spread between this percentile
        and ``100 - percentile`` reaches ``threshold`` (0: minimum to maximum, as for key
        poses; :func:`puppetcap.motiondb.index.moved_joints`).
    step_penalty : float, local-cost units
        Added to each non-diagonal step of the symmetric DTW pattern (continuous input;
        :class:`~puppetcap.retrieval.dtw.DtwOptions`); 0: none.
    state_weights : tuple of float
        For a query with the pose stage's joint states (``Query.states``), the weights of
        an observed, an inferred and a predicted joint's terms in each frame's local cost
        (each > 0); empty: every known joint alike.
    """

    name: str
    cost: str = "canberra"
    subsequence: bool = True
    norm: str = "query"
    band: int = -1
    keyframe_step: bool = True
    use_index: bool = True
    index_modes: tuple[str, ...] = ("keyframe", "continuous")
    joints: str = "moved"
    root_tilt: bool = False
    continuous_joints: str = ""
    threshold: float = AFFECTED_THRESHOLD
    min_similarity: float = MIN_SIMILARITY
    min_candidates: int = 0
    feature: str = ""
    continuous_feature: str = ""
    part_weights: tuple[float, ...] = ()
    index_judged: bool = False
    index_moved_only: tuple[str, ...] = ()
    continuous_moved_percentile: float = 0.0
    step_penalty: float = 0.0
    state_weights: tuple[float, ...] = ()

    def moved_percentile(self, mode: str) -> float:
        """Return the spread percentile of :func:`~puppetcap.motiondb.index.moved_joints`."""
        return self.continuous_moved_percentile if mode == "continuous" else 0.0

    def feature_kind(self, mode: str) -> str:
        """Return the feature kind compared for a query mode."""
        from puppetcap.retrieval.features import COST_FEATURE

        if mode == "continuous" and self.continuous_feature:
            return self.continuous_feature
        return self.feature or COST_FEATURE[self.cost]

    def dtw_options(self, mode: str) -> DtwOptions:
        """DTW options for a query mode."""
        from puppetcap.retrieval.dtw import DtwOptions

        step = "keyframe" if (mode == "keyframe" and self.keyframe_step) else "symmetric"
        band = self.band if (step == "symmetric" and not self.subsequence) else -1
        return DtwOptions(
            cost=self.cost,
            step=step,
            subsequence=self.subsequence,
            norm=self.norm,
            band=band,
            step_penalty=self.step_penalty if step == "symmetric" else 0.0,
        )


#: The default until session 8 (see :data:`DEFAULT_VARIANT`): kept as ``centered-velocity``.
CENTERED_VELOCITY = Variant(
    "centered-velocity",
    cost="canberra",
    joints="all",
    root_tilt=True,
    continuous_joints="moved",
    min_candidates=20,
    feature="euler-centered",
    continuous_feature="euler-centered-velocity",
    part_weights=(1.0, 2.0, 2.0),
    index_judged=True,
    index_moved_only=("continuous",),
    continuous_moved_percentile=5.0,
)

#: The default variant (see :data:`DEFAULT_VARIANT`): ``centered-velocity`` with, for
#: continuous input, the velocities weighted 4 against the angles' 1 and their deviations'
#: 2 (key poses have no velocity: unchanged). Chosen in session 10 on 388 continuous
#: queries through the virtual studio (seed 2, humanoid-10, one camera): 68.3 / 79.9 %
#: top-1 / top-3 against 56.2 / 71.1 for session 9's ``velocity6-penalty`` (which was
#: chosen on direct input) and 66.2 / 79.4 for ``centered-velocity``; a DTW step penalty
#: lost through the studio at every weight (``docs/retrieval.md``, "Continuous input
#: through the studio, session 10"). Since session 11 a joint the pose stage predicted
#: (neither seen nor inferred: its marker lost) counts half (``state_weights``;
#: ``docs/retrieval.md``, "Predicted joints count half").
DEFAULT = replace(
    CENTERED_VELOCITY,
    name="default",
    part_weights=(1.0, 2.0, 4.0),
    state_weights=(1.0, 1.0, 0.5),
)
#: Session 10's default: every known joint counts alike.
VELOCITY4 = replace(DEFAULT, name="velocity4", state_weights=())
#: Session 9's default: a step penalty of 0.1 and the velocities weighted 6, chosen on
#: direct input (seed 0); better there, worse through the studio.
VELOCITY6_PENALTY = replace(
    CENTERED_VELOCITY, name="velocity6-penalty", part_weights=(1.0, 2.0, 6.0), step_penalty=0.1
)

#: Named variants: the default, the paper taken literally (``paper``: index, DTW over whole
#: clips with the Canberra distance on raw joint angles, all joints, unnormalised sum) and
#: those ``docs/retrieval.md`` reports. Variants tried and retired are recorded there.
VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant(
            "paper",
            cost="canberra-paper",
            subsequence=False,
            norm="none",
            keyframe_step=False,
            joints="all",
        ),
        DEFAULT,
        VELOCITY4,
        VELOCITY6_PENALTY,
        CENTERED_VELOCITY,
        replace(CENTERED_VELOCITY, name="centered-penalty", step_penalty=0.1),
        replace(CENTERED_VELOCITY, name="centered-l1", cost="l1"),
        replace(CENTERED_VELOCITY, name="centered-unjudged", index_judged=False),
        replace(
            CENTERED_VELOCITY,
            name="centered-keyframe-index",
            index_modes=("keyframe",),
            index_moved_only=(),
            continuous_moved_percentile=0.0,
        ),
        replace(CENTERED_VELOCITY, name="centered-minmax", continuous_moved_percentile=0.0),
        replace(CENTERED_VELOCITY, name="centered-equal", part_weights=()),
        replace(
            CENTERED_VELOCITY,
            name="centered-moved",
            joints="moved",
            continuous_joints="",
            min_candidates=0,
        ),
        Variant(
            "tilt-velocity",
            cost="l1",
            index_modes=("keyframe",),
            root_tilt=True,
            continuous_feature="euler-velocity",
        ),
        Variant("l1-euler", cost="l1", index_modes=("keyframe",)),
        Variant("canberra", cost="canberra"),
        Variant("geodesic", cost="geodesic"),
        Variant("position", cost="euclidean"),
        Variant("direction", cost="euclidean", feature="direction", index_modes=("keyframe",)),
        Variant("swing", cost="euclidean", feature="swing", index_modes=("keyframe",)),
    )
}

#: The variant used when none is named: the best on ``puppetcap eval retrieval`` (all
#: classes with >= 5 clips, both modes, 0 and 2 hidden markers, via direct, three seeds;
#: what it does and the figures against the others are in ``docs/retrieval.md``).
DEFAULT_VARIANT = "default"


def get_variant(name: str) -> Variant:
    """Return the named variant, or a :class:`RetrievalError` listing the names."""
    try:
        return VARIANTS[name]
    except KeyError:
        raise RetrievalError(
            f"variant must be one of {', '.join(VARIANTS)}, got {name!r}", token="variant"
        ) from None
