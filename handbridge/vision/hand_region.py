"""The hand's region in one view, from 21 keypoints: where skin may count as the hand.

A skin model that marks the hand also marks the forearm and whatever in the scene has
skin's colour (a wooden desk, a shirt, a wall). A learned detector's 21 keypoints
(`handbridge.vision.detector`) or the tracked hand's projection say where the hand is:
`hand_region` turns them into a `HandRegion`, the keypoints' convex hull dilated by
``margin`` finger widths and cut at the wrist by a line across the forearm (through the
wrist keypoint, moved ``wrist_offset`` palm lengths toward the forearm, normal to the
wrist-to-knuckles direction). `ViewProcessor` (`handbridge.vision.views`) keeps skin only
inside it when the tracker has one (`TrackerConfig.gate`); `RegionGate` gives the
tracker the latest region of each view (the detector's last keypoints while they are
fresh, else the tracked hand's projection).

Keypoints are in MediaPipe order (0 wrist; 1-4 thumb; 5-8 index; 9-12 middle; 13-16
ring; 17-20 little). Units: pixels, OpenCV pixel centres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import ConfigError, VisionError
from handbridge.hand.joints import TIP_INDICES

WRIST: Final = 0
MCPS: Final = np.array([5, 9, 13, 17])
"""The four finger knuckles (index..little MCP)."""
TIPS: Final = np.array(TIP_INDICES)
"""The five fingertips (thumb..little)."""
MIN_FINGER_WIDTH: Final = 2.0
"""[px] a region narrower than this is refused (keypoints collapsed to a point)."""


@dataclass(frozen=True)
class HandRegionConfig:
    """How keypoints become a hand region."""

    margin: float = 2.5
    """The keypoints' convex hull is dilated by this many finger widths (the keypoints lie on the
    fingers' centre lines: half a width reaches the skin's edge, the rest absorbs the keypoints'
    error and the motion since they were measured). Tighter keeps less background (real video:
    95.7 % of the gated mask on the hand at 1.5, 91.3 % at 2.5) but, where it cuts, clips a
    moving hand's silhouette (a waving render cut on every frame, the detector fused: 1.67 mm
    median tip error at 1.5, 1.12 at 2.5, 1.00 uncut; see ``spill``)."""
    wrist_offset: float = 0.2
    """The wrist cut line lies this many palm lengths (wrist to middle MCP) beyond the wrist
    keypoint, toward the forearm (the heel of the palm reaches past it)."""
    palm_width: float = 0.15
    """A finger width is at least this fraction of the palm length (the knuckle spacing measures
    it, but shrinks when the hand is seen edge on)."""
    max_age: int = 2
    """[frames] the detector's keypoints gate the following frames up to this age (`RegionGate`);
    older ones give way to the tracked hand's projection."""
    spill: float = 0.1
    """The region gates a view only when more than this fraction of the skin component it holds
    (most of) lies outside it: a forearm or a skin-coloured surface joined to the hand
    (`spills`). A hand within its region is left whole: the region's edge, from keypoints a frame
    or more old, would clip a moving hand (renders, the detector fused: 1.16 mm median tip error
    gated always against 0.98 ungated over six sequences)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.margin <= 10.0:
            raise ConfigError(
                f"HandRegionConfig.margin must be in 0..10 finger widths, got {self.margin}"
            )
        if not -1.0 <= self.wrist_offset <= 2.0:
            raise ConfigError(
                f"HandRegionConfig.wrist_offset must be in -1..2 palm lengths, got "
                f"{self.wrist_offset}"
            )
        if not 0.0 < self.palm_width <= 1.0:
            raise ConfigError(
                f"HandRegionConfig.palm_width must be in (0, 1], got {self.palm_width}"
            )
        if self.max_age < 0:
            raise ConfigError(f"HandRegionConfig.max_age must be >= 0, got {self.max_age}")
        if not 0.0 <= self.spill < 1.0:
            raise ConfigError(f"HandRegionConfig.spill must be in [0, 1), got {self.spill}")


@dataclass(frozen=True, eq=False)
class HandRegion:
    """One view's hand region (see the module docstring).

    Attributes:
        hull: (K, 2) [px] the keypoints' convex hull, counter-clockwise.
        radius: [px] the hull's dilation (``margin`` finger widths).
        finger_width: [px] the hand's finger width.
        wrist: (2,) [px] a point on the wrist cut line.
        normal: (2,) unit normal of the cut line, pointing into the hand; zeros: no cut
            (the hand seen along its own axis).
        spill: `HandRegionConfig.spill`: when the region cuts a view's skin.
    """

    hull: np.ndarray
    radius: float
    finger_width: float
    wrist: np.ndarray
    normal: np.ndarray
    spill: float = 0.1

    def box(self, size: tuple[int, int]) -> tuple[int, int, int, int]:
        """``(u0, v0, u1, v1)`` [px] integer bounds (exclusive ends) of the dilated hull
        within an image of ``size`` (w, h); empty (u1 <= u0) when it lies outside."""
        w, h = size
        lo = np.floor(self.hull.min(axis=0) - self.radius).astype(int)
        hi = np.ceil(self.hull.max(axis=0) + self.radius).astype(int) + 1
        return (max(int(lo[0]), 0), max(int(lo[1]), 0), min(int(hi[0]), w), min(int(hi[1]), h))

    def mask(
        self, shape: tuple[int, int], origin: tuple[int, int] = (0, 0), scale: float = 1.0
    ) -> np.ndarray:
        """(h, w) bool: the pixels of a window in the region.

        Args:
            shape: ``(h, w)`` of the window [window px].
            origin: ``(u, v)`` [full-resolution px] of the window's top-left pixel.
            scale: full-resolution pixels per window pixel (a downsampled image: its
                pixel (i, j) covers full-resolution (scale * j, scale * i) onward).
        """
        h, w = int(shape[0]), int(shape[1])
        out = np.zeros((h, w), np.uint8)
        # full-resolution px -> window px (pixel centres of a block-downsampled image)
        off = np.asarray(origin, np.float64) + 0.5 * (scale - 1.0)
        pts = (self.hull - off) / scale
        r = self.radius / scale
        shift = 4  # sub-pixel vertices: 1/16 px
        poly = np.rint(pts * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillConvexPoly(out, poly, 1, cv2.LINE_8, shift)
        if r >= 0.5:
            # the hull's Minkowski sum with a disk: a thick outline with round joins
            cv2.polylines(out, [poly], True, 1, max(round(2.0 * r), 1), cv2.LINE_8, shift)
        if np.any(self.normal):  # the wrist cut: the hand's side of the line
            out &= self.hand_side((h, w), origin, scale).view(np.uint8)
        return out.view(bool)

    def hand_side(
        self, shape: tuple[int, int], origin: tuple[int, int] = (0, 0), scale: float = 1.0
    ) -> np.ndarray:
        """(h, w) bool: the pixels of a window (as in `mask`) on the hand's side of the
        wrist cut line (all of them without a cut)."""
        h, w = int(shape[0]), int(shape[1])
        if not np.any(self.normal):
            return np.ones((h, w), bool)
        off = np.asarray(origin, np.float64) + 0.5 * (scale - 1.0)
        n = self.normal
        c = float(n @ ((self.wrist - off) / scale))
        col = np.arange(w, dtype=np.float64) * n[0]
        row = np.arange(h, dtype=np.float64) * n[1]
        return np.asarray((row[:, None] + col[None, :]) >= c)

    def contains(self, points: ArrayLike) -> np.ndarray:
        """(N,) bool: which of (N, 2) [px] points lie in the region."""
        p = np.asarray(points, np.float64).reshape(-1, 2)
        inside = np.array(
            [
                cv2.pointPolygonTest(self.hull.astype(np.float32), (float(x), float(y)), True)
                for x, y in p
            ]
        )
        ok = inside >= -self.radius
        if np.any(self.normal):
            ok &= (p - self.wrist) @ self.normal >= 0.0
        return np.asarray(ok, bool)


KNUCKLE_TO_FINGER: Final = 0.8
"""A finger's width as a fraction of the spacing of neighbouring knuckles (MCPs)."""


