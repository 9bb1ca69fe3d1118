"""Settings of the silhouette fit: five small frozen configs, one per concern, and
`ModelFitConfig`, which holds them all (flat: ``ModelFitConfig(max_nfev=12)``,
``cfg.max_nfev``; each stage takes the part it reads).

- `ResidualConfig`: what the fit measures (samples, weights, priors, loss).
- `SolverConfig`: how long it iterates and which rms it accepts.
- `ColdSearchConfig`: the search from generic postures without a usable previous fit.
- `PartialFitConfig`: when a rejected fit still counts for a hand partly hidden.
- `TipEvidenceConfig`: when a fitted tip counts as seen (and the tracker's anchors).
"""

from __future__ import annotations

from dataclasses import dataclass

from handbridge.errors import ConfigError


def _require(ok: bool, name: str, need: str, value: object) -> None:
    """Raise `ConfigError` naming ``name``, what it needs and the ``value`` it got."""
    if not ok:
        raise ConfigError(f"{name} must be {need}, got {value!r}")


@dataclass(frozen=True)
class ResidualConfig:
    """The fit's residuals: silhouette samples, their weights, priors and loss."""

    contour_samples: int = 64
    """Silhouette contour points per view used as residuals (>= 8)."""
    axis_samples: int = 3
    """Points per finger capsule axis for the inside-the-mask term (>= 2)."""
    inside_margin: float = 0.5
    """An axis point should lie this fraction of its projected radius inside the mask
    edge (>= 0)."""
    inside_weight: float = 1.0
    """Weight of the inside-the-mask residuals (in px)."""
    contour_weight: float = 1.0
    """Weight of the contour-on-the-surface residuals (in px)."""
    angle_sigma: float = 0.6
    """[rad] prior toward the initial (previous) joint angles."""
    rotation_sigma: float = 0.5
    """[rad] prior toward the initial wrist orientation."""
    translation_sigma: float = 0.05
    """[m] prior toward the initial wrist position."""
    tip_sigma: float = 0.01
    """[m] of the residual to a measured 3D tip in a warm-started fit (the prediction is
    close: the silhouette decides, a contour tip on a knuckle does not pull the
    finger)."""
    cold_tip_sigma: float = 0.004
    """[m] the same in a cold fit (the measured tips guide the search from generic
    postures toward the hand's)."""
    loss_scale_px: float = 0.0
    """[px] scale of the Cauchy loss on the silhouette residuals (0: plain least
    squares)."""
    sdf_scale: int = 2
    """Image pixels per cell of the signed distance grid (1 or 2; see
    `prepare_silhouette`)."""

    def __post_init__(self) -> None:
        _require(self.sdf_scale in (1, 2), "sdf_scale", "1 or 2", self.sdf_scale)
        _require(self.contour_samples >= 8, "contour_samples", ">= 8", self.contour_samples)
        _require(self.axis_samples >= 2, "axis_samples", ">= 2", self.axis_samples)
        for name in (
            "angle_sigma",
            "rotation_sigma",
            "translation_sigma",
            "tip_sigma",
            "cold_tip_sigma",
        ):
            _require(getattr(self, name) > 0.0, name, "> 0", getattr(self, name))
        _require(self.loss_scale_px >= 0.0, "loss_scale_px", ">= 0", self.loss_scale_px)
        _require(self.inside_margin >= 0.0, "inside_margin", ">= 0", self.inside_margin)


