"""A warm fit's start: the prediction or its prior's centre (the last fit), whichever
has the lower starting silhouette cost (``warm_start_pick``); the retry from the prior
then starts from the other one."""

from __future__ import annotations

from typing import Any

import numpy as np

from handbridge.hand import HandModel, HandPose
from handbridge.stereo import default_rig
from handbridge.vision.model_fit import ModelFitConfig, SilhouetteFitter
from tests.test_vision_model_fit import _draw, _pose


def _starts(fitter: SilhouetteFitter) -> list[tuple[np.ndarray, int]]:
    """Record each solver run of ``fitter``: (its first start's position [m], iterations)."""
    runs: list[tuple[np.ndarray, int]] = []
    run = fitter._run

    def counted(starts: list, q_init: Any, data: Any, iters: int, sig: Any = None) -> Any:
        runs.append((np.array(starts[0][1]), iters))
        return run(starts, q_init, data, iters, sig)

    fitter._run = counted  # type: ignore[method-assign]
    return runs


def _overshot(truth: HandPose, shift: tuple[float, float, float]) -> HandPose:
    """A prediction past ``truth``: the wrist moved by ``shift`` [m], the fingers flexed on."""
    w = truth.wrist_pose.copy()
    w[:3, 3] += shift
    q = truth.angles.copy()
    q[5:] = np.minimum(q[5:] + 0.4, 1.4)
    return HandPose(side=truth.side, wrist_pose=w, angles=q)


def test_a_prediction_past_a_stop_starts_the_fit_at_the_last_fit() -> None:
    model = HandModel.default()
    truth = _pose(model)
    fitter = SilhouetteFitter(default_rig(), model)
    views = _draw(fitter, truth)
    # the hand stopped: the last fit is where it is, the prediction 3 cm past it
    pred = _overshot(truth, (0.03, -0.02, 0.0))
    runs = _starts(fitter)
    fit = fitter.fit(views, pred, warm=True, prior=truth)
    assert fit.accepted
    # one run, from the last fit: no retry from it after a miss from the prediction
    assert len(runs) == 1 and runs[0][1] == fitter.config.max_nfev
    assert np.allclose(runs[0][0], truth.wrist_pose[:3, 3])
    # the same fit as one started there, the two starting costs counted
    there = SilhouetteFitter(default_rig(), model).fit(views, truth, warm=True, prior=truth)
    assert fit.rms_px == there.rms_px
    assert np.array_equal(fit.pose.angles, there.pose.angles)
    assert fit.nfev == there.nfev + 2


def test_a_good_prediction_is_kept_and_the_retry_starts_at_the_last_fit() -> None:
    model = HandModel.default()
    truth = _pose(model)
    fitter = SilhouetteFitter(default_rig(), model)
    views = _draw(fitter, truth)
    # the hand moved on: the prediction is where it is, the last fit 3 cm behind
    last = _overshot(truth, (-0.03, 0.02, 0.0))
    runs = _starts(fitter)
    fit = fitter.fit(views, truth, warm=True, prior=last)
    assert np.allclose(runs[0][0], truth.wrist_pose[:3, 3])
    unpicked = ModelFitConfig(warm_start_pick=False)
    plain = SilhouetteFitter(default_rig(), model, unpicked).fit(
        views, truth, warm=True, prior=last
    )
    assert fit.rms_px == plain.rms_px
    assert np.array_equal(fit.pose.angles, plain.pose.angles)
    # a miss from the picked start retries from the other: here the prediction
    strict = SilhouetteFitter(default_rig(), model, ModelFitConfig(restart_rms_px=0.0))
    runs = _starts(strict)
    strict.fit(views, last, warm=True, prior=truth)
    assert np.allclose(runs[0][0], truth.wrist_pose[:3, 3])
    assert np.allclose(runs[1][0], last.wrist_pose[:3, 3])
    assert runs[1][1] == strict.config.max_nfev
