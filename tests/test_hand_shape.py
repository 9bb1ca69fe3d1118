"""Online hand shape: the outline's radii, palm margin and wrist width measured from fits."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import TIP_INDICES, HandModel, HandPose
from handbridge.stereo import default_rig
from handbridge.vision import TrackerConfig
from handbridge.vision.hand_shape import SHAPE_PARAMETERS, HandShapeConfig, HandShapeEstimator
from handbridge.vision.hand_size import HandSizeConfig
from handbridge.vision.model_fit import FitShape, Silhouette, SilhouetteFitter, prepare_silhouette

_TIPS = list(TIP_INDICES)


def _pose(model: HandModel, rng: np.random.Generator, flex: float = 1.0) -> HandPose:
    """A hand a little flexed (``flex`` times), palm toward the cameras, about 0.5 m
    away, moved and opened at random."""
    q = np.zeros(20)
    for f in range(1, 5):
        q[4 * f + 1] = 0.3 * flex
        q[4 * f + 2] = 0.45 * flex
        q[4 * f + 3] = model.couplings[f] * 0.45 * flex
    q[1] = 0.3
    w = np.eye(4)
    w[:3, :3] = np.column_stack([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)])
    w[:3, 3] = np.array([0.06, 0.08, 0.5]) + rng.normal(0.0, 0.01, 3)
    return HandPose(side="right", wrist_pose=w, angles=q * rng.uniform(0.3, 1.0))


def _draw(fitter: SilhouetteFitter, pose: HandPose) -> tuple[Silhouette, Silhouette]:
    """Both views' silhouettes of ``fitter``'s capsule outline (its own shape): the
    pixels within half a pixel of the projected capsules (the pixel contour then lies on
    the outline, not half a pixel inside it)."""
    kp = fitter.model.forward(pose)
    out = []
    for k in range(2):
        uv = fitter.rig.project(kp)[k]
        lo = np.floor(uv.min(axis=0) - 40).astype(int)
        hi = np.ceil(uv.max(axis=0) + 40).astype(int)
        xs, ys = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]))
        pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
        _, d = fitter.nearest_primitives(kp, pts, k)
        mask = (d <= 0.5).reshape(xs.shape)
        cs, _ = cv2.findContours(mask.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        contour = max(cs, key=len)[:, 0].astype(float) + lo
        out.append(prepare_silhouette(mask, lo, contour, 64, scale=2))
    return out[0], out[1]


def _drift(
    model: HandModel, shape: FitShape, views: tuple[Silhouette, Silhouette], pose: HandPose
) -> float:
    """[m] median tip error of three warm fits with ``shape`` started at the true pose."""
    fitter = SilhouetteFitter(default_rig(), model, shape=shape)
    p = pose
    for _ in range(3):
        r = fitter.fit(views, p, warm=True)
        p = r.pose
    return float(np.median(np.linalg.norm(r.tips - model.forward(pose)[_TIPS], axis=1)))


def _estimate(
    true_shape: FitShape,
    frames: int = 12,
    flex: float = 1.0,
    parameters: tuple[str, ...] = SHAPE_PARAMETERS,
) -> tuple[HandShapeEstimator, list]:
    """The estimate after ``frames`` fits (warm from the true pose, the model's own
    outline) of silhouettes drawn with ``true_shape`` (fingers ``flex`` times as
    flexed as `_pose`'s), measuring ``parameters``."""
    rig, model = default_rig(), HandModel.default()
    drawer = SilhouetteFitter(rig, model, shape=true_shape)
    est = HandShapeEstimator(rig, HandShapeConfig(parameters=parameters, every=1))
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(frames):
        pose = _pose(model, rng, flex)
        views = _draw(drawer, pose)
        fit = SilhouetteFitter(rig, model, shape=est.shape).fit(views, pose, warm=True)
        est.offer(views, fit, model)
        seen.append((views, pose))
    return est, seen


def test_shape_estimate_recovers_thinner_fingers_and_the_fit_stops_drifting() -> None:
    true_shape = FitShape(radius_scale=0.8)
    est, seen = _estimate(true_shape, parameters=HandShapeConfig().parameters)
    shape = est.shape
    assert abs(shape.radius_scale - 0.8) < 0.03
    assert shape.palm_scale == 1.0  # not measured by default
    assert abs(shape.wrist_width - 0.8) < 0.04
    model = HandModel.default()
    for views, pose in seen[:2]:
        # the model's own (thicker) fingers drift from the true pose; the measured ones do not
        assert _drift(model, FitShape(), views, pose) > 0.003
        assert _drift(model, shape, views, pose) < 0.0015


def test_shape_estimate_recovers_a_narrow_palm_and_wrist() -> None:
    est, _ = _estimate(FitShape(radius_scale=0.8, palm_scale=0.6, wrist_width=0.55))
    shape = est.shape
    assert abs(shape.radius_scale - 0.8) < 0.03
    assert abs(shape.palm_scale - 0.6) < 0.06
    assert abs(shape.wrist_width - 0.55) < 0.05
    assert est.known


def test_a_closed_hand_is_not_measured() -> None:
    """Fingers over the palm hide their width: a fist's outline is left unmeasured."""
    est, _ = _estimate(FitShape(radius_scale=0.8), frames=3, flex=5.0)
    assert all(len(est.samples(p)) == 0 for p in est.config.parameters)
    assert est.shape == FitShape() and est.reshape() is None


def test_the_models_own_outline_is_left_as_it_is() -> None:
    est, _ = _estimate(FitShape())
    shape = est.shape
    assert abs(shape.radius_scale - 1.0) < 0.03
    assert abs(shape.palm_scale - 1.0) < 0.05
    assert abs(shape.wrist_width - 0.8) < 0.04
    # within the hysteresis of the model's own: the tracker's fit is not rebuilt
    assert est.reshape() is None


def test_reshape_hysteresis_and_schedule() -> None:
    est = HandShapeEstimator(default_rig(), HandShapeConfig(parameters=("radius_scale",)))
    assert est.reshape() is None and est.wants() and not est.known
    est._samples["radius_scale"].extend([0.9, 0.9, 0.9])
    assert est.known
    new = est.reshape()
    assert new is not None and new.radius_scale == pytest.approx(0.9)
    assert est.reshape() is None  # applied: no second rebuild
    est.reset()
    assert est.shape == FitShape() and not est.known
    assert est.grid("radius_scale").min() >= 0.6  # bounded by radius_range


def test_bad_shape_settings_raise() -> None:
    with pytest.raises(ConfigError, match="shape parameters must be some of"):
        HandShapeConfig(parameters=("finger_length",))
    with pytest.raises(ConfigError, match="radius_scale"):
        HandShapeConfig(radius_range=(1.2, 0.8))
    with pytest.raises(ConfigError, match="points must be odd"):
        HandShapeConfig(points=4)
    with pytest.raises(ConfigError, match="span"):
        HandShapeConfig(span=0.4, search_span=0.2)
    with pytest.raises(ConfigError, match="unknown shape parameter"):
        HandShapeConfig().bounds("thumb")
    with pytest.raises(ConfigError, match="not measured"):
        HandShapeEstimator(default_rig(), HandShapeConfig(parameters=("palm_scale",))).samples(
            "radius_scale"
        )


def test_tracker_measures_the_shape_with_the_size_when_asked() -> None:
    from handbridge.vision import HandTracker

    rig = default_rig()
    size = HandSizeConfig(shape=HandShapeConfig())
    on = HandTracker(rig, TrackerConfig(estimate_size=True, size=size))
    off = HandTracker(rig, TrackerConfig(estimate_size=True))
    assert on.shaper is not None and off.shaper is None
    assert HandTracker(rig, TrackerConfig(size=size)).shaper is None  # no size estimate
    # the shape reaches the fit, survives a rescale, and the size searches fit with it
    thin = FitShape(radius_scale=0.8, wrist_width=0.6)
    assert on._fit is not None and on.sizer is not None
    on._fit.set_shape(thin)
    on.sizer.set_shape(thin)
    on.set_model(on.model.scaled(0.2))
    assert on._fit.fitter.shape == thin and on._fit.fitter.model.hand_length == 0.2
    assert on.sizer._fitter(0.19).shape == thin