@dataclass(frozen=True)
class SolverConfig:
    """The Levenberg-Marquardt runs and the rms that accepts, seeds or retries a fit."""

    max_nfev: int = 8
    """Levenberg-Marquardt iterations (Jacobians) per warm-started fit (>= 1)."""
    first_nfev: int = 10
    """Iterations per hypothesis of a cold fit (no usable previous fit) (>= 1)."""
    max_rms_px: float = 0.5
    """[px] a fit whose rms silhouette residual exceeds this is rejected (good fits on
    clean silhouettes reach 0.1-0.2 px; wrong local minima 0.3-2 px)."""
    seed_rms_px: float = 2.0
    """[px] a rejected fit up to this rms still warm-starts the next frame (it is not
    output)."""
    restart_rms_px: float = 0.6
    """[px] a warm-started fit worse than this is retried from the generic postures (as
    without a previous fit) and the better fit kept."""
    search_rms_px: float = 0.2
    """[px] a warm fit worse than this tries, finger by finger, a grid of flexion (and
    for the thumb abduction) values with the rest of the hand kept, one batched
    evaluation; the better variants are combined and refined."""
    search_margin: float = 0.02
    """A variant in that search of a finger no contour point of either view belongs to
    (hidden behind a held object) wins only where its cost is below the fit's by more
    than this fraction of the fit's cost: such a finger leaves the cost nearly flat (a
    hidden little finger flipped straight for a gain of 0.04 out of 6.31) (in [0, 1))."""
    polish_rms_px: float = 1.0
    """[px] a cold fit runs the finger search only up to this rms."""
    restart_from_prior: bool = True
    """A warm fit worse than ``restart_rms_px`` is first retried from its prior's centre
    (the last fit, `fit`'s ``prior``: the prediction's velocity may be the miss, as where
    the hand stops or turns), the better kept; the cold retry follows only where that
    fit is not accepted (``max_rms_px``)."""
    warm_start_pick: bool = True
    """A warm fit starts from whichever of the prediction and its prior's centre (the
    last fit) has the lower starting silhouette cost (one compiled batch of two); the
    retry from the prior (``restart_from_prior``) then starts from the other one. A
    prediction that overshot a stop or a turn costs a whole retry ladder otherwise."""
    restart_stop_rms_px: float = 0.5
    """[px] the cold retry of a warm fit (``restart_rms_px``) refines its ranked starts
    in turn and stops at the first within this; the best refined start is polished only
    when it is better than the warm fit (else the warm fit stands); 0: every start is
    refined (>= 0)."""

    def __post_init__(self) -> None:
        _require(self.max_nfev >= 1, "max_nfev", ">= 1", self.max_nfev)
        _require(self.first_nfev >= 1, "first_nfev", ">= 1", self.first_nfev)
        _require(self.max_rms_px > 0.0, "max_rms_px", "> 0", self.max_rms_px)
        _require(self.seed_rms_px > 0.0, "seed_rms_px", "> 0", self.seed_rms_px)
        margin = self.search_margin
        _require(0.0 <= margin < 1.0, "search_margin", "in [0, 1)", margin)
        stop = self.restart_stop_rms_px
        _require(stop >= 0.0, "restart_stop_rms_px", ">= 0", stop)


@dataclass(frozen=True)
class ColdSearchConfig:
    """The cold search: generic postures at many wrist poses, spread over frames."""

    cold_wait: int = 5
    """Frames to wait after a rejected cold fit before trying cold again (a cold fit
    costs ``(cold_keep + 2) * first_nfev`` iterations)."""
    cold_keep: int = 4
    """A cold fit refines this many of its starts (those of lowest starting cost), which
    bounds its cost (>= 1)."""
    cold_per_frame: int = 4
    """Starts refined per frame by a cold search spread over frames
    (`SilhouetteFitter.fit_starts`), and by the cold retry of a failed warm fit
    (>= 1)."""
    cold_rounds: int = 8
    """Frames a spread cold search goes on (down the ranking of its starts) before it
    waits ``cold_wait`` frames (>= 1)."""
    cold_retry: int = 10
    """Frames after which a start the spread cold search refined without success may be
    refined again (the tracker's search; the hand has moved) (>= 1)."""
    hold: float = 2.0
    """[s] the tracker keeps the last accepted fit this long as a cold start (its pose,
    and its angles at the palm estimate) after the fit is lost."""
    cold_turn: float = 0.5
    """[rad] the tracker's cold starts include the palm estimate turned by this about
    each of its axes."""
    cold_rolls: int = 12
    """The tracker's cold starts from the blob turn the hand this many times (evenly)
    about the blob's long axis, both ways along it (>= 4)."""
    cold_recentre: float = 0.03
    """[m] a palm estimate whose hand centre lies further than this from the
    triangulated blob centroids (a palm held from older frames) seeds the cold starts
    with its orientation only, moved to the blob (> 0)."""
    screen_stride: int = 3
    """Candidates (cold starts, finger grid values) are ranked on every
    ``screen_stride``-th contour point (cheaper; refinement uses all)."""
    cold_screen: int = 48
    """A step of the spread cold search (`SilhouetteFitter.fit_starts`) runs
    ``screen_nfev`` iterations from this many of its starts of lowest starting cost and
    refines the ``cold_per_frame`` lowest after them (the starting cost ranks the few
    starts that converge poorly, a few iterations well); 0: the starting cost alone
    picks them (>= 0)."""
    screen_nfev: int = 3
    """Iterations per start of the cold search's screen (``cold_screen``) (>= 1)."""
    cold_stop_rms_px: float = 0.2
    """[px] a step of the spread cold search refines its ranked starts in turn and
    stops at the first whose rms after refinement is within this and whose polished
    fit is accepted (``max_rms_px``); 0: every ranked start is refined and the best
    polished (>= 0)."""
    cold_hopeless_px: float = 3.5
    """[px] a step of the spread cold search whose best screened start's rms exceeds
    this refines none and returns no fit (the starts come near no hand: one hidden,
    merged with the other or gone); its ranked starts count as tried (0: off; >= 0)."""

    def __post_init__(self) -> None:
        _require(self.cold_screen >= 0, "cold_screen", ">= 0", self.cold_screen)
        _require(self.cold_hopeless_px >= 0.0, "cold_hopeless_px", ">= 0", self.cold_hopeless_px)
        _require(self.screen_nfev >= 1, "screen_nfev", ">= 1", self.screen_nfev)
        _require(self.cold_stop_rms_px >= 0.0, "cold_stop_rms_px", ">= 0", self.cold_stop_rms_px)
        _require(self.cold_rolls >= 4, "cold_rolls", ">= 4", self.cold_rolls)
        _require(self.cold_retry >= 1, "cold_retry", ">= 1", self.cold_retry)
        _require(self.cold_recentre > 0.0, "cold_recentre", "> 0", self.cold_recentre)
        _require(self.cold_keep >= 1, "cold_keep", ">= 1", self.cold_keep)
        _require(self.cold_per_frame >= 1, "cold_per_frame", ">= 1", self.cold_per_frame)
        _require(self.cold_rounds >= 1, "cold_rounds", ">= 1", self.cold_rounds)


