"""The fit's solver: Jacobians only where a step needs them, the same fit as evaluating
one with every trial step (the recorded two-hand fits replay bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.vision.model_fit.geometry import _FREE
from handbridge.vision.model_fit.residuals import (
    _n_silhouette,
    _residuals_jacobian,
    _robust_cost,
    fit_views,
)
from handbridge.vision.model_fit.solver import _lm_fit, _solve_spd
from tests.test_vision_model_fit import _thumb_far_off


def _eager_lm(x0, lo, hi, iters, loss, terms, hand, cameras, views):  # type: ignore[no-untyped-def]
    """The solver's iteration with a Jacobian at every trial step (but the last
    iteration's): (x, rms, residual evaluations, Jacobians)."""
    n_sil = _n_silhouette(hand, views)
    m = n_sil + 36
    res, jac = np.empty(m), np.empty((m, 21))
    res_n, jac_n = np.empty(m), np.empty((m, 21))
    x = np.minimum(np.maximum(x0, lo), hi)
    _residuals_jacobian(x, terms, hand, cameras, views, True, res, jac)
    cost = _robust_cost(res, n_sil, loss)
    nfev = njac = 1
    lam, gain, wts = 1e-3, 0.0, np.ones(m)
    for it in range(iters):
        more = it < iters - 1
        if loss > 0.0:
            wts[:n_sil] = 1.0 / (1.0 + (res[:n_sil] / loss) ** 2)
        sw = np.sqrt(wts)
        jw = jac * sw[:, None]
        a, g = jw.T @ jw, jw.T @ (res * sw)
        improved = False
        for _ in range(4):
            aa = a.copy()
            aa[np.diag_indices(21)] += lam * (np.diag(a) + 1e-9)
            xn = np.minimum(np.maximum(x + _solve_spd(aa, -g), lo), hi)
            _residuals_jacobian(xn, terms, hand, cameras, views, more, res_n, jac_n)
            nfev += 1
            njac += int(more)
            cn = _robust_cost(res_n, n_sil, loss)
            if cn < cost:
                improved, gain, x, cost = True, cost - cn, xn, cn
                res[:] = res_n
                jac[:, :] = jac_n
                lam = max(lam * 0.3, 1e-7)
                break
            lam *= 8.0
        if not improved or gain <= 1e-4 * cost:
            break
    return x, float(np.sqrt(np.sum(res[:n_sil] ** 2) / n_sil)), nfev, njac


@pytest.mark.parametrize(("loss", "iters"), [(0.0, 8), (1.5, 12)])
def test_solver_spares_the_jacobians_of_rejected_steps(loss: float, iters: int) -> None:
    _, fitter, _, views, start = _thumb_far_off()
    lo, hi = fitter._bounds
    kv = fit_views(views)
    w = start.wrist_pose
    rng = np.random.default_rng(5)
    spared = 0
    for _ in range(8):
        # the wrist turned and moved off the drawn hand, the fingers off: fits of many
        # iterations, some of whose trial steps are rejected
        x0 = np.concatenate(
            [rng.normal(0.0, 0.15, 3), w[:3, 3] + rng.normal(0.0, 0.008, 3), start.angles[_FREE]]
        )
        x0[6:] = np.clip(x0[6:] + rng.normal(0.0, 0.3, 15), fitter._lo, fitter._hi)
        terms = fitter._terms(w[:3, :3], x0.copy(), np.zeros((5, 3)), np.zeros(5, bool))
        args = (x0, lo, hi, iters, loss, terms, fitter._hand, fitter._cameras, kv)
        x, rms, nfev, njac = _lm_fit(*args)
        x_ref, rms_ref, nfev_ref, njac_ref = _eager_lm(*args)
        # the same fit from the same trial steps (numpy's sums here, the kernel's there)
        assert np.allclose(x, x_ref, rtol=0.0, atol=1e-6)
        assert abs(rms - rms_ref) <= 1e-6
        assert nfev == nfev_ref
        assert njac <= njac_ref
        spared += njac_ref - njac
    # fewer Jacobians: a rejected later trial step evaluates the residuals alone
    assert spared > 0


def test_finger_search_builds_its_grid_once(monkeypatch: pytest.MonkeyPatch) -> None:
    _, fitter, _, views, start = _thumb_far_off()
    first = fitter.fit(views, start, warm=True)

    def rebuilt(self: object) -> None:
        raise AssertionError("the finger grid was rebuilt for a search")

    # the grid depends only on the limits: made with the fitter, not per search
    monkeypatch.setattr(type(fitter), "_variants", rebuilt)
    again = fitter.fit(views, start, warm=True)
    assert first.nfev > 163  # the search ran (its batch counts as evaluations)
    assert np.array_equal(again.keypoints, first.keypoints)
