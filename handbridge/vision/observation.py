"""`HandObservation` (and `BimanualObservation`, both hands): what perception measured of a
hand in one stereo pair.

All 3D values are in the left camera frame (OpenCV axes: x right, y down, z forward) in
metres; all 2D values are pixels in OpenCV's integer-pixel-centre convention.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import VisionError
from handbridge.hand.joints import HAND_SIDES, SIDES, Side
from handbridge.readonly import frozen_array
from handbridge.serial import array_from_record, array_to_record, reading_record

#: A flag an observation may carry (why it is degraded or empty).
ObservationFlag = Literal[
    "no_hand",  # no hand found in one or both images
    "two_hands",  # more than one hand-sized blob: the tracked one is kept, or none
    "leaving_view",  # the hand touches the image border: tips there are not trusted
    "missing_frame",  # one camera's image is missing (or too late): nothing measured
    "predicted",  # some values are Kalman predictions, not measurements
    "palm_unreliable",  # the palm orientation could not be measured this frame
    "new_track",  # the track started this frame
    "model_fitted",  # some tips or the palm come from the silhouette model fit
    "model_partial",  # ... from a partial fit (a hand partly hidden by an object)
    "detected",  # the keypoint detector ran this frame and found the hand in both views
    "held",  # two hands: this hand was not found; its identity is held for a while
    "hands_merged",  # two hands: they share a skin blob in an image, which was split
    "hand_occluded",  # two hands: some tips lie behind the other hand (not seen)
    "side_conflict",  # two hands: the evidence calls both hands the same side
    "side_pending",  # two hands: a new track whose side is still tested (not reported)
]
#: Every `ObservationFlag`, in that order.
FLAGS: tuple[ObservationFlag, ...] = get_args(ObservationFlag)

#: Where a tip's value comes from: measured on the contour, from the silhouette model
#: fit, from the keypoint detector (triangulated, or the fit anchored to it), a
#: prediction (Kalman or the fit's value for a tip the images do not show), or nothing.
TIP_SOURCES: tuple[str, ...] = ("contour", "fit", "detector", "predicted", "none")
#: The sources of a tip measured this frame (reported, not predicted).
MEASURED_SOURCES: tuple[str, ...] = ("contour", "fit", "detector")


def default_sources(tips: np.ndarray, seen: np.ndarray) -> tuple[str, ...]:
    """Sources for code that does not say: seen -> contour, finite -> predicted, else none."""
    finite = np.isfinite(tips).all(axis=1)
    return tuple(
        "contour" if s else ("predicted" if f else "none")
        for s, f in zip(seen, finite, strict=True)
    )


def _f64(a: ArrayLike, shape: tuple[int, ...], name: str) -> np.ndarray:
    return frozen_array(a, shape, f"HandObservation.{name}", VisionError)


@dataclass(frozen=True, eq=False)
class ViewData:
    """Per-image 2D measurements of one view, for overlays and diagnostics.

    Attributes:
        contour: (N, 2) [px] the hand contour (counter-clockwise in the image), maybe empty.
        tips: (5, 2) [px] fingertip centres in FINGERS order (NaN where not seen).
        tips_seen: (5,) bool.
        ellipse: (5,) centre u, v [px], semi-axes a >= b [px], angle [rad] of the major
            axis from +u toward +v; NaN when there is no hand.
    """

    contour: np.ndarray
    tips: np.ndarray
    tips_seen: np.ndarray
    ellipse: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.contour, dtype=np.float64).reshape(-1, 2)
        c.setflags(write=False)
        object.__setattr__(self, "contour", c)
        object.__setattr__(self, "tips", _f64(self.tips, (5, 2), "views.tips"))
        seen = np.array(self.tips_seen, dtype=bool).reshape(5)
        seen.setflags(write=False)
        object.__setattr__(self, "tips_seen", seen)
        object.__setattr__(self, "ellipse", _f64(self.ellipse, (5,), "views.ellipse"))

    @classmethod
    def empty(cls) -> ViewData:
        """A view with nothing measured."""
        return cls(np.zeros((0, 2)), np.full((5, 2), np.nan), np.zeros(5, bool), np.full(5, np.nan))

    def to_record(self) -> dict[str, Any]:
        """JSON-able dict (lossless)."""
        return {
            "contour": array_to_record(self.contour),
            "tips": array_to_record(self.tips),
            "tips_seen": array_to_record(self.tips_seen),
            "ellipse": array_to_record(self.ellipse),
        }

    @classmethod
    def from_record(cls, d: dict[str, Any]) -> ViewData:
        """Inverse of `to_record`."""
        with reading_record("ViewData"):
            return cls(
                *(array_from_record(d[k]) for k in ("contour", "tips", "tips_seen", "ellipse"))
            )


@dataclass(frozen=True, eq=False)
class HandObservation:
    """One hand as measured in one stereo pair.

    Attributes:
        index: frame index of the source.
        timestamp: time of the pair [s].
        has_hand: whether a hand was measured (or predicted through a short gap).
        track_id: stable id of the hand track (-1 when there is no hand).
        side: "right" or "left" (the tracker's configured or estimated handedness).
        tips: (5, 3) [m] fingertip keypoints in the left camera frame, FINGERS order
            (thumb, index, middle, ring, little); a tip not seen this frame holds its
            Kalman prediction (NaN if it was never seen).
        tips_seen: (5,) bool, tip measured in both images this frame by the contour or
            the silhouette model fit (a tip whose value comes from the keypoint detector
            stays False: its source says ``"detector"``).
        tips_confidence: (5,) in [0, 1].
        palm_pose: (4, 4) hand_to_left-camera transform (the hand frame of `HandPose`),
            NaN when there is no hand.
        palm_confidence: in [0, 1]; 0 when the palm orientation is only predicted.
        contour3d: (M, 3) [m] triangulated contour points (may be empty).
        views: (left, right) per-image 2D data.
        flags: tuple of names from `FLAGS`.
        timings: stage name -> seconds spent this frame [s].
        tips_source: per tip, one of `TIP_SOURCES` (derived from ``tips_seen`` when not
            given: ``contour`` for a seen tip, ``predicted`` for another finite one).
    """

    index: int
    timestamp: float
    has_hand: bool
    track_id: int
    side: Side
    tips: np.ndarray
    tips_seen: np.ndarray
    tips_confidence: np.ndarray
    palm_pose: np.ndarray
    palm_confidence: float = 0.0
    contour3d: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    views: tuple[ViewData, ViewData] = field(
        default_factory=lambda: (ViewData.empty(), ViewData.empty())
    )
    flags: tuple[str, ...] = ()
    timings: dict[str, float] = field(default_factory=dict)
    tips_source: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise VisionError(f"HandObservation.side {self.side!r} invalid; valid: 'left', 'right'")
        bad = [f for f in self.flags if f not in FLAGS]
        if bad:
            raise VisionError(f"unknown observation flag(s) {bad}; valid: {', '.join(FLAGS)}")
        object.__setattr__(self, "index", int(self.index))
        object.__setattr__(self, "timestamp", float(self.timestamp))
        object.__setattr__(self, "has_hand", bool(self.has_hand))
        object.__setattr__(self, "track_id", int(self.track_id))
        object.__setattr__(self, "tips", _f64(self.tips, (5, 3), "tips"))
        seen = np.array(self.tips_seen, dtype=bool)
        if seen.shape != (5,):
            raise VisionError(f"HandObservation.tips_seen must have shape (5,), got {seen.shape}")
        seen.setflags(write=False)
        object.__setattr__(self, "tips_seen", seen)
        object.__setattr__(
            self, "tips_confidence", _f64(self.tips_confidence, (5,), "tips_confidence")
        )
        object.__setattr__(self, "palm_pose", _f64(self.palm_pose, (4, 4), "palm_pose"))
        object.__setattr__(self, "palm_confidence", float(self.palm_confidence))
        c3 = np.array(self.contour3d, dtype=np.float64).reshape(-1, 3)
        c3.setflags(write=False)
        object.__setattr__(self, "contour3d", c3)
        if len(self.views) != 2:
            raise VisionError(f"HandObservation.views must be (left, right), got {len(self.views)}")
        object.__setattr__(self, "views", tuple(self.views))
        object.__setattr__(self, "flags", tuple(self.flags))
        object.__setattr__(self, "timings", {str(k): float(v) for k, v in self.timings.items()})
        src = tuple(self.tips_source) or default_sources(self.tips, self.tips_seen)
        bad_src = [x for x in src if x not in TIP_SOURCES]
        if len(src) != 5 or bad_src:
            raise VisionError(
                f"HandObservation.tips_source must be 5 of {', '.join(TIP_SOURCES)}; got {src}"
            )
        object.__setattr__(self, "tips_source", src)

    @classmethod
    def no_hand(
        cls,
        index: int,
        timestamp: float,
        side: Side = "right",
        flags: tuple[str, ...] = ("no_hand",),
        timings: dict[str, float] | None = None,
    ) -> HandObservation:
        """An observation saying that no hand was measured in this pair."""
        return cls(
            index=index,
            timestamp=timestamp,
            has_hand=False,
            track_id=-1,
            side=side,
            tips=np.full((5, 3), np.nan),
            tips_seen=np.zeros(5, bool),
            tips_confidence=np.zeros(5),
            palm_pose=np.full((4, 4), np.nan),
            flags=flags,
            timings=timings or {},
        )

    @property
    def all_tips_seen(self) -> bool:
        """True when the five tips were measured this frame."""
        return bool(self.has_hand and self.tips_seen.all())

    @property
    def palm_position(self) -> np.ndarray:
        """(3,) [m] origin of the hand frame (the wrist) in the left camera frame."""
        return self.palm_pose[:3, 3].copy()

    def to_record(self) -> dict[str, Any]:
        """JSON-able dict; `from_record` restores it bit-exactly."""
        return {
            "index": self.index,
            "timestamp": self.timestamp,
            "has_hand": self.has_hand,
            "track_id": self.track_id,
            "side": self.side,
            "tips": array_to_record(self.tips),
            "tips_seen": array_to_record(self.tips_seen),
            "tips_confidence": array_to_record(self.tips_confidence),
            "palm_pose": array_to_record(self.palm_pose),
            "palm_confidence": self.palm_confidence,
            "contour3d": array_to_record(self.contour3d),
            "views": [v.to_record() for v in self.views],
            "flags": list(self.flags),
            "timings": dict(self.timings),
            "tips_source": list(self.tips_source),
        }

    @classmethod
    def from_record(cls, d: dict[str, Any]) -> HandObservation:
        """Inverse of `to_record`.

        Raises:
            RecordingError: when a key is missing or malformed.
        """
        with reading_record("HandObservation"):
            return cls(
                index=d["index"],
                timestamp=d["timestamp"],
                has_hand=d["has_hand"],
                track_id=d["track_id"],
                side=d["side"],
                tips=array_from_record(d["tips"]),
                tips_seen=array_from_record(d["tips_seen"]),
                tips_confidence=array_from_record(d["tips_confidence"]),
                palm_pose=array_from_record(d["palm_pose"]),
                palm_confidence=d["palm_confidence"],
                contour3d=array_from_record(d["contour3d"]),
                views=(ViewData.from_record(d["views"][0]), ViewData.from_record(d["views"][1])),
                flags=tuple(d["flags"]),
                timings=d["timings"],
                tips_source=tuple(d.get("tips_source", ())),
            )


@dataclass(frozen=True, eq=False)
class BimanualObservation:
    """Both hands as measured in one stereo pair.

    Attributes:
        index: frame index of the source.
        timestamp: time of the pair [s].
        hands: (hand 0, hand 1) observations: hand 0 the user's left hand, 1 the right.
        sides: the side of each hand, ("left", "right").
        flags: frame flags (``hands_merged`` when two hands shared a blob).
        timings: stage name -> seconds spent this frame on both hands [s] (``total``).
    """

    index: int
    timestamp: float
    hands: tuple[HandObservation, HandObservation]
    sides: tuple[Side, Side] = HAND_SIDES
    flags: tuple[str, ...] = ()
    timings: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.hands) != 2 or tuple(self.sides) != HAND_SIDES:
            raise VisionError(
                f"BimanualObservation needs hands for sides {HAND_SIDES}, got "
                f"{len(self.hands)} hands, sides {tuple(self.sides)}"
            )
        for h, s in zip(self.hands, self.sides, strict=True):
            if h.side != s:
                raise VisionError(f"BimanualObservation hand of side {h.side!r} in slot {s!r}")
        object.__setattr__(self, "hands", tuple(self.hands))
        object.__setattr__(self, "sides", tuple(self.sides))
        object.__setattr__(self, "flags", tuple(self.flags))
        object.__setattr__(self, "timings", {str(k): float(v) for k, v in self.timings.items()})

    def hand(self, side: Side) -> HandObservation:
        """The observation of the ``side`` hand.

        Raises:
            VisionError: for a side other than "left" or "right".
        """
        if side not in HAND_SIDES:
            raise VisionError(f"side {side!r} invalid; valid: 'left', 'right'")
        return self.hands[HAND_SIDES.index(side)]