def spills(labels: np.ndarray, areas: np.ndarray, inside: np.ndarray, spill: float) -> bool:
    """Whether the component most inside a region spills out of it.

    Args:
        labels: (h, w) integer component labels (0: background).
        areas: (n,) [px] each label's area.
        inside: (h, w) bool the region's pixels.
        spill: the fraction of that component's area outside the region above which it
            spills (`HandRegionConfig.spill`).
    """
    held = np.bincount(labels[inside].ravel(), minlength=len(areas))[: len(areas)]
    held[0] = 0
    k = int(np.argmax(held))
    return bool(held[k] > 0 and areas[k] - held[k] > spill * areas[k])


def finger_width(keypoints: np.ndarray, palm_width: float = 0.15) -> float:
    """[px] the finger width of a hand's (21, 2) keypoints: `KNUCKLE_TO_FINGER` times the
    median knuckle spacing (index-middle, middle-ring, ring-little MCP), at least
    ``palm_width`` palm lengths (wrist to middle MCP)."""
    mcp = keypoints[MCPS]
    spacing = float(np.median(np.linalg.norm(np.diff(mcp, axis=0), axis=1)))
    palm = float(np.linalg.norm(keypoints[9] - keypoints[WRIST]))
    return max(KNUCKLE_TO_FINGER * spacing, palm_width * palm)


