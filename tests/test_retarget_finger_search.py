"""The per-finger solve and global search: kinematics against MuJoCo, reachable targets,
escape from poor basins, and the retargeter with it against the QP-only path."""

from __future__ import annotations

import dataclasses
from functools import cache

import mujoco
import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.retarget import FingertipRetargeter, build_retargeter, config_for
from handbridge.retarget.finger_search import FingerSearch

HANDS = [("allegro", "right"), ("leap", "right"), ("shadow", "right"), ("shadow", "left")]


@cache
def _retargeter(robot: str, side: str) -> FingertipRetargeter:
    require_menagerie()
    r = build_retargeter(config_for(robot, side))  # type: ignore[arg-type]
    assert isinstance(r, FingertipRetargeter)
    return r


def _random_qpos(r: FingertipRetargeter, rng: np.random.Generator) -> np.ndarray:
    """A random IK-model qpos inside the limits that keeps the config's couplings."""
    m = r.ik_robot.model
    qpos = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
    assert r._search is not None
    r._search.write(r._search.params(qpos), qpos)  # coupled joints follow their leaders
    return np.clip(qpos, m.jnt_range[:, 0], m.jnt_range[:, 1])


@pytest.mark.parametrize(("robot", "side"), HANDS)
def test_kinematics_match_mujoco(robot: str, side: str, rng: np.random.Generator) -> None:
    """Tips and their Jacobians (through the couplings) equal mj_kinematics / mj_jacSite."""
    r = _retargeter(robot, side)
    search = r._search
    assert search is not None, "every shipped hand has fingers that share no joint"
    m = r.ik_robot.model
    data = mujoco.MjData(m)
    for _ in range(20):
        data.qpos[:] = _random_qpos(r, rng)
        mujoco.mj_kinematics(m, data)
        np.testing.assert_allclose(search.tips(data.qpos), data.site_xpos[r._ik_sites], atol=1e-12)
        mujoco.mj_comPos(m, data)
        z = search.params(data.qpos)
        for f, site in enumerate(r._ik_sites):
            jacp = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, data, jacp, None, int(site))
            n = int(search.n_joint[f])
            expected = np.zeros((3, int(search.n_param[f])))
            for k in range(n):  # chain rule through q = ratio * z + offset
                p = int(search.param[f, k])
                expected[:, p] += search.kin[f, k, 7] * jacp[:, search.qpos_adr[f, k]]
            pos = np.zeros(3)
            jac = np.zeros_like(expected)
            from handbridge.retarget.finger_search import _finger_tip

            _finger_tip(
                search.kin[f],
                search.param[f],
                search.p0[f],
                n,
                z[f, : jac.shape[1]],
                pos,
                jac,
                np.zeros((n, 6)),
            )
            np.testing.assert_allclose(jac, expected, atol=1e-12)


@pytest.mark.parametrize(("robot", "side"), HANDS)
def test_reachable_targets_are_reached(robot: str, side: str, rng: np.random.Generator) -> None:
    """Tips of a random pose, solved from the neutral pose without a speed limit: inside
    the limits, couplings kept, most fingers exact; a finger whose neutral basin ends
    against a limit near the target stays there when that is within the search's margin
    (2 mm: the hysteresis of a move to another basin)."""
    r = _retargeter(robot, side)
    search = r._search
    assert search is not None
    m = r.ik_robot.model
    data = mujoco.MjData(m)
    worst = []
    for _ in range(30):
        data.qpos[:] = _random_qpos(r, rng)
        mujoco.mj_kinematics(m, data)
        targets = data.site_xpos[r._ik_sites].copy()
        z, err, _, _, _ = search.solve(r._q0_ik, targets, posture_cost=0.0)
        qpos = r._q0_ik.copy()
        search.write(z, qpos)
        assert np.all(qpos >= m.jnt_range[:, 0] - 1e-12) and np.all(
            qpos <= m.jnt_range[:, 1] + 1e-12
        )
        for c in r.config.couplings:
            a, b = m.jnt_qposadr[m.joint(c.joint).id], m.jnt_qposadr[m.joint(c.follows).id]
            assert qpos[a] == pytest.approx(c.ratio * qpos[b] + c.offset, abs=1e-12)
        np.testing.assert_allclose(np.linalg.norm(search.tips(qpos) - targets, axis=1), err)
        assert err.max() <= 0.002
        worst.append(err.max())
    assert np.median(worst) < 1e-5


