"""`HandSizeEstimator`: the tracked hand's length measured online from the model fit.

The silhouette model fit (`handbridge.vision.model_fit`) explains both hand silhouettes
with a capsule hand of one size. At the wrong size it cannot: an open hand's fingers are
too long or too short for the outline, and the stereo pair fixes the depth, so the
hand cannot simply move nearer or further instead. Around a fit of the tracked hand,
the estimator refits the same two silhouettes with the hand model scaled to a few
lengths (a 1-D search: ``points`` lengths spanning +-``refine_span`` of the current
estimate; the first search, and one after a search whose best length lay at its edge,
spans +-``search_span`` and is followed by a fine one around its best length; each
fit warm-started from the tracker's pose, no restarts; for a rejected cold fit also from
the cold search's other refined starts, the pose at a wrong size of least rms being often
a distorted one), takes the length of least rms
silhouette residual and (with ``depth_points`` triangulated contour points) the length
that puts the triangulated contour nearest the fitted model's surface, each refined by a
parabola through the best grid point and its neighbours in log length, and blends the
two (``depth_weight``: the rms reads a hand seen from the side or curled round a grasp
small, the depth an open one large; so only for a hand seen from the side,
``depth_facing``, one facing the camera by the rms alone; a curled one, whose depth reads
nearly right, weighted toward the depth, ``flexed_depth_weight``).
Its estimate is the median of the last ``memory`` such per-frame measurements: the first
``provisional`` ones (taken on the track's first frames, from poses fitted at a wrong
size) steer the model but leave the estimate once ``min_frames`` later ones are held,
later frames (every ``every``-th) refine it slowly, and the state stays bounded.

The tracker asks `rescale` after each update: a new length only when the estimate has
moved more than ``hysteresis`` (relative) from the model it tracks with, so the hand
model is rebuilt rarely. `calibrate_profile` runs the estimate (by the rms alone,
`CALIBRATION`) on every frame of a short clip and returns a `HandProfile`. The finger
proportions are kept from the starting model (a profile's ``finger_scales``), not
measured; the outline's shape (finger radii, the palm's margin, its width at the wrist)
can be measured alongside by `handbridge.vision.hand_shape` once the size is
`HandSizeEstimator.settled` (``shape``, off by default), and the length searches then
fit with it. Units: metres, pixels.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from handbridge.errors import ConfigError, VisionError
from handbridge.hand import HandModel, HandPose, Side
from handbridge.hand.profile import HAND_LENGTH_RANGE, HandProfile
from handbridge.stereo import StereoFrame, StereoRig
from handbridge.vision.hand_shape import FLEXION_ROWS, HandShapeConfig, cached_fitter
from handbridge.vision.model_fit import (
    FitResult,
    FitShape,
    ModelFitConfig,
    Silhouette,
    SilhouetteFitter,
)

if TYPE_CHECKING:
    from handbridge.vision.skin import SkinModel
    from handbridge.vision.tracker_config import TrackerConfig

SIZE_RANGE = HAND_LENGTH_RANGE
"""Hand lengths [m] the estimator may search (those a `HandProfile` accepts)."""


@dataclass(frozen=True)
class HandSizeConfig:
    """Settings of the online hand-size estimate."""

    points: int = 5
    """Lengths per search (odd, >= 3), evenly spaced in relative size."""
    search_span: float = 0.2
    """Relative half-width of the first search, and of one after a search whose best length lay
    at its edge (0.2: +-20 % of the estimate); each is followed by a search of ``refine_span``
    around its best length."""
    refine_span: float = 0.04
    """Relative half-width of the other searches."""
    min_frames: int = 5
    """Frames measured before the estimate counts as known (until then every offered fit is
    measured, with the wider span)."""
    every: int = 25
    """Once known, every ``every``-th offered fit is measured."""
    memory: int = 60
    """Per-frame measurements kept (their median is the estimate)."""
    hysteresis: float = 0.002
    """The tracker's hand model is rebuilt when the estimate differs from its length by more than
    this fraction (0.002: 0.2 %; a model 0.25 % off already doubled the median tip error of
    some power grasps, so 0.5 % held a poor estimate)."""
    jump: float = 0.04
    """Before ``min_frames``, a difference above this fraction rebuilds the model at once (a
    model far off fits the hand badly or not at all)."""
    max_rms_px: float = 0.5
    """[px] a frame whose best size still leaves this rms silhouette residual is not measured
    (the hand's pose is not explained)."""
    refits: int = 2
    """Warm fits per length (the pose adapts to the new size)."""
    offer_rms_px: float = 5.0
    """[px] before the size is known, fits of the tracker up to this rms are measured (afterwards
    only accepted ones)."""
    depth_points: int = 20
    """With at least this many triangulated contour points (> 0), a frame's size is also read by
    the stereo depth (the contour nearest the model's surface) and blended with the silhouette
    rms's (``depth_weight``); 0: the rms alone. The rms reads hands seen from the side or
    curled round a grasp 0.3-0.6 % small (power grasp, moving object), the depth alone read the
    open hands of rotating, pushing and pinch 0.3-0.7 % large once tracked."""
    depth_weight: float = 0.5
    """With the depth in use (``depth_points``), a frame's length is the geometric mean of the
    depth's best length and the rms's, weighted by this (0.5: the two alike; 1: the depth's
    alone)."""
    depth_facing: float = 0.8
    """The depth is blended in only for a frame whose fitted palm faces the left camera less than
    this (|cosine| of its normal to the ray to the wrist: 1 facing it, 0 seen edge-on): a hand
    facing the camera, open (waving) or curled (random poses), the rms reads within 0.1 % and 0.3 %
    small, the depth 0.7 % and 0.6 % large; one seen from the side (a power grasp) the rms reads
    0.5-0.9 % small, the depth 0.4 % large (0.8 tuned on waving, random and grasps of seeds
    7xx-8xx); 1: at any angle."""
    flexed_depth_weight: float = 0.8
    """With the depth in use, the depth's weight (as ``depth_weight``) for a frame whose fitted
    fingers are flexed more than ``max_flexion`` (a hand curled round a held object; such frames
    are measured only until the size is known): the rms reads these 0.4-0.9 % small, the depth
    within about 0.3 %, and a model 0.3 % small sits the fingertips ~1 mm too near along the
    cameras' rays (0.8 tuned on 11 moving-object renders, seeds 701-716: model bias -0.22 ->
    -0.03 %, tip error ratio to the true length mean 1.08 -> 1.05, max 1.27 -> 1.18)."""
    max_flexion: float = 0.4
    """[rad] once the size is known, a frame whose fitted fingers (index..little) are flexed more
    than this on average (MCP and PIP) is not measured: bent fingers can take up a wrong length,
    open ones cannot (before, every frame counts: a hand that never opens is still measured)."""
    probe_after: int = 14
    """[frames] while no measurement is held, after this many frames in a row without one (the
    fits at the model's size all rejected beyond ``offer_rms_px``, or their best size not
    explaining the silhouettes) the tracker's model is rebuilt at the next of ``probe_steps``: a
    hand far from the starting size is otherwise never fitted, hence never measured (a 0.15 m
    hand holding an object, tracked from 0.18 m); 14: a cold search round and its wait at one
    size; 0: off."""
    probe_steps: tuple[float, ...] = (-0.12, 0.12, -0.2, 0.2)
    """Relative sizes the probes try in turn, about the starting length, then the starting length
    again; no more probes after that (a hand no size explains, e.g. one unlike the model, is not
    rebuilt on and on; `reset` starts over)."""
    shape: HandShapeConfig | None = None
    """With a `HandShapeConfig`, the hand's outline shape (finger radii, wrist width, optionally
    the palm's margin) is measured alongside on the tracker's fits once the size is
    `HandSizeEstimator.settled` (`handbridge.vision.hand_shape`); None (default): the model's
    own. Off by default: on bench_vs_mediapipe it changed no figure (the capsule hand's fits
    stay above ``max_rms_px`` with any outline this model takes), on bench_hand_size one row
    tracked worse (pushing, left, 0.15 m: 0.62 -> 0.74 mm), none better."""
    others: int = 4
    """A rejected fit's wide search also runs from up to this many other poses of its frame
    (the cold search's next refined starts: at a wrong size the pose of least rms is often a
    distorted one, and a search from it finds no length that explains the frame); 0: from
    the fit alone."""
    provisional: int = 5
    """The first this many kept measurements steer the model (``jump``) but are dropped from the
    estimate once ``min_frames`` later ones are held: they are taken on the first frames of the
    track, from poses fitted at a wrong size and not yet settled, and a poor one (a distorted
    cold pose) would otherwise be held by the ``hysteresis``; 0: every measurement counts."""
    settle_after: int = 10
    """[frames] without any size measurement after which the size counts as settled (a hand
    no size explains within ``max_rms_px``: its shape is measured at the model's size)."""

    def __post_init__(self) -> None:
        if self.probe_after < 0 or not all(-0.5 < r < 0.5 for r in self.probe_steps):
            raise ConfigError(
                f"probe_after >= 0 and probe_steps within (-0.5, 0.5) needed, got "
                f"{self.probe_after}, {self.probe_steps}"
            )
        if self.points < 3 or self.points % 2 == 0:
            raise ConfigError(f"points must be odd and >= 3, got {self.points}")
        if not 0.0 < self.refine_span <= self.search_span <= 0.5:
            raise ConfigError(
                f"0 < refine_span <= search_span <= 0.5 needed, got {self.refine_span}, "
                f"{self.search_span}"
            )
        if self.min_frames < 1 or self.every < 1 or self.memory < self.min_frames:
            raise ConfigError(
                f"min_frames >= 1, every >= 1 and memory >= min_frames needed, got "
                f"{self.min_frames}, {self.every}, {self.memory}"
            )
        if not 0.0 <= self.hysteresis < self.jump:
            raise ConfigError(f"0 <= hysteresis < jump needed, got {self.hysteresis}, {self.jump}")
        if not (self.max_rms_px > 0.0 and self.offer_rms_px > 0.0 and self.refits >= 1):
            raise ConfigError(
                f"max_rms_px > 0, offer_rms_px > 0 and refits >= 1 needed, got "
                f"{self.max_rms_px}, {self.offer_rms_px}, {self.refits}"
            )
        if self.others < 0:
            raise ConfigError(f"others must be >= 0, got {self.others}")
        if self.provisional < 0:
            raise ConfigError(f"provisional must be >= 0, got {self.provisional}")
        if self.settle_after < 1:
            raise ConfigError(f"settle_after must be >= 1, got {self.settle_after}")
        if not (0.0 <= self.depth_weight <= 1.0 and 0.0 <= self.flexed_depth_weight <= 1.0):
            raise ConfigError(
                f"depth_weight and flexed_depth_weight must be within [0, 1], got "
                f"{self.depth_weight}, {self.flexed_depth_weight}"
            )
        if not 0.0 < self.depth_facing <= 1.0:
            raise ConfigError(f"depth_facing must be within (0, 1], got {self.depth_facing}")
        if self.depth_points < 0:
            raise ConfigError(f"depth_points must be >= 0, got {self.depth_points}")
        if not self.max_flexion > 0.0:
            raise ConfigError(f"max_flexion must be > 0 [rad], got {self.max_flexion}")


class SizeSample(NamedTuple):
    """One frame's size measurement.

    Attributes:
        hand_length: [m] the frame's measured length (see `HandSizeEstimator.measure`).
        rms_px: (P,) [px] rms silhouette residual at each searched length.
        depth: (P,) [m] median distance of the triangulated contour to the fitted
            model's surface at each length (NaN: not used, too few points).
        lengths: (P,) [m] the searched lengths.
        interior: the least residual lay inside the grid (False: at its edge, the
            length is the edge's, a step toward the size).
        pose: the fit at the grid length nearest ``hand_length``.
    """

    hand_length: float
    rms_px: np.ndarray
    depth: np.ndarray
    lengths: np.ndarray
    interior: bool
    pose: HandPose


class HandSizeEstimator:
    """Online hand length from silhouette fits (see the module docstring).

    Args:
        rig: the stereo rig of the silhouettes.
        model: the hand model the tracker starts with (its proportions are kept; its
            length is the first estimate).
        config: estimate settings.
        fit: the tracker's fit settings (the searches fit without restarts).
    """

    def __init__(
        self,
        rig: StereoRig,
        model: HandModel,
        config: HandSizeConfig | None = None,
        fit: ModelFitConfig | None = None,
    ) -> None:
        self.rig = rig
        self.config = config or HandSizeConfig()
        self._base = model
        self._fit_config = replace(
            fit or ModelFitConfig(), restart_rms_px=np.inf, search_rms_px=np.inf
        )
        self._fitters: OrderedDict[float, SilhouetteFitter] = OrderedDict()
        self._samples: deque[float] = deque(maxlen=self.config.memory)
        self._early: list[float] = []  # the provisional measurements (``config.provisional``)
        self._offered = 0
        self._last = -(2**62)
        self._edge = False  # the last search's best length lay at its edge
        self._model_length = float(model.hand_length)
        self._start_length = float(model.hand_length)
        self._misses = 0  # frames in a row without a measurement, none held
        self._probe = 0  # the next of the probe steps
        self._unmeasured = 0  # frames without a measurement, none held (not reset by probes)
        self._shape: FitShape | None = None  # the outline's shape (`set_shape`)

    # ------------------------------------------------------------------ state
    @property
    def hand_length(self) -> float:
        """[m] the current estimate (the starting model's length before any sample)."""
        counted = self._counted()
        return float(np.median(counted)) if len(counted) else self._model_length

    def _counted(self) -> np.ndarray:
        """(S,) [m] the measurements the estimate is the median of: the later ones once
        ``config.min_frames`` are held, until then the provisional ones with them."""
        later = np.asarray(self._samples, dtype=np.float64)
        if len(later) >= self.config.min_frames:
            return later
        return np.concatenate([np.asarray(self._early, dtype=np.float64), later])

    @property
    def samples(self) -> int:
        """Per-frame measurements held (at most ``config.memory`` past the provisional ones)."""
        return len(self._samples) + len(self._early)

    @property
    def known(self) -> bool:
        """At least ``config.min_frames`` frames measured."""
        return len(self._samples) >= self.config.min_frames

    @property
    def spread(self) -> float:
        """[m] median absolute deviation of the held measurements (0 without any)."""
        s = self._counted()
        if not len(s):
            return 0.0
        return float(np.median(np.abs(s - np.median(s))))

    def lengths(self) -> np.ndarray:
        """(S,) [m] the per-frame measurements the estimate counts, oldest first."""
        return self._counted()

    def reset(self) -> None:
        """Forget every measurement (the fitters stay cached)."""
        self._samples.clear()
        self._early.clear()
        self._offered = 0
        self._last = -(2**62)
        self._edge = False
        self._misses = 0
        self._probe = 0
        self._unmeasured = 0

    def set_shape(self, shape: FitShape) -> None:
        """Measure with the outline ``shape`` from now on (the fitters are rebuilt)."""
        self._shape = shape
        self._fitters.clear()

    def missed(self) -> None:
        """A frame gave no measurement (no fit offered, or `offer` kept none): counts
        toward the next probe (``config.probe_after``) while none is held."""
        if not (self._samples or self._early):
            self._misses += 1
            self._unmeasured += 1

    @property
    def settled(self) -> bool:
        """The size is `known`, or ``config.settle_after`` frames gave no measurement and
        none is held (the hand's outline shape is measured from then on: earlier, a shape
        search would take up the size's error)."""
        return self.known or (
            not (self._samples or self._early) and self._unmeasured >= self.config.settle_after
        )

    def wants(self) -> bool:
        """Whether the next offered fit will be measured (the schedule, see the config)."""
        return not self.known or self._offered - self._last >= self.config.every

    # ------------------------------------------------------------------ measuring
    def _fitter(self, length: float) -> SilhouetteFitter:
        key = round(length, 4)  # lengths rounded to 0.1 mm
        rig, fit_config, shape = self.rig, self._fit_config, self._shape
        return cached_fitter(
            self._fitters,
            key,
            lambda: SilhouetteFitter(rig, self._base.scaled(key), fit_config, shape),
        )

    def grid(self, centre: float | None = None, fine: bool = True) -> np.ndarray:
        """(P,) [m] the lengths a search around ``centre`` [m] (default: the estimate)
        tries, rounded to 0.1 mm: +-``refine_span`` when ``fine``, else
        +-``search_span``."""
        cfg = self.config
        span = cfg.refine_span if fine else cfg.search_span
        rel = np.linspace(-span, span, cfg.points)
        lo, hi = SIZE_RANGE
        c = self.hand_length if centre is None else centre
        return np.unique(np.clip(np.round(c * (1.0 + rel), 4), lo, hi))

    def _flexion(self, pose: HandPose) -> float:
        """[rad] mean MCP and PIP flexion of index..little."""
        return float(np.mean(np.asarray(pose.angles)[FLEXION_ROWS]))

    def measure(
        self,
        views: tuple[Silhouette, Silhouette],
        pose: HandPose,
        lengths: np.ndarray,
        points: np.ndarray | None = None,
    ) -> SizeSample:
        """The best length among ``lengths`` (P,) [m].

        Each length's model is fitted to ``views`` warm from ``pose`` (the tracker's fit,
        wrist pose hand_to_left), ``config.refits`` times. With at least
        ``config.depth_points`` finite triangulated contour points ``points`` (M, 3)
        [m] (left camera frame), the length that puts them nearest the fitted model's
        surface (median distance) is blended with the one of least rms silhouette residual
        (``config.depth_weight``); otherwise the latter alone.
        """
        rms = np.full(len(lengths), np.inf)
        depth = np.full(len(lengths), np.nan)
        pts = np.zeros((0, 3)) if points is None else np.asarray(points, dtype=np.float64)
        pts = (
            pts[np.isfinite(pts).all(axis=1)]
            if pts.ndim == 2 and pts.shape[1:] == (3,)
            else pts[:0]
        )
        use_depth = self.config.depth_points > 0 and len(pts) >= self.config.depth_points
        poses: list[HandPose] = []
        for i, length in enumerate(lengths):
            fitter = self._fitter(float(length))
            p = pose
            for _ in range(self.config.refits):
                r = fitter.fit(views, p, warm=True)
                p = r.pose
            rms[i] = r.rms_px if np.isfinite(r.rms_px) else np.inf
            if use_depth:
                depth[i] = float(np.median(np.abs(fitter.surface_distance(r.keypoints, pts))))
            poses.append(p)
        i, best = _least(lengths, rms)
        if use_depth and _facing(poses[i]) < self.config.depth_facing:
            j, by_depth = _least(lengths, np.where(np.isfinite(depth), depth, np.inf))
            flexed = self._flexion(poses[i]) > self.config.max_flexion
            w = self.config.flexed_depth_weight if flexed else self.config.depth_weight
            best = float(np.exp((1.0 - w) * np.log(best) + w * np.log(by_depth)))
            i = j if w >= 0.5 else i
        interior = 0 < i < len(lengths) - 1
        grid = np.asarray(lengths, dtype=np.float64)
        return SizeSample(best, rms, depth, grid, interior, poses[i])

    def offer(
        self,
        views: tuple[Silhouette, Silhouette],
        fit: FitResult,
        points: np.ndarray | None = None,
        others: tuple[HandPose, ...] = (),
    ) -> SizeSample | None:
        """Offer one frame's fit (the silhouettes, the tracker's fit of them and the
        triangulated contour (M, 3) [m], see `measure`).

        ``others``: for a rejected fit, other poses of the same frame (a cold search's
        other refined starts): at a wrong size the fit of least rms may be a distorted
        pose and another the true one, so the wide search runs from each and keeps the
        one whose best length explains the frame best.

        Before the size is `known` a fit up to ``config.offer_rms_px`` counts (a model
        of the wrong size fits badly), afterwards only an accepted one. Measured when
        the schedule wants it (`wants`); the sample is kept when its best length
        explains the silhouettes (rms within ``config.max_rms_px``) and, once the size
        is known, the fingers are open (``config.max_flexion``). Returns the sample, or
        None when the frame was not measured or not kept.
        """
        if not (fit.accepted or (not self.known and fit.rms_px <= self.config.offer_rms_px)):
            return None
        pose = fit.pose
        self._offered += 1
        if not self.wants():
            return None
        self._last = self._offered
        wide = not (self._samples or self._early) or self._edge
        sample = self.measure(views, pose, self.grid(fine=not wide), points)
        for other in others[: self.config.others] if wide and not fit.accepted else ():
            alt = self.measure(views, other, self.grid(fine=False), points)
            if float(np.min(alt.rms_px)) < float(np.min(sample.rms_px)):
                sample = alt
        if wide:  # the wide search, then the fine one around its best length
            fine = self.grid(sample.hand_length, fine=True)
            sample = self.measure(views, sample.pose, fine, points)
        self._edge = not sample.interior
        if not float(np.min(sample.rms_px)) <= self.config.max_rms_px:
            return None
        if self.known and self._flexion(sample.pose) > self.config.max_flexion:
            return None  # once known, only open hands refine it
        if len(self._early) < self.config.provisional:
            self._early.append(sample.hand_length)
        else:
            self._samples.append(sample.hand_length)
        return sample

    def rescale(self, model_length: float) -> float | None:
        """The length the tracker should rebuild its model with, or None (hysteresis).

        Args:
            model_length: [m] the length of the model the tracker tracks with now.
        """
        if not (self._samples or self._early):
            return self._next_probe()
        est = self.hand_length
        off = abs(est / model_length - 1.0)
        limit = self.config.hysteresis if self.known else self.config.jump
        if off <= limit:
            return None
        self._model_length = est
        return est

    def _next_probe(self) -> float | None:
        """The next probe length [m] once ``probe_after`` frames in a row gave no
        measurement (none held) and a probe is left, else None."""
        cfg = self.config
        steps = (*cfg.probe_steps, 0.0)
        if cfg.probe_after == 0 or self._misses < cfg.probe_after or self._probe >= len(steps):
            return None
        self._misses = 0
        rel = steps[self._probe]
        self._probe += 1
        lo, hi = SIZE_RANGE
        self._model_length = float(np.clip(round(self._start_length * (1.0 + rel), 4), lo, hi))
        return self._model_length


def _facing(pose: HandPose) -> float:
    """|cosine| between ``pose``'s palm normal (hand_to_left) and the left camera's ray to its
    wrist: 1 facing the camera (or its back), 0 seen edge-on."""
    hand_to_left = np.asarray(pose.wrist_pose)
    ray = hand_to_left[:3, 3] / max(float(np.linalg.norm(hand_to_left[:3, 3])), 1e-9)
    return abs(float(hand_to_left[:3, 0] @ ray))


def _least(lengths: np.ndarray, score: np.ndarray) -> tuple[int, float]:
    """The grid index of least ``score`` (P,) over ``lengths`` (P,) [m], and the length [m]
    of least score: a parabola in log length through it and its neighbours (of the
    squared score), when it lies inside the grid."""
    i = int(np.argmin(score))
    best = float(lengths[i])
    if 0 < i < len(lengths) - 1 and np.isfinite(score[i - 1 : i + 2]).all():
        x = np.log(lengths[i - 1 : i + 2])
        c = np.square(score[i - 1 : i + 2])
        a, b, _ = np.polyfit(x - x[1], c, 2)
        if a > 0.0:
            best = float(np.exp(x[1] + np.clip(-b / (2.0 * a), x[0] - x[1], x[2] - x[1])))
    return i, best


CALIBRATION: HandSizeConfig = HandSizeConfig(
    every=1, memory=900, depth_points=0, provisional=0, hysteresis=0.005
)
"""`calibrate_profile`'s settings: every usable frame measured, up to 900 kept, by the
silhouette rms alone (an open hand held before the cameras: the rms read it within 0.1 %)."""


class Calibration(NamedTuple):
    """What `calibrate_profile` measured.

    Attributes:
        profile: the hand's profile (hand length, spread, frames used).
        frames: stereo pairs read.
        frames_with_hand: pairs in which the tracker found the hand.
        lengths: (S,) [m] the per-frame measurements (S = ``profile.frames``).
    """

    profile: HandProfile
    frames: int
    frames_with_hand: int
    lengths: np.ndarray


def calibrate_profile(
    frames: Iterable[StereoFrame],
    rig: StereoRig,
    side: Side = "right",
    start: HandProfile | None = None,
    config: HandSizeConfig = CALIBRATION,
    tracker: TrackerConfig | None = None,
    skin: SkinModel | None = None,
) -> Calibration:
    """Measure a hand's profile from a short clip of it held open before the cameras.

    The clip is tracked with the online estimate on (`HandTracker` with
    ``estimate_size``), every usable frame measured; the profile's hand length is the
    median of the measurements, its spread their median absolute deviation.

    Args:
        frames: stereo pairs (their ``truth``, if any, is dropped before tracking).
        rig: the calibrated stereo rig of the frames.
        side: which hand the clip shows.
        start: the profile to start from (default: the anthropometric 0.18 m hand);
            its finger proportions are kept.
        config: the estimate's settings.
        tracker: other tracker settings (its ``side``, ``estimate_size`` and ``size``
            are replaced).
        skin: the tracker's skin model (default: the shipped one).

    Raises:
        VisionError: no frame gave a measurement (the hand not found, or never open).
    """
    from handbridge.vision.tracker import HandTracker
    from handbridge.vision.tracker_config import TrackerConfig

    base = start or HandProfile(side=side)
    if base.side != side:
        base = replace(base, side=side)
    cfg = replace(tracker or TrackerConfig(), side=side, estimate_size=True, size=config)
    tr = HandTracker(rig, cfg, skin=skin, model=base.model())
    n = found = 0
    for frame in frames:
        obs = tr.observe(frame.without_truth())
        n += 1
        found += int(obs.has_hand)
    sizer = tr.sizer
    if sizer is None or sizer.samples == 0:
        raise VisionError(
            f"no frame of the clip gave a hand-size measurement ({n} stereo pairs, the "
            f"hand found in {found}): show the open {side} hand, fingers apart, to both "
            "cameras"
        )
    lengths = sizer.lengths()
    profile = replace(
        base,
        hand_length=float(np.clip(sizer.hand_length, *SIZE_RANGE)),
        spread=sizer.spread,
        frames=len(lengths),
    )
    return Calibration(profile, n, found, lengths)


__all__ = [
    "CALIBRATION",
    "SIZE_RANGE",
    "Calibration",
    "HandSizeConfig",
    "HandSizeEstimator",
    "SizeSample",
    "calibrate_profile",
]
