"""`BimanualConfig`: the settings of the two-hand tracker (`handbridge.vision.bimanual`).

Units: metres, seconds, frames, as each field says.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from handbridge.errors import ConfigError
from handbridge.vision.cold_pause import ColdPauseConfig
from handbridge.vision.hand_assignment import AssignmentConfig
from handbridge.vision.tracker_config import TrackerConfig


def check_hands(hands: object) -> int:
    """``hands`` as an int, 1 or 2.

    Raises:
        ConfigError: naming the bad value and the valid ones.
    """
    if isinstance(hands, bool) or not isinstance(hands, int | np.integer) or hands not in (1, 2):
        raise ConfigError(f"hands {hands!r} not supported; valid: 1, 2")
    return int(hands)


@dataclass(frozen=True)
class BimanualConfig:
    """Settings of the two-hand tracker."""

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    """Each hand's tracker settings (its ``side`` is the hand's own: hand 0 left, hand 1
    right; ``hand_length`` applies to both unless models are given)."""
    assignment: AssignmentConfig = field(default_factory=AssignmentConfig)
    """The hands' identities (gates, hold, layout)."""
    merge_growth: float = 1.15
    """A blob holding both hands' predicted centres is split only when it is at least this
    multiple of the larger hand's last own blob area (else one hand hides the other: the
    blob is the front hand's)."""
    occlusion_radius: float = 1.0
    """A tip of the hand behind within this many tip radii of the front hand's mask in an
    image is not seen."""
    side_window: float = 1.0
    """[s] A track this young whose side came from its place alone moves to the other slot
    when a second hand appears on its side."""
    side_frames: int = 4
    """Frames of a new track measured with both sides' models (or the detector's
    handedness) before its side is decided (`side_test`); 0: by place alone."""
    side_floor_px: float = 0.09
    """[px] The least rms a model fit reaches on a hand's silhouettes: a side test's
    frame whose own fit is accepted below this over the test's ratio (0.6: 0.15 px) runs
    no spare fit (no mirror fit could beat it) and counts as one the spare was rejected
    on (`side_test`); 0: the spare always fits. On the tuning renders (seeds 61-62, 400
    frames) no accepted fit of 1104 went below 0.094 px."""
    side_mirror_px: float = 0.33
    """[px] A side test's frame whose own fit is accepted below this runs no spare fit
    either and counts as one the spare was rejected on (`side_test`): a mirror model
    fits a hand worse (on the tuning renders, seeds 61-65, the other side's model was
    accepted on a hand at 0.36 px at best, while the own side's fits ran 0.10-0.47 px),
    so an own fit this close names its side; 0: never. 0.25 -> 0.33 on 105 tuning
    cases (seeds 11-13, 41-43, 51-53, 61-66, 71-76, all sequences): spare cold steps
    170 -> 153, every found frame, swap and tip the same."""
    side_by_elimination: bool = True
    """A new track beside a hand whose side is settled and whose identity was kept since
    its last accepted fit (apart from any other hand since) takes its slot's side
    without a side test (no spare fits, reported from its first fitted frame): two
    hands, one known; False: every new track is tested."""
    test_unkept: bool = True
    """A side test that finds its hand of the other side, beside a tracked hand whose
    identity was not kept since an accepted fit (`_keep_identities`: it may hold the
    first hand's side, e.g. both slots holding each other's hand after a crossing),
    starts that hand's test and waits for its verdict (both the other side: they swap;
    else the conflict); False: a conflict at once, until the retest (``side_retest``)."""
    min_separation: float = 0.06
    """[m] Two hands' palms nearer each other than this are two fits of one hand: the one
    that jumped from its prediction is not found."""
    unconfirmed_apart: float = 0.15
    """[m] A palm the model fit did not confirm is still reported when the other hand's fit
    was accepted, both hands' blobs are their own and the palms lie at least this far
    apart (inf: never reported)."""
    side_retest: int = 8
    """[frames] Both hands measured on their blobs this many frames in a row without an
    accepted model fit (or one, with the sides in conflict): both hands' side tests run
    again; 0: never."""
    anchor_reach: float = 0.6
    """[hand lengths] A hand's anchor (its blobs' centre from its fitted wrist) is
    relearnt, not kept, when an accepted model fit on blobs of this hand alone puts its
    wrist within this many hand lengths of their centre and that centre lies within the
    track's jump limit of its prediction (an anchor learnt from a candidate triangulated
    too near or too far rejects every right fit otherwise); 0: never relearnt."""
    barren_frames: int = 4
    """[frames] A hand measured this many frames in a row on its blobs without its
    tracker finding a hand there is not kept on a blob pair too small for a hand at its
    depth (``assignment.start_size``: a pairing of one hand's blob with the other's, or
    of two fragments): its track is dropped at once, so that the hands' own blobs may
    start their tracks; 0: never."""
    cold_pause: ColdPauseConfig | None = field(default_factory=ColdPauseConfig)
    """A lost hand's cold search waits after a far miss while its blobs stay put
    (`cold_pause`); None: never."""
    spare_pause: bool = True
    """A side test's spare (the other side's model, `side_test`) waits likewise after its
    own cold step's far miss while the blobs stay put (a frame it waits costs the test's
    ``miss_cost``, as a rejected fit); False (or ``cold_pause`` None): it searches on."""
    share_misses: int = 2
    """[steps] A lost hand whose last this many cold search steps missed on its share of
    a blob merged with the other hand (its blobs not its own in both views), beside
    that hand's accepted fit, waits while it stays on such a share beside that fit
    (its blobs its own again, a new track or an accepted fit: it searches again);
    0: never."""
    share_rms_px: float = 1.3
    """[px] A tracked hand's warm fit on its share of a blob merged with the other hand
    (its blobs not its own in a view, the other hand's blobs found) is accepted up to
    this rms, above the 0.5 px that accepts a fit: the split's cut through the merged
    blob is not the hand's outline (crossing 74: the front hand's share in the right
    image held 775-960 px of the other hand, its warm fits 0.61-1.27 px on frames 8-11,
    then its cold steps on the share missed); 0: the usual bound."""
    group_per_hand: bool = True
    """Each skin part cut off a hand by an object joins the nearest hand blob that
    reaches it (`part_groups`), not the largest: two hands holding one bar keep their
    own fingers below it (False: the one-hand tracker's greedy grouping)."""

    def __post_init__(self) -> None:
        if self.merge_growth < 1.0:
            raise ConfigError(f"merge_growth must be >= 1, got {self.merge_growth}")
        if self.occlusion_radius < 0.0:
            raise ConfigError(f"occlusion_radius must be >= 0, got {self.occlusion_radius}")
        if self.side_frames < 0:
            raise ConfigError(f"side_frames must be >= 0, got {self.side_frames}")
        if not self.side_floor_px >= 0.0:
            raise ConfigError(f"side_floor_px must be >= 0, got {self.side_floor_px}")
        if not self.side_mirror_px >= 0.0:
            raise ConfigError(f"side_mirror_px must be >= 0 [px], got {self.side_mirror_px}")
        if not self.anchor_reach >= 0.0:
            raise ConfigError(f"anchor_reach must be >= 0 [hand lengths], got {self.anchor_reach}")
        if not self.share_rms_px >= 0.0:
            raise ConfigError(f"share_rms_px must be >= 0 [px], got {self.share_rms_px}")
        if self.share_misses < 0:
            raise ConfigError(f"share_misses must be >= 0 [steps], got {self.share_misses}")
        if self.min_separation < 0.0:
            raise ConfigError(f"min_separation must be >= 0, got {self.min_separation}")
        if not self.unconfirmed_apart >= 0.0:
            raise ConfigError(f"unconfirmed_apart must be >= 0, got {self.unconfirmed_apart}")
        if self.side_retest < 0:
            raise ConfigError(f"side_retest must be >= 0, got {self.side_retest}")
        if self.barren_frames < 0:
            raise ConfigError(f"barren_frames must be >= 0, got {self.barren_frames}")
        if self.side_window < 0.0:
            raise ConfigError(f"side_window must be >= 0, got {self.side_window}")


__all__ = ["BimanualConfig", "check_hands"]
