"""`TrackerConfig`: the settings of the whole tracker (`HandTracker`), with the settings
of each stage it composes (skin, fingertips, blob tracking, filters, palm, model fit)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from handbridge.errors import ConfigError, choices
from handbridge.hand.joints import Side
from handbridge.methods import MATCH_METHODS, MatchMethod
from handbridge.vision.filters import FilterConfig
from handbridge.vision.fingertips import FingertipConfig
from handbridge.vision.hand_region import HandRegionConfig
from handbridge.vision.hand_size import HandSizeConfig
from handbridge.vision.model_fit import ModelFitConfig
from handbridge.vision.one_view import OneViewConfig
from handbridge.vision.palm import PalmConfig
from handbridge.vision.skin import SkinConfig
from handbridge.vision.sliver_tips import SliverTipConfig
from handbridge.vision.tip_edges import TipEdgeConfig
from handbridge.vision.tracking import TrackingConfig


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of the whole tracker."""

    method: MatchMethod = "dtw"
    """Stereo contour matching, "dtw" or "icp"."""
    side: Side = "right"
    """Handedness of the tracked hand, "right" or "left"."""
    hand_length: float = 0.18
    """[m] of the tracked hand (scales the hand model and the geometry)."""
    contour_points: int = 320
    """Samples of each hand contour (matched with DTW/ICP)."""
    min_hand_area: float = 1500.0
    """Smallest hand blob [px^2, full resolution]."""
    roi_margin: int = 12
    """[px] added around the hand blob for the full-resolution pass."""
    border_margin: int = 3
    """[px]; tips closer to the border are not trusted."""
    max_skew: float = 0.02
    """[s] larger left/right capture time differences count as a missing frame."""
    filter_tips: bool = True
    """Run the 3D Kalman filter on tips and palm."""
    adapt: bool = True
    """Online skin adaptation."""
    tip_link_tolerance: int = 12
    """[contour samples] between a left tip's matched right point and a right tip, to call them
    the same tip."""
    coarse_identities: bool = False
    """Name fingertips from the coarse (contour principal axes) frame when no five-tip frame has
    started the identities yet."""
    palm_refine: bool = False
    """Re-estimate the palm once with the tip-line tilt of its own IK pose, when the fingers are
    flexed (mean MCP/PIP flexion of index..little above ``palm_refine_flexion`` [rad]); an open
    hand keeps the neutral tip line."""
    palm_refine_flexion: float = 0.25
    """[rad] mean MCP/PIP flexion of index..little above which ``palm_refine`` acts."""
    detect_scale: int = 4
    """Hand blobs are detected in images downsampled by this factor."""
    adapt_every: int = 3
    """The skin model adapts on every n-th frame."""
    max_tip_jump: float = 0.03
    """[m] a tip measured further from its prediction is not identified by prediction; only
    predictions of tips measured within the filter's ``max_gap`` name candidates (an older one is
    re-acquired from a five-tip frame)."""
    group_parts: float = 1.0
    """Skin parts of one hand cut off by an object (fingers beyond a held cylinder, a wrist below
    a box) join the hand blob's silhouette for the model fit (its region grows to hold them) when
    their boxes are within this multiple of the blob box's longer side and the pixels between
    them are mostly neither skin nor a background colour; the tracked contour, its tips and the
    palm rim use the hand blob alone. 0: off."""
    merge_parts: float = 0.3
    """Parts whose area is at least this fraction of the hand blob's (a hand cut into comparable
    pieces, e.g. behind a box) also merge with it into one blob for tracking and stereo
    association (the union's moments)."""
    part_area: float = 0.02
    """Smallest part joined to a hand, as a fraction of ``min_hand_area`` (a fingertip
    showing beyond a held cylinder can be a 30-60 px^2 sliver). A part the detect-scale
    grouping did not find (its box beside the blob's, e.g. a fingertip below the object)
    still joins where an object (neither skin nor a background colour) borders it."""
    sliver_area: float = 0.008
    """Smallest skin component below ``part_area`` joined to a hand, as a fraction of
    ``min_hand_area`` (12 px^2 at the default), only where an object borders it: a
    fingertip showing 2-4 px beyond an object's edge in one view (15-30 px^2; it left
    that view's fit silhouette without the tip and the tip withheld as off the mask, or
    fitted 5-10 mm off). Up to ``part_area``; 0: no slivers."""
    sliver_tips: SliverTipConfig = field(default_factory=SliverTipConfig)
    """A fingertip the fit withholds that shows in one view only as a sliver beyond an
    object: measured at the sliver's far end (`handbridge.vision.sliver_tips`)."""
    one_view: OneViewConfig = field(default_factory=OneViewConfig)
    """A fitted tip the occluder test withholds that forms the outline in one view:
    reported (`handbridge.vision.one_view`)."""
    tip_edges: TipEdgeConfig = field(default_factory=TipEdgeConfig)
    """A fitted tip the occluder test withholds whose outline's edges the images show in
    both views: reported (`handbridge.vision.tip_edges`)."""
    skin: SkinConfig = field(default_factory=SkinConfig)
    """Settings of the skin classifier (`handbridge.vision.skin`)."""
    fingertips: FingertipConfig = field(default_factory=FingertipConfig)
    """Settings of the contour fingertip detector (`handbridge.vision.fingertips`)."""
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    """Settings of the blob tracker (`handbridge.vision.tracking`)."""
    filters: FilterConfig = field(default_factory=FilterConfig)
    """Noise levels of the 3D filters on tips and palm (`handbridge.vision.filters`)."""
    palm: PalmConfig = field(default_factory=PalmConfig)
    """Hand geometry used by the palm estimator (`handbridge.vision.palm`)."""
    model_fit: bool = True
    """Fit (on by default) the capsule hand model to both silhouettes
    (`handbridge.vision.model_fit`, compiled, warm-started from a constant-velocity prediction of
    the last fits; about a millisecond a frame) and take tips and palm from it as
    ``model_fit_mode`` says, with confidence `MODEL_FIT_CONFIDENCE`; a fitted tip not supported
    by both hand masks (hidden by an object), or beside an object not forming the hand's outline
    (`SilhouetteFitter.tip_evidence`), and not measured keeps the fit's predicted value, flagged
    not seen (``tips_seen`` False, `MODEL_HIDDEN_CONFIDENCE`); timing key ``"model_fit"``. False:
    the contour-curvature tracker alone."""
    model_fit_mode: Literal["fill", "palm", "replace"] = "replace"
    """With ``model_fit``: "replace" (default: fit every frame, measured tips as anchors; all
    supported tips and the palm from the fit), "fill" (fit only when a tip is unmeasured or the
    palm unreliable; fill those), "palm" (as "fill", and an accepted fit also replaces a measured
    palm)."""
    fit: ModelFitConfig = field(default_factory=ModelFitConfig)
    """Settings of the capsule model fit (`handbridge.vision.model_fit`), with ``model_fit``."""
    estimate_size: bool = False
    """Measure the hand's length online from the model fit (`handbridge.vision.hand_size`,
    settings ``size``) starting from ``hand_length`` (or the given model's), and track with the
    hand model rescaled to it when the estimate moves (with hysteresis); timing key
    ``"hand_size"``. Needs ``model_fit``."""
    size: HandSizeConfig = field(default_factory=HandSizeConfig)
    """Settings of the online size estimate."""
    gate: HandRegionConfig | None = field(default_factory=HandRegionConfig)
    """With a keypoint detector fused (on by default): skin counts only in the hand's region of
    each view (`handbridge.vision.hand_region`: the detector's last keypoints, else the tracked
    hand's projection; dilated, cut at the wrist), so the forearm and skin-coloured surroundings
    leave the hand's blob. None: off. No effect without a detector."""

    def __post_init__(self) -> None:
        if self.method not in MATCH_METHODS:
            raise ConfigError(
                f"tracker method {self.method!r} unknown; valid: {choices(MATCH_METHODS)}"
            )
        if self.side not in ("right", "left"):
            raise ConfigError(f"tracker side {self.side!r} unknown; valid: 'left', 'right'")
        if not 0.1 <= self.hand_length <= 0.3:
            raise ConfigError(f"hand_length {self.hand_length} m out of range 0.1..0.3")
        if self.estimate_size and not self.model_fit:
            raise ConfigError("estimate_size needs model_fit (the size is measured by the fit)")
        if not 64 <= self.contour_points <= 4000:
            raise ConfigError(f"contour_points must be in 64..4000, got {self.contour_points}")
        if self.model_fit_mode not in ("fill", "palm", "replace"):
            raise ConfigError(
                f"model_fit_mode {self.model_fit_mode!r} unknown; valid: 'fill', 'palm', 'replace'"
            )
        if self.detect_scale not in (1, 2, 4) or self.adapt_every < 1:
            raise ConfigError(
                f"detect_scale must be 1, 2 or 4 and adapt_every >= 1, got "
                f"{self.detect_scale}, {self.adapt_every}"
            )
        if self.group_parts < 0.0 or not 0.0 < self.part_area <= 1.0 or self.merge_parts < 0.0:
            raise ConfigError(
                f"group_parts >= 0, part_area in (0, 1] and merge_parts >= 0 needed, got "
                f"{self.group_parts}, {self.part_area}, {self.merge_parts}"
            )
        if not 0.0 <= self.sliver_area <= self.part_area:
            raise ConfigError(
                f"sliver_area must be in [0, part_area = {self.part_area}], got {self.sliver_area}"
            )
        if self.min_hand_area <= 0 or self.roi_margin < 0 or self.border_margin < 0:
            raise ConfigError("min_hand_area > 0, roi_margin >= 0, border_margin >= 0 needed")


__all__ = ["TrackerConfig"]
