"""The one-call QP kernel (`qp_problem`, `row_bounds`) builds bit for bit what the separate
kernels and numpy built before (tip errors, Jacobian, Hessian, gradient, box bounds with
held dofs, the collision rows' bounds)."""

from __future__ import annotations

import mujoco
import numpy as np
from conftest import require_menagerie

from handbridge.retarget import build_retargeter, config_for
from handbridge.retarget.qp_kernels import (
    JointLayout,
    QPState,
    QPWeights,
    qp_problem,
    qp_terms,
    row_bounds,
    site_jacobian,
    step_bounds,
)


def test_qp_problem_equals_the_separate_kernels() -> None:
    require_menagerie()
    r = build_retargeter(config_for("allegro", "right"))
    model, data = r.configuration.model, r.configuration.data
    rng = np.random.default_rng(3)
    lower, upper = model.jnt_range.T.copy()
    joints = JointLayout.of(model)
    sites = np.array(r._ik_sites, dtype=np.int64)
    body = model.site_bodyid[sites].astype(np.int64)
    nv, k = model.nv, len(sites)
    w = QPWeights(delta=0.01, cost2=4.0, reg=0.05, posture2=0.01, gain=0.95)
    for trial in range(5):
        data.qpos[:] = rng.uniform(lower, upper)
        mujoco.mj_kinematics(model, data)
        targets = data.site_xpos[sites] + rng.normal(0, 0.02, (k, 3))
        q0 = rng.uniform(lower, upper)
        lo, hi = data.qpos - 0.2, data.qpos + 0.2
        held = rng.random(nv) < 0.4 if trial else np.zeros(nv, dtype=np.bool_)
        radius = 0.1 + 0.05 * trial
        # The separate kernels, as the IK step called them before.
        err0 = (data.site_xpos[sites] - targets).reshape(-1)
        jac0 = np.zeros((3 * k, nv))
        site_jacobian(data.site_xpos[sites], body, joints, data.xaxis, data.xanchor, jac0)
        hess0, grad0 = np.zeros((nv, nv)), np.zeros(nv)
        qp_terms(jac0, err0, w.delta, w.cost2, w.reg, w.posture2, data.qpos, q0, hess0, grad0)
        bl0, bu0 = np.full(nv + 3, 7.0), np.full(nv + 3, 7.0)
        step_bounds(data.qpos, lower, upper, lo, hi, w.gain, radius, bl0, bu0)
        bl0[:nv][held] = 0.0
        bu0[:nv][held] = 0.0
        dist = rng.normal(0.002, 0.003, 3)
        bu0[nv:] = 0.5 * np.maximum(dist - 0.002, 0)
        bl0[nv:] = -1e30
        # The one call (buffers dirty: it must overwrite them).
        tips, err = np.full((k, 3), 9.0), np.full(3 * k, 9.0)
        jac, hess, grad = np.full((3 * k, nv), 9.0), np.full((nv, nv), 9.0), np.full(nv, 9.0)
        bl, bu = np.full(nv + 3, 7.0), np.full(nv + 3, 7.0)
        sense = np.full(nv + 3, 5, dtype=np.intc)
        state = QPState(data.site_xpos, data.xaxis, data.xanchor, data.qpos)
        qp_problem(state, sites, body, targets, joints, q0, lower, upper, lo, hi, held, w,
                   radius, tips, err, jac, hess, grad, bl, bu)  # fmt: skip
        row_bounds(dist, 0.5, 0.002, nv, bl, bu, sense)
        assert np.array_equal(tips, data.site_xpos[sites])
        assert np.array_equal(err, err0)
        assert np.array_equal(jac, jac0)
        assert np.array_equal(hess, hess0)
        assert np.array_equal(grad, grad0)
        assert np.array_equal(bl, bl0)
        assert np.array_equal(bu, bu0)
        assert np.all(sense[nv:] == 0) and np.all(sense[:nv] == 5)
        assert held.sum() == 0 or np.all(bl[:nv][held] == 0.0)