@dataclass(frozen=True)
class PartialFitConfig:
    """When a fit rejected on its rms still counts, for a hand partly hidden by an
    object (`SilhouetteFitter.partial`)."""

    partial_rms_px: float = 1.0
    """[px] a fit rejected on ``max_rms_px`` but within this rms may still count as a
    partial fit: a hand partly hidden by an object, whose palm fits and some fingers do
    not (0: never; >= 0)."""
    partial_palm_rms_px: float = 0.7
    """[px] a partial fit's palm contour residuals must be within this rms in both
    views (> 0)."""
    partial_depth: float = 0.001
    """[m] the median distance of the triangulated contour points to the fitted model's
    surface must be within this (a mirrored or turned hand can fit the outlines about
    as well, not their depth) (> 0)."""
    part_rms_px: float = 0.5
    """[px] a partial fit's finger counts as fitted when at least ``part_points``
    contour points of each view are nearest to it and their rms is within this (> 0)."""
    part_points: int = 3
    """See ``part_rms_px`` (>= 1)."""

    def __post_init__(self) -> None:
        _require(self.partial_rms_px >= 0.0, "partial_rms_px", ">= 0", self.partial_rms_px)
        _require(
            self.partial_palm_rms_px > 0.0, "partial_palm_rms_px", "> 0", self.partial_palm_rms_px
        )
        _require(self.partial_depth > 0.0, "partial_depth", "> 0", self.partial_depth)
        _require(self.part_rms_px > 0.0, "part_rms_px", "> 0", self.part_rms_px)
        _require(self.part_points >= 1, "part_points", ">= 1", self.part_points)


