"""The fit's Jacobian is block sparse: a finger's angles move only that finger's model
points (`_point_fingers`, built once per model: `CapsuleModel.fingers`), so the
residual kernel chains each point through the wrist's six parameters and its own
finger's three, and the rest stays zero."""

from __future__ import annotations

import numpy as np

from handbridge.vision.model_fit.geometry import (
    _FREE,
    _finger_rows,
    _hand_points,
    _point_fingers,
)
from handbridge.vision.model_fit.residuals import _n_silhouette, _residuals_jacobian, fit_views
from tests.test_vision_model_fit import _thumb_far_off


def _random_x(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(21,) parameters: a small rotation, a wrist position, angles within the limits."""
    q = lo + (hi - lo) * rng.uniform(0.05, 0.95, 15)
    return np.concatenate([rng.normal(0.0, 0.2, 3), [0.0, 0.0, 0.45], q])


def test_point_fingers_are_the_points_each_finger_moves() -> None:
    _, fitter, _, _, _ = _thumb_far_off()
    hand = fitter._hand
    n_u = len(hand.u)
    own = _point_fingers(n_u)
    rng = np.random.default_rng(3)
    moved_by = np.zeros((len(own), 5), bool)
    for _ in range(6):
        x = _random_x(rng, fitter._lo, fitter._hi)
        hp = np.empty((len(own), 3))
        _hand_points(x, hand, -1, hp)
        for j in range(15):
            xp = x.copy()
            xp[6 + j] += 0.05
            hq = np.empty_like(hp)
            _hand_points(xp, hand, -1, hq)
            moved_by[:, j // 3] |= np.any(hq != hp, axis=1)
            # the finger's own points alone, as the full build writes them
            part = np.full_like(hp, np.nan)
            _hand_points(xp, hand, j // 3, part)
            rows = _finger_rows(n_u, j // 3)
            assert np.array_equal(part[rows], hq[rows])
    # a point moves with at most one finger: the one `_point_fingers` names
    assert np.all(moved_by.sum(axis=1) <= 1)
    for f in range(5):
        assert np.all(own[moved_by[:, f]] == f)
        assert set(np.flatnonzero(own == f)) == set(_finger_rows(n_u, f).tolist())
    # every palm point stays put when the fingers move; every finger moves its tip
    assert not moved_by[own == -1].any()
    assert moved_by[len(own) - 5 :].diagonal().all()
    assert (own == -1).sum() == 2 * 13 + 13  # 13 palm capsules' ends, 13 palm samples
    # the model carries both tables, built once (the kernels index by them)
    assert np.array_equal(hand.fingers, own)
    for f in range(5):
        assert np.array_equal(hand.finger_rows[f], _finger_rows(n_u, f))


def test_jacobian_rows_have_no_other_fingers_columns() -> None:
    _, fitter, _, views, start = _thumb_far_off()
    hand, kv = fitter._hand, fit_views(views)
    m = _n_silhouette(hand, kv) + 36
    rng = np.random.default_rng(11)
    w = start.wrist_pose
    tips = np.zeros((5, 3))
    seen = np.ones(5, bool)
    nonzero = np.zeros(21, bool)
    for _ in range(5):
        x = np.concatenate([rng.normal(0.0, 0.05, 3), w[:3, 3], start.angles[_FREE]])
        x[6:] = np.clip(x[6:] + rng.normal(0.0, 0.2, 15), fitter._lo, fitter._hi)
        terms = fitter._terms(w[:3, :3], x.copy(), tips, seen)
        res, jac = np.empty(m), np.full((m, 21), np.nan)
        _residuals_jacobian(x, terms, hand, fitter._cameras, kv, True, res, jac)
        assert np.all(np.isfinite(jac))
        res0, jac0 = np.empty(m), np.empty((1, 21))
        _residuals_jacobian(x, terms, hand, fitter._cameras, kv, False, res0, jac0)
        assert np.array_equal(res, res0)  # the residuals do not depend on the Jacobian
        # each silhouette row: the wrist and at most one finger's three columns
        sil = jac[: m - 36, 6:].reshape(-1, 5, 3)
        assert np.all((np.abs(sil).sum(axis=2) > 0).sum(axis=1) <= 1)
        # each tip's rows: the wrist and its own finger only
        tip = jac[m - 15 :, 6:].reshape(5, 3, 5, 3)
        for f in range(5):
            others = np.delete(tip[f], f, axis=1)
            assert np.all(others == 0.0)
            assert np.abs(tip[f, :, f]).sum() > 0
        nonzero |= np.abs(jac[: m - 36]).sum(axis=0) > 0
    assert nonzero.all()  # every parameter moves some silhouette residual