def hand_region(keypoints: ArrayLike, config: HandRegionConfig | None = None) -> HandRegion:
    """The hand region of a view's (21, 2) [px] keypoints (see the module docstring).

    Raises:
        VisionError: keypoints of another shape, non-finite, or collapsed (a finger
            width under `MIN_FINGER_WIDTH`).
    """
    cfg = config or HandRegionConfig()
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape != (21, 2):
        raise VisionError(f"hand region keypoints must have shape (21, 2), got {kp.shape}")
    if not np.isfinite(kp).all():
        raise VisionError("hand region keypoints hold NaN or infinite values")
    width = finger_width(kp, cfg.palm_width)
    if width < MIN_FINGER_WIDTH:
        raise VisionError(
            f"hand region keypoints collapsed: finger width {width:.2f} px < {MIN_FINGER_WIDTH} px"
        )
    hull = cv2.convexHull(kp.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    axis = kp[MCPS].mean(axis=0) - kp[WRIST]
    length = float(np.linalg.norm(axis))
    palm = float(np.linalg.norm(kp[9] - kp[WRIST]))
    if length < width:  # seen along its own axis: no direction to cut across
        normal = np.zeros(2)
        wrist = kp[WRIST].copy()
    else:
        normal = axis / length
        wrist = kp[WRIST] - cfg.wrist_offset * palm * normal
    for a in (hull, normal, wrist):
        a.setflags(write=False)
    return HandRegion(hull, cfg.margin * width, width, wrist, normal, cfg.spill)


class RegionGate:
    """The latest hand region of each view, for the tracker's per-view processing.

    The detector's keypoints of a view (`note_detection`) gate the next ``max_age``
    frames; after that the tracked hand's projected keypoints (`note_tracked`, this
    frame's) do, once the detector has found the hand in that view at all; otherwise
    there is no gate (the views run ungated, as without a detector).

    Args:
        config: the regions' settings.
    """

    def __init__(self, config: HandRegionConfig | None = None) -> None:
        self.config = config or HandRegionConfig()
        self._detected: list[tuple[int, HandRegion] | None] = [None, None]
        self._tracked: list[HandRegion | None] = [None, None]

    def reset(self) -> None:
        """Forget every region."""
        self._detected = [None, None]
        self._tracked = [None, None]

    def _region(self, keypoints: np.ndarray | None) -> HandRegion | None:
        if keypoints is None or not np.isfinite(keypoints).all():
            return None
        try:
            return hand_region(keypoints, self.config)
        except VisionError:  # a collapsed projection: no gate rather than a wrong one
            return None

    def note_detection(self, view: int, keypoints: np.ndarray | None, frame: int) -> None:
        """The detector's (21, 2) [px] keypoints of ``view`` (0 left, 1 right) on
        tracker frame ``frame``."""
        region = self._region(keypoints)
        if region is not None:
            self._detected[view] = (frame, region)

    def note_tracked(self, view: int, keypoints: np.ndarray | None) -> None:
        """The tracked hand's (21, 2) [px] projected keypoints in ``view`` this frame
        (None: no tracked hand); ignored until the detector has found the hand in that
        view (a detector that never finds it leaves the views ungated)."""
        found = self._detected[view] is not None
        self._tracked[view] = self._region(keypoints) if found else None

    def fresh(self, view: int, frame: int) -> bool:
        """Whether the detector's keypoints gate ``view`` on tracker frame ``frame``."""
        det = self._detected[view]
        return det is not None and 0 < frame - det[0] <= self.config.max_age

    def region(self, view: int, frame: int) -> HandRegion | None:
        """The region gating ``view`` on tracker frame ``frame``, or None."""
        det = self._detected[view]
        if det is not None and self.fresh(view, frame):
            return det[1]
        return self._tracked[view]


__all__ = [
    "HandRegion",
    "HandRegionConfig",
    "RegionGate",
    "finger_width",
    "hand_region",
    "spills",
]
