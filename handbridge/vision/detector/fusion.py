"""Fusion of the keypoint detector with the contour tracker and the silhouette model fit.

Once per frame the tracker calls `DetectorFusion.step`: the detector runs when it pays
(`wants`: on every ``every``-th frame, every ``every_contour``-th while the contour
measures every tip, every ``cold_every``-th while the fit has no warm start, when the
last frame reported fewer than ``min_seen`` tips; rarely, every ``miss_wait`` frames,
while it keeps finding no hand); each view is searched around its last detection (the
fit's predicted hand's projection first while the fit is warm), else around the tracked
hand's projection (a crop: the palm detector is skipped, also when the crop holds no
hand), else whole, a lost hand within a budget per frame (``split_search``: one palm
detection or two landmark crops, the search going on over the next frames); the views'
hands are paired and triangulated (`pair_detections`). The detection (`DetectedHand`)
is used three ways:

- seed: on a cold start the fit starts from the detection's pose (`start_pose`, the
  hand model's IK of the 21 keypoints) instead of the blind cold search;
- anchors: tips the contour does not measure are anchored (softly, weighted by the
  detection's own 3D sigma, `DetectedHand.tip_sigma`) to the detected tips within
  ``anchor_gate`` of the prediction (`DetectedHand.anchors`); where the contour
  measures a tip, the contour and the fit decide;
- fill: a tip that neither the contour nor the fit's silhouette supports takes the
  detected value (without an accepted fit moved along its finger by the user's offset,
  `tip_offset`: the detector's tip lies short of the most distal point), measured on its
  cap (`tip_cap`) or given its own finger's triangulated outline's depth when that lies
  within ``refine_radius`` (`outline_tip`), or the
  accepted fit's value when that agrees (``fill_gate``), with source ``"detector"`` and
  confidence `DETECTOR_CONFIDENCE` (`resolve`; without an accepted fit only from a
  detection near the rejected fit, `fill_check`); on the frames between runs (up to
  ``hold``) with an accepted fit, the fit's tips that the last detection's tips (moved
  with the palm) confirm, with `HELD_CONFIDENCE`.

Every tip leaves with a source from `TIP_SOURCES` (`handbridge.vision.observation`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final, NamedTuple

import numpy as np

from handbridge.errors import ConfigError, HandbridgeError, check_at_least, check_positive
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.stereo import StereoRig
from handbridge.vision.detector.base import (
    CheckedDetector,
    Detection,
    KeypointDetector,
    detection_from_keypoints,
)
from handbridge.vision.detector.fill_check import agrees_with_fit, consistent_tips
from handbridge.vision.detector.fill_value import on_fit_depth
from handbridge.vision.detector.outline_tip import outline_tips
from handbridge.vision.detector.stereo import (
    StereoDetection,
    StereoDetectionConfig,
    StereoPairing,
    pair_detections,
)
from handbridge.vision.detector.tip_cap import TipCapConfig, cap_tips
from handbridge.vision.detector.tip_names import renamed
from handbridge.vision.detector.tip_offset import TipOffset, TipOffsetConfig
from handbridge.vision.observation import Side

TIPS: Final = np.array(TIP_INDICES)
DETECTOR_CONFIDENCE: Final = 0.4
"""Confidence of a tip whose value comes from the detector (the contour's is 1, the
fit's 0.5, a prediction's 0.2)."""
HELD_CONFIDENCE: Final = 0.3
"""Confidence of an accepted fit's tip confirmed by the last detection, up to
`FusionConfig.hold` frames old, moved with the palm (source ``"detector"``)."""


@dataclass(frozen=True)
class FusionConfig:
    """When the detector runs and how much its keypoints count."""

    every: int = 4
    """Run the detector on every n-th frame even when the tracker is confident (it also runs on
    cold starts and when tips are unreported); >= 1."""
    every_contour: int = 12
    """[frames] while the contour measured all five tips in the last frame, the periodic run
    (``every``) comes only this many frames after the last run: a detection anchors and fills
    only the tips the contour does not measure, so on such frames it adds nothing but a fresher
    crop; <= ``every``: off."""
    cold_every: int = 1
    """While the fit has no warm start (a cold start, a fit that keeps failing) the detector runs
    on every n-th frame (1: every frame; its last detection's tips are held between, ``hold``);
    >= 1."""
    min_seen: int = 5
    """Fewer tips reported (contour, fit, or a detected tip held) than this in the last frame:
    run."""
    hold: int = 4
    """[frames] a tip filled from a detection stays filled (moved with the palm, or the fit's
    value where that agrees, ``fill_gate``) this many frames after the detection, so that the
    detector need not run on every frame; 0: off."""
    miss_wait: int = 10
    """[frames] after ``misses`` runs in a row found no hand in both views (a hand the detector
    does not recognise, e.g. behind a held object), it runs only every ``miss_wait`` frames, cold
    starts included, until it finds one; >= 1."""
    misses: int = 2
    """See ``miss_wait``; >= 1."""
    rescue: bool = True
    """On a frame the schedule skipped whose fit is then rejected, run the detector after the fit
    to fill the tips (`DetectorFusion.rescue`)."""
    weak_rms_px: float = 0.35
    """[px] the last frame's fit explained the silhouettes worse than this (the fit accepts up to
    `ModelFitConfig.max_rms_px`, 0.5): run, so that its anchors reach the fit before it fails; 0:
    off."""
    anchor_gate: float = 0.03
    """[m] a detected tip farther than this from the fit's prediction is not used as an anchor
    (the detector's occasional wrong finger)."""
    anchor_sigma: float = 0.5
    """The detected tips anchor the fit with the weight of a measured tip of ``anchor_sigma``
    times the detection's own 3D sigma (`StereoDetection.sigma`, at least the fit's
    ``tip_sigma``); 0: the fit's ``tip_sigma`` for every anchor."""
    fill_gate: float = 0.03
    """[m] a detected tip farther than this from an accepted fit's tip is not reported (the fit's
    silhouette contradicts it); the fit's predicted value is kept, flagged predicted."""
    crop: bool = True
    """Search around the tracked hand's projection when there is no recent detection in a view
    (the palm detector is skipped)."""
    transfer: bool = False
    """A hand with no crop in either view (lost) is searched in the whole left image only; the
    right view's crop is the left find moved into it at the hand blobs' depth
    (`DetectorFusion.transfer`), searched whole only when that crop holds no hand: one palm
    detection per search instead of two (bench_perception, load ~12: a search frame's detector
    CPU 40 instead of 52 ms; with `MediaPipeConfig.search_model` "lite" 26). Off by default: on
    bench_vs_mediapipe's capsule hand the fused tips' p90 rose from 37 to 47 mm (54 with the
    lite search model), on random-R17 the median from 1.50 to 1.63."""
    split_search: bool = True
    """A lost hand (a sequence start, a loss, detections that keep failing) is searched within
    a budget per frame, one palm detection or two landmark crops, never both: with no crop in
    either view, where the hands are in one view's whole image (`CheckedDetector.find`,
    MediaPipe: the palm detector alone; no detection yet, the fit does its own cold start);
    on the next frame, which runs the detector whatever the schedule, that view's landmarks in
    the palm's crop and the other view's in that crop moved into it at the hand blobs' depth
    (`DetectorFusion.transfer`). A crop that holds no hand is not searched whole on the same
    frame: that view is searched (``find``) on the next run; the other view's crop waits for
    that run (landmarks beside a find cannot pair). Of two crops, the view whose landmarks
    held no hand the last time goes first, and the other is not run when it holds none
    again (a grasp the landmark model does not recognise in one view: one crop per try
    instead of two). A view where nothing was found leaves the next search to the other
    view first. Off: each view's crop, else its whole image, at once. Ignored with
    ``transfer`` (both views in one frame)."""
    start_whole: bool = True
    """A new track's first run (a sequence start, a hand found again after its track was
    lost) searches both views whole at once, outside ``split_search``'s budget: its detection
    seeds that frame's fit and fills that frame's tips, which a budgeted search's first frame
    (no detection yet) leaves unreported where the contour does not see them."""
    refine_radius: float = 0.012
    """[m] a filled tip takes the depth of (``outline_depth``), or moves to, the most distal
    triangulated contour point of its own finger within this distance of the detected tip (the
    silhouette's outline is more precise than the detector); 0: off."""
    outline_depth: bool = True
    """A filled tip with its own finger's outline within ``refine_radius`` takes only that
    outline's depth, on its view's ray (a cap in one view: that cap, `outline_tip`), not the
    outline point (often the finger's side); in tuning (7 capsule hands) the filled tips'
    median 2.98 -> 2.85 mm, all reported tips' 2.01 -> 1.97; False: the outline point."""
    fill_fit_gate: float = 0.04
    """[m] on a frame whose fit was rejected, a detection whose keypoints lie farther than this
    from the rejected fit's (median over its valid keypoints, `fill_check.agrees_with_fit`)
    fills nothing: the fit, though rejected, lies near the hand (in tuning, capsule hands and
    pinch/random/object renders other than the benchmark's, at most 31 mm where the fills
    were right), so such a detection is a wrong one (a held-out power grasp's first found
    frame: all five fills 88-124 mm off, the detection 44 mm from the fit); 0: off."""
    fill_epipolar_px: float = 0.0
    """[px] on a frame without an accepted fit, a detected tip whose left and right keypoints
    lie farther than this off each other's epipolar lines (symmetric distance,
    `fill_check.tip_epipolar`) fills nothing: the views put it on different points. In tuning
    every fill above 5 px was 13-174 mm off (none within 10 mm), but such tips are visible
    ones, and withholding them lowers the share of visible tips reported: at 5 px
    bench_vs_mediapipe's capsule hand went 100 -> 92 % (p90 37.4 -> 18.7 mm, under
    MediaPipe-stereo's 31.7), its pinch 100 -> 98.6 % (p90 8.65 -> 7.73), at 12 px the
    capsule 94 %. Off by default (0) while the share goal (>= 98 %) outranks the p90 one."""
    fill_place_px: float = 5.0
    """[px] on a frame whose fit was rejected, a detected tip whose left and right keypoints
    lie farther than this off each other's epipolar lines (`fill_check.tip_epipolar`) fills
    with the point on one view's ray at the rejected fit tip's depth, that view whose 2D tip
    lies nearer the fit's projection (`fill_value.on_fit_depth`), instead of the
    triangulation of the two different points. In tuning (11 capsule-hand cases at other
    frames than bench_vs_mediapipe's) the p90 of all reported tips fell on 5 (by 0.5-1.4 mm),
    rose on 2 (0.6, 0.7) and held on 4; such tips are mostly the detector's thumb, wrong in
    2D in both views (median 25 mm before, 28 after): the depth is not all that is wrong.
    0: off."""
    rename_gap: float = 0.015
    """[m] on a frame without an accepted fit, a contour tip farther than this from its
    finger's detected tip and less than half as far from another finger's is that finger's
    (`tip_names.renamed`: moved to it where it has no contour tip, its own finger left to the
    fill); in tuning 8-20 mm took the same 10 misnamed tips and nothing else; 0: off."""
    tip_offset: TipOffsetConfig | None = field(default_factory=TipOffsetConfig)
    """On a frame without an accepted fit, a filled tip is the detected tip moved along its
    finger by the offset learned from the contour's tips (`tip_offset.TipOffset`: the detector's
    tip lies 5-10 mm short of the most distal point); None: off."""
    tip_cap: TipCapConfig | None = field(default_factory=TipCapConfig)
    """On a frame without an accepted fit, a filled tip whose cap forms the outline in both
    views near the detected tip is measured there (`tip_cap.cap_tips`: circle fits, their
    centres triangulated, one radius out along the finger) instead of triangulating the
    detector's 2D tips; None: off."""
    stereo: StereoDetectionConfig = field(default_factory=StereoDetectionConfig)
    """How the views' detections are paired."""

    def __post_init__(self) -> None:
        if self.every < 1 or self.cold_every < 1 or self.every_contour < 1:
            raise ConfigError(
                f"FusionConfig.every, every_contour and cold_every must be >= 1, got "
                f"{self.every}, {self.every_contour}, {self.cold_every}"
            )
        if not 0 <= self.min_seen <= 5:
            raise ConfigError(f"FusionConfig.min_seen must be in 0..5, got {self.min_seen}")
        if self.hold < 0:
            raise ConfigError(f"FusionConfig.hold must be >= 0 frames, got {self.hold}")
        check_at_least(self.miss_wait, 1, "FusionConfig.miss_wait", "frames")
        check_at_least(self.misses, 1, "FusionConfig.misses")
        check_positive(self, ("anchor_gate", "fill_gate"), "FusionConfig.")
        check_at_least(self.weak_rms_px, 0, "FusionConfig.weak_rms_px", "px")
        check_at_least(self.anchor_sigma, 0, "FusionConfig.anchor_sigma", "m")
        check_at_least(self.fill_fit_gate, 0, "FusionConfig.fill_fit_gate", "m")
        check_at_least(self.fill_epipolar_px, 0, "FusionConfig.fill_epipolar_px", "px")
        check_at_least(self.fill_place_px, 0, "FusionConfig.fill_place_px", "px")
        check_at_least(self.rename_gap, 0, "FusionConfig.rename_gap", "m")


class DetectedHand(NamedTuple):
    """What the model fit takes from this frame's detection.

    Attributes:
        detection: the triangulated detection.
        seed: its pose for the hand model (a cold start's seed), or None.
        gate: [m] `FusionConfig.anchor_gate`.
        sigma_scale: `FusionConfig.anchor_sigma`.
    """

    detection: StereoDetection
    seed: HandPose | None
    gate: float
    sigma_scale: float = 0.0

    def tip_sigma(self, measured: np.ndarray, anchored: np.ndarray, base: float) -> np.ndarray:
        """(5,) [m] the anchors' sigma in the fit: ``base`` (the fit's ``tip_sigma``)
        for the ``measured`` (5,) bool tips, ``sigma_scale`` times the detection's own
        sigma (at least ``base``) for the other ``anchored`` (5,) bool ones."""
        out = np.full(5, float(base))
        if self.sigma_scale > 0:
            d = np.maximum(self.sigma_scale * self.detection.sigma[TIPS], base)
            out = np.where(anchored & ~measured & np.isfinite(d), d, out)
        return out

    def anchors(
        self, tips: np.ndarray, measured: np.ndarray, expect: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Tip anchors for the fit: the measured ones, plus detected tips where the
        contour measured none (within ``gate`` of ``expect``, the prediction).

        Args:
            tips: (5, 3) [m] the tracker's tips.
            measured: (5,) bool those measured (the fit's anchors so far).
            expect: (5, 3) [m] the fit's predicted tips, or None on a cold start.

        Returns:
            ``(tips (5, 3) [m], anchored (5,) bool)``.
        """
        d = self.detection.keypoints[TIPS]
        ok = self.detection.valid[TIPS] & ~measured
        if expect is not None:
            ok &= np.linalg.norm(np.nan_to_num(d - expect, nan=np.inf), axis=1) <= self.gate
        return np.where(ok[:, None], d, tips), measured | ok


class Resolved(NamedTuple):
    """Tips after fusion.

    Attributes:
        tips: (5, 3) [m] values, left camera frame.
        confidence: (5,) in [0, 1].
        source: per tip, one of `TIP_SOURCES`.
        seen: (5,) bool measured by the silhouette (the tracker's, unless a contour tip
            was misnamed: `FusionConfig.rename_gap`).
    """

    tips: np.ndarray
    confidence: np.ndarray
    source: tuple[str, ...]
    seen: np.ndarray


class DetectorFusion:
    """The detector's side of the tracker: schedule, crops, pairing, seeds, anchors.

    Args:
        rig: the stereo rig.
        detector: any `KeypointDetector` (wrapped in `CheckedDetector` if it is not).
        model: the tracker's hand model (for the seed pose).
        config: schedule and gates.
    """

    def __init__(
        self,
        rig: StereoRig,
        detector: KeypointDetector,
        model: HandModel,
        config: FusionConfig | None = None,
    ) -> None:
        self.rig = rig
        self.detector = (
            detector if isinstance(detector, CheckedDetector) else CheckedDetector(detector)
        )
        self.model = model
        self.config = config or FusionConfig()
        self._last: list[Detection | None] = [None, None]
        self._last_frame = -(2**31)
        self._frame = 0
        self._seen_last = 0
        self._contour_last = 0
        self._misses = 0
        self._run_frame = -(2**31)
        # the last detection's tips in the palm frame (5, 3) [m], which of them, and
        # its frame number (`FusionConfig.hold`)
        self._held: tuple[np.ndarray, np.ndarray, int] | None = None
        # `FusionConfig.split_search`: the last run's search goes on in this frame (a find
        # to crop, or a view to find), and the view that searches first
        self._resume = False
        self._first = 0
        # per view: the last run's find (placeholder keypoints), this run's crop
        self._found: list[Detection | None] = [None, None]
        self._fresh = True  # no run on this track yet (`FusionConfig.start_whole`)
        # per view: its crop held no hand on the last budgeted search (it is searched
        # whole next, not cropped from the other view's find again)
        self._missed = [False, False]
        # per view: its landmarks held no hand the last time they ran (`_cropped`)
        self._empty = [False, False]
        self.runs = 0
        self.last: StereoPairing | None = None
        # the user's detector-to-distal-tip offsets, kept over resets (the same hand)
        self.offset = None if self.config.tip_offset is None else TipOffset(self.config.tip_offset)

    def reset(self) -> None:
        """Forget the crops and the schedule."""
        self._last = [None, None]
        self._last_frame = -(2**31)
        self._seen_last = 0
        self._contour_last = 0
        self._misses = 0
        self._run_frame = -(2**31)
        self._held = None
        self._resume = False
        self._first = 0
        self._found = [None, None]
        self._missed = [False, False]
        self._empty = [False, False]
        self._fresh = True
        self.last = None

    def wants(self, frame: int, cold: bool, fit_rms: float = 0.0) -> bool:
        """Whether the detector should run on frame number ``frame``: on every
        ``every``-th frame (``every_contour`` frames after the last run while the contour
        measured every tip), on every ``cold_every``-th while ``cold`` (the fit has no
        warm start), when the last frame reported fewer than ``min_seen`` tips or its
        fit's rms ``fit_rms`` [px] exceeded ``weak_rms_px``; after ``misses`` runs in a
        row without a hand in both views, only every ``miss_wait`` frames; on the frame
        after a split search's first half (``split_search``), always."""
        self._frame = frame
        cfg = self.config
        since = frame - self._run_frame
        if self._resume:
            if since == 1:
                return True
            self._resume = False  # a frame went by without the detector
        if self._misses >= cfg.misses:
            return since >= cfg.miss_wait
        if cold:
            return since >= cfg.cold_every
        if 0 < cfg.weak_rms_px < fit_rms:
            return True
        if self._seen_last < cfg.min_seen:
            return True
        if self._contour_last >= 5 and cfg.every_contour > cfg.every:
            return since >= cfg.every_contour
        return frame % cfg.every == 0

    def note_seen(self, seen: int, contour: int = 0) -> None:
        """Tell the schedule how many tips this frame reported, and how many of them the
        contour measured."""
        self._seen_last = int(seen)
        self._contour_last = int(contour)

    def detect(
        self,
        left: np.ndarray,
        right: np.ndarray,
        side: Side,
        tracked: np.ndarray | None = None,
        warm: bool = False,
        centre: np.ndarray | None = None,
    ) -> StereoPairing:
        """The hand in both views this frame, triangulated.

        Each view's crop: around the tracked hand's projection when ``warm``, else
        around the view's last detection (up to ``every`` frames old), else around the
        tracked hand's projection; without any, with ``config.transfer``, the right
        view's crop is the left view's find moved into it at ``centre``'s depth
        (`transfer`: one whole-image search, not two); with ``config.split_search``, a
        lost hand within a budget per frame (`_budgeted`), but for a new track's first
        run (``start_whole``); else the whole image.

        Args:
            left, right: the frame's (H, W, 3) uint8 BGR images.
            side: the tracked hand's side.
            tracked: (21, 3) [m] the tracked hand's keypoints (a prediction of the fit),
                for the crop and to choose among several hands; None when lost.
            warm: ``tracked`` is the warm fit's prediction (a detection crop drifts off
                a hand the fit holds; the fit's does not).
            centre: (3,) [m] the tracked hand's centre (its blobs' centroids
                triangulated, left camera frame), or None.
        """
        self.runs += 1
        # a find on the last frame: its crop is this frame's, whatever else is tracked
        found = self._found if self._frame - self._run_frame == 1 else [None, None]
        self._resume = False
        self._found = [None, None]
        fresh, self._fresh = self._fresh, False
        self._run_frame = self._frame
        recent = self._frame - self._last_frame <= self.config.every
        hints: list[Detection | None] = [None, None]
        near = None
        if tracked is not None and np.isfinite(tracked).all():
            near = tracked[0]
            if self.config.crop:
                uv = self.rig.project(tracked)
                hints = [
                    detection_from_keypoints(p, side) if np.isfinite(p).all() else None for p in uv
                ]
        if recent and not (warm and near is not None):
            hints = [h if last is None else last for h, last in zip(hints, self._last, strict=True)]
        # a tracked hand's crop that holds no hand is not searched for in the whole image
        # (the palm detector costs more than the landmarks) unless detections keep failing
        search = near is None or self._misses >= self.config.misses
        if self.config.transfer and hints[1] is None and centre is not None:
            # the right view's crop waits for the left view's find
            views = [self.detector.detect(left, hints[0], search)]
            hint = self.transfer(views[0], centre) if views[0] else None
            views.append(self.detector.detect(right, hint, search))
        elif self.config.split_search and search and not (fresh and self.config.start_whole):
            hints = [h if f is None else f for h, f in zip(hints, found, strict=True)]
            views = self._budgeted((left, right), hints, centre)
        else:
            views = self._landmarks((left, right), [0, 1], hints, None, search)
        if near is None and self.last is not None and self.last.detection is not None and recent:
            near = self.last.detection.wrist
        res = pair_detections(
            self.rig, views[0], views[1], near=near, side=side, config=self.config.stereo
        )
        if res.detection is not None:
            self._last = [res.detection.left, res.detection.right]
            self._misses = 0
            self._missed = [False, False]
        else:
            self._last = [v[0] if v else None for v in views]
            self._misses += 1
        self._last_frame = self._frame
        self.last = res
        return res

    def _budgeted(
        self,
        images: tuple[np.ndarray, np.ndarray],
        hints: list[Detection | None],
        centre: np.ndarray | None,
    ) -> list[list[Detection]]:
        """A lost hand's search within one frame's budget (``split_search``): no view's
        crop falls back to a whole-image search; a view without a crop takes the other
        view's (its find moved into it, `transfer`) unless its own crop held no hand on
        the last run; one view left without a crop is searched whole by `find` (the
        palm detector alone: its landmarks come on the next frame, which then runs)."""
        # a view whose crop held no hand on the last run is searched (``find``) instead
        hints = [None if m else h for h, m in zip(hints, self._missed, strict=True)]
        for v in (0, 1):
            other = hints[1 - v]
            if hints[v] is None and other is not None and not self._missed[v]:
                hints[v] = None if centre is None else self.transfer([other], centre, into=v)
        views: list[list[Detection]] = [[], []]
        crops = [v for v in (0, 1) if hints[v] is not None]
        if len(crops) == 1 and self.detector.finds_placeholders:
            # beside a view searched by `find`, whose placeholders never pair, a crop's
            # landmarks are of no use this frame: the crop waits for the next frame's
            # run with the find's crop (one palm detection or two crops, never both)
            v = crops[0]
            hint = hints[v]
            assert hint is not None
            views[v] = [hint]  # kept as that view's last detection, not paired
            crops = []
        if crops:
            found = self._cropped(images, hints, crops)
            for v, f in zip(crops, found, strict=True):
                views[v] = f
                hint = hints[v]
                # a crop that held no hand is searched next, unless it came from a find
                # already (placeholder keypoints): then the search has failed
                self._missed[v] = not f and hint is not None and bool(hint.confidence.any())
            # beside a view that found it, on the next frame (not while backing off)
            self._resume = (
                len(crops) == 2
                and any(self._missed)
                and not all(self._missed)
                and self._misses + 1 < self.config.misses
            )
        blind = [v for v in (0, 1) if hints[v] is None]
        if blind:
            k = self._first if len(blind) == 2 else blind[0]
            # where the hands are, the one of the tracked hand's blobs first; its
            # keypoints are placeholders, the next frame's crop
            views[k] = self._nearest(self.detector.find(images[k]), centre, k)
            self._missed = [False, False]
            if views[k]:  # its landmarks on the next frame, whatever the schedule
                self._resume = True
                self._found[k] = views[k][0]
            elif len(blind) == 2:  # the other view searches first next time
                self._first = 1 - k
        return views

    def _cropped(
        self,
        images: tuple[np.ndarray, np.ndarray],
        hints: list[Detection | None],
        crops: list[int],
    ) -> list[list[Detection]]:
        """The landmarks of the ``crops`` views (a lost hand's, not searched whole); of
        two, when only one of them held no hand the last time its landmarks ran
        (``_empty``), that one goes first, and the other is not run when it holds none
        again (a hand in one view does not pair: its crop is kept as that view's last
        detection)."""
        empty = [self._empty[v] for v in crops]
        if len(crops) == 2 and empty[0] != empty[1]:
            first, second = (crops[0], crops[1]) if empty[0] else (crops[1], crops[0])
            f = self._landmarks(images, [first], hints, False)[0]
            if f:
                out = {first: f, second: self._landmarks(images, [second], hints, False)[0]}
            else:
                hint = hints[second]
                out = {first: f, second: [] if hint is None else [hint]}
            return [out[v] for v in crops]
        return self._landmarks(images, crops, hints, False)

    def _landmarks(
        self,
        images: Sequence[np.ndarray],
        views: list[int],
        hints: Sequence[Detection | None],
        fallback: bool | None,
        search: bool = True,
    ) -> list[list[Detection]]:
        """`CheckedDetector.detect_views` on the ``views`` of ``images`` with their
        ``hints``, noting for each view whether it held no hand (``_empty``)."""
        found = self.detector.detect_views(
            [images[v] for v in views], [hints[v] for v in views], search, fallback=fallback
        )
        for v, f in zip(views, found, strict=True):
            self._empty[v] = not f
        return found

    def _nearest(
        self, found: list[Detection], centre: np.ndarray | None, view: int
    ) -> list[Detection]:
        """``found`` in view ``view``, the one nearest ``centre``'s projection (3,) [m]
        first (unchanged without a centre in front of the camera)."""
        if centre is None or len(found) < 2:
            return found
        c = np.asarray(centre, dtype=np.float64).reshape(1, 3)
        uv = self.rig.project(c)[view][0]
        if not np.isfinite(uv).all():
            return found
        return sorted(found, key=lambda d: float(np.linalg.norm(d.keypoints.mean(axis=0) - uv)))

    def transfer(
        self, found: list[Detection], centre: np.ndarray, into: int = 1
    ) -> Detection | None:
        """The crop of view ``into`` (1: right, 0: left) for a hand the other view
        found: that view's detection nearest ``centre``'s projection, its keypoints cast
        out to ``centre``'s depth (in that camera's frame) and projected into view
        ``into`` (a hand is shallow against its distance); None when ``centre`` is not in
        front of both cameras.

        Args:
            found: the other view's detections (non-empty).
            centre: (3,) [m] the tracked hand's centre, left camera frame.
            into: the view to carry the find into.
        """
        c = np.asarray(centre, dtype=np.float64).reshape(3)
        src = 1 - into
        c_src = c if src == 0 else self.rig.to_right(c[None])[0]
        if not (np.isfinite(c).all() and c[2] > 0.05 and c_src[2] > 0.05):
            return None
        uv_c = self.rig.project(c[None])[src][0]
        if not np.isfinite(uv_c).all():
            return None
        best = min(found, key=lambda d: float(np.linalg.norm(d.keypoints.mean(axis=0) - uv_c)))
        cam = self.rig.left if src == 0 else self.rig.right
        rays = cam.rays(best.keypoints)  # (21, 3) unit, the finding camera's frame
        points = rays * (c_src[2] / np.maximum(rays[:, 2:3], 1e-9))  # (21, 3) [m]
        if src == 1:  # into the left camera frame
            to_left = self.rig.right_to_left
            points = points @ to_left[:3, :3].T + to_left[:3, 3]
        uv = self.rig.project(points)[into]
        if not np.isfinite(uv).all():
            return None
        return detection_from_keypoints(uv, best.side, best.score, best.confidence.tolist())

    def start_pose(self, det: StereoDetection, side: Side) -> HandPose | None:
        """The hand model's pose for a detection (its IK), a seed for the fit; None
        when keypoints are missing or the IK fails."""
        if not det.valid.all() or (det.side != side and det.left.side_score > 0.9):
            return None
        try:
            return self.model.inverse_keypoints(det.keypoints)
        except HandbridgeError:
            return None

    def step(
        self,
        left: np.ndarray,
        right: np.ndarray,
        side: Side,
        frame: int,
        cold: bool,
        tracked: np.ndarray | None,
        fit_rms: float = 0.0,
        centre: np.ndarray | None = None,
    ) -> DetectedHand | None:
        """This frame's detection for the fit, when the schedule asks for one.

        Args:
            left, right: the frame's images.
            side: the tracked hand's side.
            frame: the tracker's frame counter.
            cold: the fit has no warm start (a cold start or after a loss).
            tracked: (21, 3) [m] the fit's predicted keypoints, or None.
            fit_rms: [px] the last frame's fit rms (0: none).
            centre: (3,) [m] the tracked hand's centre, or None (see `detect`).
        """
        if not self.wants(frame, cold, fit_rms):
            return None
        det = self.detect(left, right, side, tracked, warm=not cold, centre=centre).detection
        if det is None:
            return None
        seed = self.start_pose(det, side) if cold else None
        return DetectedHand(det, seed, self.config.anchor_gate, self.config.anchor_sigma)

    def rescue(
        self,
        left: np.ndarray,
        right: np.ndarray,
        side: Side,
        tracked: np.ndarray | None,
        centre: np.ndarray | None = None,
    ) -> StereoDetection | None:
        """A detection for a frame whose fit was just rejected, when the schedule had
        skipped it (``rescue``; not while backing off after misses): its tips fill the
        unreported ones (`resolve`) a frame before the next scheduled run would.

        Args:
            left, right: the frame's images.
            side: the tracked hand's side.
            tracked: (21, 3) [m] the tracked hand's last fitted keypoints, or None.
            centre: (3,) [m] the tracked hand's centre, or None (see `detect`).
        """
        if not self.config.rescue or self._misses >= self.config.misses:
            return None
        if self._run_frame == self._frame:  # it ran on this frame already
            return None
        return self.detect(left, right, side, tracked, centre=centre).detection

    def resolve(
        self,
        det: StereoDetection | None,
        tips: np.ndarray,
        seen: np.ndarray,
        confidence: np.ndarray,
        source: tuple[str, ...],
        fitted: np.ndarray | None,
        contour3d: np.ndarray | None = None,
        palm_pose: np.ndarray | None = None,
        rejected: np.ndarray | None = None,
        contours: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Resolved:
        """Fill the tips neither the contour nor the fit measured from the detection,
        or, on a frame without one but with an accepted fit, from the last detection
        (``hold`` frames, moved with the palm): the fit's tips it confirms.

        Args:
            det: this frame's detection, or None.
            tips, seen, confidence, source: the tracker's tips so far.
            fitted: (5, 3) [m] the tips of this frame's accepted fit (anchored to the
                detection), or None without one.
            contour3d: (M, 3) [m] the triangulated contour, for `refine_radius`.
            palm_pose: (4, 4) this frame's palm pose (hand_to_left [m]), for the hold.
            rejected: (21, 3) [m] this frame's rejected fit's keypoints, or None: a
                detection far from them fills nothing (``fill_fit_gate``).
            contours: the left and right views' (N, 2) [px] hand contours, for
                ``tip_cap``; None: not measured there.
        """
        palm = (
            None
            if palm_pose is None or not np.isfinite(palm_pose).all()
            else np.asarray(palm_pose, dtype=np.float64)
        )
        if det is not None:
            d = np.asarray(det.keypoints[TIPS], dtype=np.float64)
            valid = det.valid[TIPS]
            conf_fill = DETECTOR_CONFIDENCE
            if fitted is None:  # no fit's silhouettes to arbitrate the contour's names
                names = renamed(self.rig, det, tips, seen, source, self.config.rename_gap)
                gained = names.moved != np.arange(5)
                confidence = np.where(gained, 1.0, np.where(seen & ~names.seen, 0.2, confidence))
                tips, seen, source = names.tips, names.seen, names.source
            if self.offset is not None:
                contour = seen & np.array([s == "contour" for s in source])
                self.offset.learn(det, tips, contour)
        elif (
            self._held is not None
            and palm is not None
            and fitted is not None  # a palm the fit does not hold would carry them off
            and 0 < self._frame - self._held[2] <= self.config.hold
        ):
            local, valid, _ = self._held
            d = local @ palm[:3, :3].T + palm[:3, 3]
            conf_fill = HELD_CONFIDENCE
        else:
            self.note_seen(int(seen.sum()), source.count("contour"))
            return Resolved(tips, confidence, source, seen)
        fill = valid & ~seen
        on_cap = np.zeros(5, bool)
        value = d
        if fitted is not None:
            close = np.linalg.norm(fitted - d, axis=1) <= self.config.fill_gate
            fill &= close
            value = fitted
        elif det is not None:  # nothing else checks a detected value (`fill_check`)
            fill &= consistent_tips(self.rig, det, self.config.fill_epipolar_px)
            if not agrees_with_fit(det, rejected, self.config.fill_fit_gate):
                fill[:] = False
            # the detector's tips moved to the most distal point (`tip_offset`)
            moved = det if self.offset is None else self.offset.shifted(self.rig, det)
            # a tip the two views put on different points: on one view's ray instead
            d, _ = on_fit_depth(self.rig, moved, rejected, self.config.fill_place_px)
            value = d
            if self.config.tip_cap is not None and contours is not None and fill.any():
                capped, on_cap = cap_tips(self.rig, moved, contours, self.config.tip_cap, fill)
                value = np.where(on_cap[:, None], capped, value)
        value = np.array(value, dtype=np.float64)
        on_outline = fill & ~on_cap  # the tips measured on their caps are not moved again
        r = self.config.refine_radius
        # only a detected value moves onto the outline: an accepted fit's tip is already
        # fitted to the silhouettes (moved toward the detected tip, 8 mm median error
        # instead of 2 mm on the fit's tips in clutter, bench_vs_mediapipe --why)
        if (
            det is not None
            and fitted is None
            and r > 0
            and contour3d is not None
            and len(contour3d)
            and on_outline.any()
        ):
            moved_out = outline_tips(
                self.rig,
                moved,
                d,
                contour3d,
                r,
                on_outline,
                contours,
                self.config.tip_cap,
                self.config.outline_depth,
            )
            value = np.where(on_outline[:, None], moved_out, value)
        tips = np.where(fill[:, None], value, tips)
        conf = np.where(fill, conf_fill, confidence)
        src = tuple("detector" if f else s for f, s in zip(fill, source, strict=True))
        self.note_seen(int((seen | fill).sum()), source.count("contour"))
        if det is not None:
            keep = valid & (seen | fill) & np.isfinite(tips).all(axis=1)
            if palm is not None and keep.any():
                local = (np.nan_to_num(tips) - palm[:3, 3]) @ palm[:3, :3]
                self._held = (local, keep, self._frame)
            else:
                self._held = None
        return Resolved(tips, conf, src, seen)