@pytest.mark.parametrize(("robot", "side"), [("allegro", "right"), ("leap", "right")])
def test_search_escapes_a_poor_basin(robot: str, side: str, rng: np.random.Generator) -> None:
    """Unreachable targets: a brute-force reference (many random starts, each refined to
    convergence) gives the best and a poor local minimum; started in the poor one, the
    search moves the finger to within 2 mm of the best."""
    r = _retargeter(robot, side)
    search = r._search
    assert search is not None
    found = []
    for _ in range(40):
        centre = search.tips(r._q0_ik)
        targets = centre + rng.normal(0.0, 0.06, size=centre.shape)
        ends = []
        for _ in range(60):
            q = _random_qpos(r, rng)
            for _ in range(20):  # refine to convergence: a basin's true optimum
                z, err, _, _, _ = search.solve(q, targets, nearest=0)
                search.write(z, q)
            ends.append((err.copy(), q))
        errs = np.array([e for e, _ in ends])  # (starts, F)
        best = errs.min(axis=0)
        for f in range(len(best)):
            poor = np.flatnonzero(errs[:, f] > best[f] + 0.01)
            if best[f] < 0.01 or len(poor) == 0:
                continue  # reachable, or a single basin
            warm = ends[poor[0]][1]  # a finger at a poor local minimum
            z, err, moved, _, _ = search.solve(warm, targets)
            assert moved[f], (f, errs[poor[0], f], best[f])
            assert err[f] < errs[poor[0], f] - 0.002
            found.append(err[f] <= best[f] + 0.002)
    assert len(found) >= 5, "too few targets with a poor basin to test the search"
    # The table is a coarse grid and a few entries are refined: the best basin is found
    # in most cases, a better one in all.
    assert np.mean(found) >= 0.8, found


@pytest.mark.parametrize(("robot", "side"), [("allegro", "right"), ("leap", "right")])
def test_search_no_worse_than_qp_on_real_data(
    robot: str, side: str, real_keypoints: np.ndarray
) -> None:
    """On the 621 real frames: with the finger search, the median tip error is no worse
    than with every finger on the QP path, its p90 within 1 mm, and every output is
    safe."""
    r = _retargeter(robot, side)
    cfg = r.config
    qp = FingertipRetargeter(cfg.replace(ik=dataclasses.replace(cfg.ik, finger_search=False)))
    errors = {}
    for name, ret in (("search", r), ("qp", qp)):
        ret.reset()
        cmds = ret.retarget_sequence(real_keypoints)
        errors[name] = np.array([c.tip_errors for c in cmds])
        assert all(c.penetration <= 1e-3 for c in cmds)
        lo, hi = ret.robot.limits.T
        assert all(np.all((c.q >= lo) & (c.q <= hi)) for c in cmds)
    assert np.median(errors["search"]) <= np.median(errors["qp"]) + 1e-4
    assert np.percentile(errors["search"], 90) <= np.percentile(errors["qp"], 90) + 1e-3


def test_unsupported_models_have_no_search() -> None:
    """Fingers that share a joint (Shadow with its wrist free) get the QP path only."""
    require_menagerie()
    cfg = config_for("shadow", "right")
    free_wrist = cfg.replace(freeze=())
    r = build_retargeter(free_wrist)
    assert isinstance(r, FingertipRetargeter)
    assert r._search is None
    reason = FingerSearch.unsupported(r.ik_robot.model, r._tip_chains, cfg.couplings)
    assert "share no joint" in reason