@dataclass(frozen=True)
class TipEvidenceConfig:
    """When a fitted tip counts as seen, and how the tracker anchors and reports tips."""

    support_px: float = 1.0
    """[px] a fitted tip next to an object counts as seen only where it forms the hand's
    outline: ``support_points`` outline points within this of it in both views
    (`SilhouetteFitter.tip_evidence`) (> 0)."""
    support_points: int = 2
    """See ``support_px`` (>= 1)."""
    support_depth: float = 0.003
    """[m] and the triangulated contour near the tip within this of its surface (> 0)."""
    support_end: float = 0.6
    """A fitted tip lies on a hand mask when its tip sphere's centre does, or the point
    this fraction of its radius from the centre toward the tip's end (a fingertip beyond
    an object showing only its end) (0: the centre alone; in [0, 1])."""
    support_near: float = 8.0
    """"Next to an object": an occluder pixel within this many tip radii (about a
    finger's length) of the tip in either view (farther tips need only lie on the hand
    masks) (>= 0)."""
    anchor_gate: float = 0.003
    """[m] a warm-started fit takes a measured tip as an anchor only within this of the
    predicted tip (a contour tip on a knuckle is left out) (> 0)."""
    cross_tol: float = 0.005
    """[m] the tracker reports neither tip of two neighbouring fingers whose fitted tips
    lie across each other by more than this along the palm's width (the other order
    than their knuckles: fingers do not cross), and warm-starts them from zero
    abduction (>= 0)."""
    cross_outline: bool = True
    """Of two crossed fingers (``cross_tol``), the tracker still reports the one whose
    tip the images show (`SilhouetteFitter.tip_evidence`) with more than twice as many
    outline points on its distal capsule (the fewer of the two views) as the other's:
    the finger in front, forming the outline (random poses: 0.0-0.8 mm off, while its
    hidden neighbour was 11-38 mm off)."""
    overlap_tips: float = 1.05
    """The tracker does not report, of two fitted tips whose tip spheres' centres lie
    closer than this multiple of the sum of their radii (touching or fitted into each
    other, e.g. the thumb through a held cylinder onto the index tip beyond it), the
    one whose distal capsule has less than half as many contour points on it as the
    other's (fingertips touching in a pinch each form their own outline) when a joint
    of its finger lies off a hand mask (fitted through an object; a finger touching
    another in front of it lies on the masks); 0: off (in [0, 2])."""
    report_outlined: bool = True
    """The tracker reports a fitted tip on both hand masks that the occluder test
    (``support_near``, ``support_px``) withholds when its whole finger lies on the
    outline in both views (``part_points``, ``part_rms_px``), with
    `MODEL_OUTLINED_CONFIDENCE`: in clutter, non-background colours near a tip count as
    an object, and the test withheld tips the fit places within 2 mm (median;
    bench_vs_mediapipe --why). A tip off a hand mask stays withheld."""
    blind_synergy: bool = True
    """The tracker predicts a hidden finger (index..little) that no contour point belongs
    to in either view (its pose is not observed at all, e.g. behind a held cylinder)
    from its nearest fingers seen in that frame: zero abduction (fingers close together
    in a grasp) and their joint proportions, curled until its tip lies at their tips'
    depth in front of the palm (tips on one held object), not with the fit's
    unconstrained angles; the fit itself
    warm-starts the next frame, but where the predicted tip lies on both hand masks and
    on a part cut off by the object in one view (a fingertip beyond the object that the
    fit's finger misses; a finger curled in front of the palm lies on no part) the
    prediction's angles do."""

    def __post_init__(self) -> None:
        _require(self.support_px > 0.0, "support_px", "> 0", self.support_px)
        _require(self.support_points >= 1, "support_points", ">= 1", self.support_points)
        _require(self.support_depth > 0.0, "support_depth", "> 0", self.support_depth)
        _require(self.support_near >= 0.0, "support_near", ">= 0", self.support_near)
        _require(0.0 <= self.support_end <= 1.0, "support_end", "in [0, 1]", self.support_end)
        _require(self.anchor_gate > 0.0, "anchor_gate", "> 0", self.anchor_gate)
        _require(self.cross_tol >= 0.0, "cross_tol", ">= 0", self.cross_tol)
        _require(0.0 <= self.overlap_tips <= 2.0, "overlap_tips", "in [0, 2]", self.overlap_tips)
        _require(
            isinstance(self.cross_outline, bool), "cross_outline", "a bool", self.cross_outline
        )
        _require(
            isinstance(self.blind_synergy, bool), "blind_synergy", "a bool", self.blind_synergy
        )
        _require(
            isinstance(self.report_outlined, bool),
            "report_outlined",
            "a bool",
            self.report_outlined,
        )


_PARTS = (ResidualConfig, SolverConfig, ColdSearchConfig, PartialFitConfig, TipEvidenceConfig)


@dataclass(frozen=True)
class ModelFitConfig(
    TipEvidenceConfig, PartialFitConfig, ColdSearchConfig, SolverConfig, ResidualConfig
):
    """Settings of the silhouette fit: every field of the five part configs (see each
    for its fields), validated by each part."""

    def __post_init__(self) -> None:
        for part in _PARTS:
            part.__post_init__(self)


__all__ = [
    "ColdSearchConfig",
    "ModelFitConfig",
    "PartialFitConfig",
    "ResidualConfig",
    "SolverConfig",
    "TipEvidenceConfig",
]
