"""`HandShapeEstimator`: the tracked hand's outline shape measured online from the fit.

The silhouette model fit explains both hand silhouettes with capsules around the hand
model's keypoints. A user's fingers may be thinner or thicker than the model's, the palm
narrower at the wrist or its margin beyond the knuckles smaller; a fit of such a hand
leaves residuals it cannot remove, and the pose takes them up (a finger moves sideways
to cover a too-wide palm edge). The estimator measures that shape the way
`handbridge.vision.hand_size` measures the length: around a fit of the tracked hand it
refits the same two silhouettes with one shape parameter (`FitShape`: the finger radius
scale, the palm's margin, the palm's width at the wrist) set to a few values
(``points`` values spanning +-``span`` of its current estimate, +-``search_span``
until it is known, warm-started from the tracker's pose, ``refits`` times, no
restarts), takes the value of least rms silhouette
residual (a parabola through the best grid value and its neighbours refines it), and
keeps per parameter the median of the last ``memory`` measurements, bounded to
its range (``radius_range``, ...). The parameters take turns, one per measured frame; once each has
``min_frames`` measurements only every ``every``-th offered fit is measured, so the
estimate refines slowly and the cost stays bounded.

The tracker asks `reshape` after each update: a new `FitShape` only when a parameter
has moved more than ``hysteresis`` from the one it fits with. Units: pixels; the shape
parameters are ratios.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Final, NamedTuple, TypeVar

import numpy as np

from handbridge.errors import ConfigError, check_at_least, check_positive, choices
from handbridge.hand import HandModel, HandPose
from handbridge.stereo import StereoRig
from handbridge.vision.model_fit import FitResult, ModelFitConfig, Silhouette, SilhouetteFitter
from handbridge.vision.model_fit.geometry import FitShape

K = TypeVar("K")
"""A cache key."""

SHAPE_PARAMETERS: Final = ("radius_scale", "palm_scale", "wrist_width")
"""The `FitShape` fields the estimator may measure."""

FLEXION_ROWS = np.array([4 * f + j for f in range(1, 5) for j in (1, 2)])
"""Rows of the MCP and PIP flexion of index..little in `JOINT_NAMES` order."""

FITTERS_KEPT: Final = 48
"""Fitters a measuring cache keeps (each is a few ms to build)."""


def cached_fitter(
    cache: OrderedDict[K, SilhouetteFitter],
    key: K,
    build: Callable[[], SilhouetteFitter],
    valid: Callable[[SilhouetteFitter], bool] = lambda f: True,
) -> SilhouetteFitter:
    """The fitter ``cache`` holds under ``key``, built by ``build`` when absent (or not
    ``valid``); the cache keeps its `FITTERS_KEPT` most recently used."""
    f = cache.get(key)
    if f is None or not valid(f):
        f = build()
        cache[key] = f
        if len(cache) > FITTERS_KEPT:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return f


@dataclass(frozen=True)
class HandShapeConfig:
    """Settings of the online hand-shape estimate."""

    parameters: tuple[str, ...] = ("radius_scale", "wrist_width")
    """The `FitShape` fields measured, in turn (a subset of `SHAPE_PARAMETERS`). The palm's
    margin (``palm_scale``) is not measured by default: our own renders' palms (a slab with
    rounded rims) read it 4-5 % thin in a power grasp, and the fit with it tracked worse
    there (1.03 -> 1.39 mm, seed 611)."""
    points: int = 5
    """Values per search (odd, >= 3), evenly spaced."""
    span: float = 0.1
    """Half-width of a search, relative to the parameter's current estimate."""
    search_span: float = 0.3
    """Half-width of the searches before the parameter is known (``min_frames``)."""
    min_frames: int = 3
    """Measurements per parameter before it counts as known (until every parameter is
    known, every offered fit is measured)."""
    every: int = 10
    """Once known, every ``every``-th offered fit is measured."""
    memory: int = 30
    """Measurements kept per parameter (their median is its estimate)."""
    hysteresis: float = 0.04
    """The tracker's fit is rebuilt when a parameter's estimate differs from the one it
    fits with by more than this fraction (our own renders read within 1-3 % of the
    model's outline; a change that small is left alone)."""
    offer_rms_px: float = 3.0
    """[px] fits of the tracker up to this rms are measured (a hand whose shape the
    model does not take is never fitted within the fit's acceptance)."""
    max_rms_px: float = 2.0
    """[px] a frame whose best value still leaves this rms is not measured (the pose is
    not explained)."""
    refits: int = 2
    """Warm fits per value (the pose adapts to the new shape)."""
    max_flexion: float = 0.4
    """[rad] a fit whose fingers (index..little) are flexed more than this on average (MCP
    and PIP) is not measured: in a fist the fingers overlap the palm and a thinner or
    narrower outline explains it about as well (our own power-grasp renders read
    thinner fingers there and tracked worse); open fingers show their width."""
    resolution: float = 0.005
    """Values are rounded to this (the fitters are cached by value)."""
    radius_range: tuple[float, float] = (0.6, 1.3)
    """(lowest, highest) ``radius_scale`` the estimate may take."""
    palm_range: tuple[float, float] = (0.3, 1.3)
    """(lowest, highest) ``palm_scale`` the estimate may take."""
    wrist_range: tuple[float, float] = (0.3, 1.0)
    """(lowest, highest) ``wrist_width`` the estimate may take."""

    def bounds(self, parameter: str) -> tuple[float, float]:
        """(lowest, highest) value of ``parameter`` (one of `SHAPE_PARAMETERS`)."""
        ranges = dict(zip(SHAPE_PARAMETERS, (self.radius_range, self.palm_range,
                                             self.wrist_range), strict=True))  # fmt: skip
        if parameter not in ranges:
            raise ConfigError(
                f"unknown shape parameter {parameter!r}; valid: {choices(SHAPE_PARAMETERS)}"
            )
        lo, hi = ranges[parameter]
        return float(lo), float(hi)

    def __post_init__(self) -> None:
        bad = sorted(set(self.parameters) - set(SHAPE_PARAMETERS))
        if bad or not self.parameters:
            raise ConfigError(
                f"shape parameters must be some of {choices(SHAPE_PARAMETERS)}, got "
                f"{self.parameters!r}"
            )
        for name in SHAPE_PARAMETERS:
            lo, hi = self.bounds(name)
            if not 0.0 < lo < hi:
                raise ConfigError(f"shape range of {name} must be 0 < low < high, got {(lo, hi)}")
        if self.points < 3 or self.points % 2 == 0:
            raise ConfigError(f"shape points must be odd and >= 3, got {self.points}")
        if not 0.0 < self.span <= self.search_span <= 0.5:
            raise ConfigError(
                f"0 < span <= search_span <= 0.5 needed, got {self.span}, {self.search_span}"
            )
        if self.min_frames < 1 or self.every < 1 or self.memory < self.min_frames:
            raise ConfigError(
                f"min_frames >= 1, every >= 1 and memory >= min_frames needed, got "
                f"{self.min_frames}, {self.every}, {self.memory}"
            )
        check_positive(self, ("max_flexion", "resolution", "max_rms_px", "offer_rms_px"), "shape ")
        check_at_least(self.hysteresis, 0.0, "shape hysteresis")
        check_at_least(self.refits, 1, "shape refits")


