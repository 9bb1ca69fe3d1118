"""The cold retry of a warm fit that misses (``restart_rms_px``): its starts refined in
turn up to the first that fits, its best polished only where it beats the warm fit."""

from __future__ import annotations

from typing import Any

import numpy as np

from handbridge.hand import HandModel, HandPose
from handbridge.stereo import default_rig
from handbridge.vision.model_fit import ModelFitConfig, SilhouetteFitter
from tests.test_vision_model_fit import _draw, _pose


def _counted(fitter: SilhouetteFitter) -> list[tuple[int, int]]:
    """Record each solver run of ``fitter``: (starts, iterations)."""
    runs: list[tuple[int, int]] = []
    run = fitter._run

    def counted(starts: list, q_init: Any, data: Any, iters: int, sig: Any = None) -> Any:
        runs.append((len(starts), iters))
        return run(starts, q_init, data, iters, sig)

    fitter._run = counted  # type: ignore[method-assign]
    return runs


def _cold_starts_refined(fitter: SilhouetteFitter, runs: list[tuple[int, int]]) -> int:
    return sum(n for n, iters in runs if iters == fitter.config.first_nfev)


def test_cold_retry_stops_at_the_first_start_that_fits() -> None:
    model = HandModel.default()
    truth = _pose(model)
    # the fingers open at the right wrist pose: the warm fit and its finger search miss,
    # the second-ranked generic posture fits
    start = HandPose(side="right", wrist_pose=truth.wrist_pose, angles=np.zeros(20))
    fitter = SilhouetteFitter(default_rig(), model)
    views = _draw(fitter, truth)
    runs = _counted(fitter)
    fit = fitter.fit(views, start, warm=True)
    assert fit.accepted
    assert fit.rms_px <= fitter.config.max_rms_px
    assert _cold_starts_refined(fitter, runs) == 2 < fitter.config.cold_per_frame
    # refining every start finds the same fit, at a higher cost
    every = SilhouetteFitter(default_rig(), model, ModelFitConfig(restart_stop_rms_px=0.0))
    runs_all = _counted(every)
    fit_all = every.fit(views, start, warm=True)
    assert _cold_starts_refined(every, runs_all) == every.config.cold_per_frame
    assert abs(fit_all.rms_px - fit.rms_px) < 1e-3
    assert fit.nfev < fit_all.nfev


def test_cold_retry_no_better_than_the_warm_fit_is_not_polished() -> None:
    model = HandModel.default()
    base = _pose(model)
    q = base.angles.copy()
    q[:4] = (0.9, 0.5, 0.5, model.couplings[0] * 0.5)
    truth = HandPose(side="right", wrist_pose=base.wrist_pose, angles=q)
    # every warm fit retried: from the truth the warm fit is the best there is, and none
    # of the generic postures comes as near in its iterations
    fitter = SilhouetteFitter(default_rig(), model, ModelFitConfig(restart_rms_px=0.0))
    views = _draw(fitter, truth)
    runs = _counted(fitter)
    fit = fitter.fit(views, truth, warm=True)
    assert _cold_starts_refined(fitter, runs) == fitter.config.cold_per_frame
    assert all(iters != 2 * fitter.config.first_nfev for _, iters in runs)  # no polish
    alone = SilhouetteFitter(default_rig(), model, ModelFitConfig(restart_rms_px=100.0))
    warm = alone.fit(views, truth, warm=True)
    assert fit.rms_px == warm.rms_px
    assert np.array_equal(fit.pose.angles, warm.pose.angles)


def test_restart_stop_level_is_validated() -> None:
    import pytest

    from handbridge.errors import ConfigError

    with pytest.raises(ConfigError, match="restart_stop_rms_px"):
        ModelFitConfig(restart_stop_rms_px=-0.1)


def test_a_missed_prediction_is_retried_from_the_last_fit_before_any_cold_retry() -> None:
    model = HandModel.default()
    truth = _pose(model)
    fitter = SilhouetteFitter(default_rig(), model)
    views = _draw(fitter, truth)
    # the last fit is the truth; the constant-velocity prediction overshot (the hand
    # stopped): 3 cm further on, the fingers opened
    w = truth.wrist_pose.copy()
    w[:3, 3] += (0.03, -0.02, 0.0)
    predicted = HandPose(side="right", wrist_pose=w, angles=0.3 * truth.angles)
    runs = _counted(fitter)
    fit = fitter.fit(views, predicted, warm=True, prior=truth)
    assert fit.accepted
    assert _cold_starts_refined(fitter, runs) == 0
    tips = model.forward(truth)[[4, 8, 12, 16, 20]]
    assert np.median(np.linalg.norm(fit.tips - tips, axis=1)) < 0.004
    # without the retry from the last fit (nor the warm start picked between the two:
    # `warm_start_pick`) the prediction's miss goes to the cold retry
    unpicked = ModelFitConfig(restart_from_prior=False, warm_start_pick=False)
    cold = SilhouetteFitter(default_rig(), model, unpicked)
    runs_cold = _counted(cold)
    slow = cold.fit(views, predicted, warm=True, prior=truth)
    assert _cold_starts_refined(cold, runs_cold) > 0
    assert fit.nfev < slow.nfev
    # where the fit from the last one is not accepted either, the cold retry follows
    strict_cfg = ModelFitConfig(max_rms_px=0.05, warm_start_pick=False)
    strict = SilhouetteFitter(default_rig(), model, strict_cfg)
    runs_strict = _counted(strict)
    missed = strict.fit(views, predicted, warm=True, prior=truth)
    assert not missed.accepted and missed.rms_px <= strict.config.restart_rms_px
    assert _cold_starts_refined(strict, runs_strict) > 0
