"""The finger search's batch of variant costs: the shared residuals reused, the same
costs as evaluating every variant in full."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.hand import TIP_INDICES, HandModel
from handbridge.stereo import default_rig
from handbridge.vision.model_fit import ModelFitConfig, SilhouetteFitter
from handbridge.vision.model_fit import fitter as fitter_module
from handbridge.vision.model_fit.geometry import _FREE
from handbridge.vision.model_fit.residuals import _silhouette_costs, fit_views
from handbridge.vision.model_fit.variant_costs import _finger_variant_costs
from tests.test_vision_model_fit import _draw, _pose, _thumb_far_off


def _variant_batch(fitter: SilhouetteFitter, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The base ``x`` and its finger-grid variants (as the finger search builds them)
    with the finger each one varies (-1 for the base), shuffled."""
    xs, fingers = [x[None]], [np.full(1, -1)]
    for f, (cols, grid) in enumerate(fitter._variants()):
        v = np.repeat(x[None], len(grid), axis=0)
        v[:, cols] = grid
        xs.append(v)
        fingers.append(np.full(len(grid), f))
    xb, fb = np.concatenate(xs), np.concatenate(fingers)
    order = np.random.default_rng(3).permutation(len(xb))
    return np.ascontiguousarray(xb[order]), fb[order]


@pytest.mark.parametrize("loss", [0.0, 1.5])
def test_variant_costs_equal_full_evaluations(loss: float) -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model, ModelFitConfig(loss_scale_px=loss))
    truth = _pose(model)
    views = _draw(fitter, truth, samples=96)
    w = truth.wrist_pose
    # a start off the drawn hand: the thumb across the palm, the wrist moved
    q = truth.angles.copy()
    q[:4] = (1.2, 1.0, 1.0, model.couplings[0] * 1.0)
    x = np.concatenate([[0.02, -0.01, 0.03], w[:3, 3] + (0.004, -0.003, 0.002), q[_FREE]])
    x[6:] = np.clip(x[6:], fitter._lo, fitter._hi)
    xb, fb = _variant_batch(fitter, x)
    tips = model.forward(truth)[list(TIP_INDICES)]
    seen = np.array([True, False, True, False, True])
    terms = fitter._terms(w[:3, :3], x.copy(), tips, seen)
    kv = fit_views(views)
    args = (terms, fitter._hand, fitter._cameras, kv)
    full = _silhouette_costs(xb, loss, *args)
    fast = _finger_variant_costs(x, xb, fb, loss, *args)
    assert len(set(fb.tolist())) == 6 and len(xb) > 100
    assert np.allclose(fast, full, rtol=1e-12, atol=0.0)
    # the costs differ between variants (the search has something to rank)
    assert np.ptp(full) > 0.1 * full.min()


def test_variant_costs_with_a_hand_partly_out_of_view_and_no_contour_near() -> None:
    model = HandModel.default()
    fitter = SilhouetteFitter(default_rig(), model)
    truth = _pose(model)
    views = _draw(fitter, truth, samples=48)
    w = truth.wrist_pose
    # the hand moved far to the side: much of it beyond the image, nothing near the contour
    x = np.concatenate([[0.0, 0.0, 0.0], w[:3, 3] + (0.25, 0.0, -0.1), truth.angles[_FREE]])
    xb, fb = _variant_batch(fitter, x)
    terms = fitter._terms(w[:3, :3], x.copy(), np.zeros((5, 3)), np.zeros(5, bool))
    args = (terms, fitter._hand, fitter._cameras, fit_views(views))
    full = _silhouette_costs(xb, 0.0, *args)
    fast = _finger_variant_costs(x, xb, fb, 0.0, *args)
    assert np.all(np.isfinite(full))
    assert np.allclose(fast, full, rtol=1e-12, atol=0.0)


def test_finger_search_takes_the_same_fit_as_with_full_evaluations(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _, fitter, _, views, start = _thumb_far_off()
    fast = fitter.fit(views, start, warm=True)
    calls: list[int] = []

    def full(x, xb, fingers, loss, terms, hand, cams, kv):  # type: ignore[no-untyped-def]
        calls.append(len(xb))
        return _silhouette_costs(xb, loss, terms, hand, cams, kv)

    monkeypatch.setattr(fitter_module, "_finger_variant_costs", full)
    slow = fitter.fit(views, start, warm=True)
    assert calls  # the search ran
    assert slow.rms_px == fast.rms_px
    assert np.array_equal(slow.pose.wrist_pose, fast.pose.wrist_pose)
    assert np.array_equal(slow.pose.angles, fast.pose.angles)