class ShapeSample(NamedTuple):
    """One frame's measurement of one shape parameter.

    Attributes:
        parameter: the `FitShape` field measured.
        value: the value of least rms silhouette residual.
        values: (P,) the values searched.
        rms_px: (P,) [px] the rms silhouette residual at each.
        pose: the fit at the searched value nearest ``value``.
    """

    parameter: str
    value: float
    values: np.ndarray
    rms_px: np.ndarray
    pose: HandPose


class HandShapeEstimator:
    """Online outline shape (`FitShape`) from silhouette fits (see the module
    docstring).

    Args:
        rig: the stereo rig of the silhouettes.
        config: estimate settings.
        fit: the tracker's fit settings (the searches fit without restarts).
        start: the shape to start from (default: the model's own, `FitShape()`).
    """

    def __init__(
        self,
        rig: StereoRig,
        config: HandShapeConfig | None = None,
        fit: ModelFitConfig | None = None,
        start: FitShape | None = None,
    ) -> None:
        self.rig = rig
        self.config = cfg = config or HandShapeConfig()
        self._fit_config = replace(
            fit or ModelFitConfig(), restart_rms_px=np.inf, search_rms_px=np.inf
        )
        self._start = start or FitShape()
        self._samples: dict[str, deque[float]] = {
            p: deque(maxlen=cfg.memory) for p in cfg.parameters
        }
        self._fitters: OrderedDict[tuple[object, ...], SilhouetteFitter] = OrderedDict()
        self._turn = 0
        self._offered = 0
        self._last = -(2**62)
        self._applied = self._start

    # ------------------------------------------------------------------ state
    @property
    def shape(self) -> FitShape:
        """The current estimate: each parameter's median once it has ``min_frames``
        measurements, the start's value before (one frame's reading does not rebuild the
        fit)."""
        return self._medians(self.config.min_frames)

    def _medians(self, least: int) -> FitShape:
        """The start with each parameter of at least ``least`` (>= 1) measurements at
        their median."""
        values = {
            p: float(np.median(np.asarray(s)))
            for p, s in self._samples.items()
            if len(s) >= max(least, 1)
        }
        return self._start._replace(**values)

    @property
    def known(self) -> bool:
        """Every parameter has at least ``config.min_frames`` measurements."""
        return all(len(s) >= self.config.min_frames for s in self._samples.values())

    def samples(self, parameter: str) -> np.ndarray:
        """(S,) the held measurements of ``parameter``, oldest first."""
        if parameter not in self._samples:
            raise ConfigError(
                f"shape parameter {parameter!r} is not measured; measured: "
                f"{choices(tuple(self._samples))}"
            )
        return np.asarray(self._samples[parameter], dtype=np.float64)

    def reset(self) -> None:
        """Forget every measurement (the fitters stay cached)."""
        for s in self._samples.values():
            s.clear()
        self._turn = 0
        self._offered = 0
        self._last = -(2**62)
        self._applied = self._start

    def wants(self) -> bool:
        """Whether the next offered fit will be measured."""
        return not self.known or self._offered - self._last >= self.config.every

    # ------------------------------------------------------------------ measuring
    def _fitter(self, model: HandModel, shape: FitShape) -> SilhouetteFitter:
        return cached_fitter(
            self._fitters,
            (id(model), *shape),
            lambda: SilhouetteFitter(self.rig, model, self._fit_config, shape),
            lambda f: f.model is model,
        )

    def grid(self, parameter: str, centre: float | None = None) -> np.ndarray:
        """(P,) the values a search of ``parameter`` around ``centre`` (default: the
        median of its readings held) tries: +-``span`` (+-``search_span`` while the parameter is not
        known), rounded to ``resolution``, within its range."""
        cfg = self.config
        c = float(getattr(self._medians(1), parameter)) if centre is None else float(centre)
        lo, hi = cfg.bounds(parameter)
        c = min(max(c, lo), hi)
        span = cfg.span if len(self._samples[parameter]) >= cfg.min_frames else cfg.search_span
        rel = np.linspace(-span, span, cfg.points)
        vals = np.clip(np.round(c * (1.0 + rel) / cfg.resolution) * cfg.resolution, lo, hi)
        return np.unique(vals)

    def measure(
        self,
        views: tuple[Silhouette, Silhouette],
        model: HandModel,
        pose: HandPose,
        parameter: str,
        values: np.ndarray | None = None,
    ) -> ShapeSample:
        """The value of ``parameter`` among ``values`` (default `grid`) that leaves the
        least rms silhouette residual, the other parameters at the medians of their
        readings held; each
        value's fit starts warm from ``pose`` (the tracker's fit of ``model``)."""
        vals = self.grid(parameter) if values is None else np.asarray(values, np.float64)
        base = self._medians(1)  # the searches go on from every reading held
        rms = np.full(len(vals), np.inf)
        poses: list[HandPose] = []
        for i, v in enumerate(vals):
            fitter = self._fitter(model, base._replace(**{parameter: float(v)}))
            p = pose
            r: FitResult | None = None
            for _ in range(self.config.refits):
                r = fitter.fit(views, p, warm=True)
                p = r.pose
            assert r is not None
            rms[i] = r.rms_px if np.isfinite(r.rms_px) else np.inf
            poses.append(p)
        i = int(np.argmin(rms))
        best = float(vals[i])
        if 0 < i < len(vals) - 1 and np.isfinite(rms[i - 1 : i + 2]).all():
            x = vals[i - 1 : i + 2] - vals[i]
            a, b, _ = np.polyfit(x, np.square(rms[i - 1 : i + 2]), 2)
            if a > 0.0:
                best = float(vals[i] + np.clip(-b / (2.0 * a), x[0], x[2]))
        return ShapeSample(parameter, best, vals, rms, poses[i])

    def offer(
        self, views: tuple[Silhouette, Silhouette], fit: FitResult, model: HandModel
    ) -> ShapeSample | None:
        """Offer one frame's fit (the silhouettes and the tracker's fit of them with
        ``model``): measured when the schedule wants it, the fit is within
        ``offer_rms_px`` and its fingers are open (``max_flexion``); the next parameter
        in turn is searched and its sample kept when the best value explains the
        silhouettes (``max_rms_px``). Returns the sample, or None when the frame was not
        measured or not kept."""
        if not (np.isfinite(fit.rms_px) and fit.rms_px <= self.config.offer_rms_px):
            return None
        if float(np.mean(np.asarray(fit.pose.angles)[FLEXION_ROWS])) > self.config.max_flexion:
            return None  # a closed hand: its outline does not show the fingers' width
        self._offered += 1
        if not self.wants():
            return None
        self._last = self._offered
        params = self.config.parameters
        parameter = params[self._turn % len(params)]
        self._turn += 1
        sample = self.measure(views, model, fit.pose, parameter)
        if not float(np.min(sample.rms_px)) <= self.config.max_rms_px:
            return None
        lo, hi = self.config.bounds(parameter)
        self._samples[parameter].append(float(np.clip(sample.value, lo, hi)))
        return sample

    def reshape(self) -> FitShape | None:
        """The shape the tracker should fit with from now on, or None (every parameter
        within ``hysteresis`` of the one it fits with)."""
        est, now = self.shape, self._applied
        off = max(abs(a / b - 1.0) for a, b in zip(est, now, strict=True))
        if off <= self.config.hysteresis:
            return None
        self._applied = est
        return est


__all__ = [
    "FITTERS_KEPT",
    "FLEXION_ROWS",
    "SHAPE_PARAMETERS",
    "HandShapeConfig",
    "HandShapeEstimator",
    "ShapeSample",
    "cached_fitter",
]
