"""Fingertip retargeting: round trips, real data guarantees, bad input, QP equivalence."""

from __future__ import annotations

import dataclasses
from functools import cache

import mink
import mujoco
import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.hand.joints import BASE_INDICES, FINGERS
from handbridge.retarget import (
    FingertipRetargeter,
    RetargetConfig,
    build_retargeter,
    config_for,
    summarize,
)
from handbridge.retarget.ik_tasks import FingertipPositionTask

HANDS = [
    ("allegro", "right"),
    ("allegro", "left"),
    ("shadow", "right"),
    ("shadow", "left"),
    ("leap", "right"),
]


@cache
def _config(robot: str, side: str) -> RetargetConfig:
    require_menagerie()
    return config_for(robot, side)  # type: ignore[arg-type]


def offline(config: RetargetConfig) -> RetargetConfig:
    """Converge fully on each frame: many iterations, no teleoperation speed limit."""
    ik = dataclasses.replace(
        config.ik, max_iterations=300, velocity_limit=None, converge_tolerance=1e-4
    )
    return config.replace(ik=ik)


def _template_keypoints() -> np.ndarray:
    """A plausible open right hand (hand frame) whose bases anchor the finger scaling."""
    kp = np.zeros((21, 3))
    bases = {
        1: (0.01, 0.03, 0.03),
        5: (0, 0.026, 0.095),
        9: (0, 0, 0.097),
        13: (0.01, -0.02, 0.09),
        17: (0.017, -0.036, 0.075),
    }
    for i, b in bases.items():
        for j in range(4):
            kp[i + j] = np.array(b) + np.array([0.005 * j, 0, 0.022 * j])
    return kp


def _random_reachable_pose(retargeter: FingertipRetargeter, rng: np.random.Generator) -> np.ndarray:
    """A random pose inside the limits, couplings applied, no contact, guarded geoms at least
    1 mm beyond the IK clearance."""
    robot, cfg = retargeter.robot, retargeter.config
    for _ in range(500):
        q = robot.random_q(rng, margin=0.05)
        q[retargeter._frozen_idx] = retargeter._frozen_val
        for c in cfg.couplings:
            a, b = robot.joint_indices([c.joint, c.follows])
            q[a] = np.clip(c.ratio * q[b] + c.offset, *robot.limits[a])
        clear = retargeter.guard.penetration(q) == 0 and retargeter.guard.data.ncon == 0
        if clear and retargeter.guard.min_distance(q) >= cfg.collision.min_distance + 0.001:
            return q
    raise AssertionError("no collision-free random pose found")


@pytest.mark.parametrize(("robot", "side"), HANDS)
def test_round_trip_random_pose(robot: str, side: str, rng: np.random.Generator) -> None:
    """Random robot pose -> its fingertips -> human keypoints -> retarget -> tips <= 2 mm."""
    cfg = offline(_config(robot, side))
    retargeter = build_retargeter(cfg)
    assert isinstance(retargeter, FingertipRetargeter)
    template = _template_keypoints()
    if side == "left":
        template[:, 0] *= -1
    worst = []
    for _ in range(3):
        q_true = _random_reachable_pose(retargeter, rng)
        tips = retargeter.guard.site_positions(q_true, retargeter._site_ids, retargeter._palm_id)
        kp = with_robot_tips(retargeter, template, q_true)
        np.testing.assert_allclose(retargeter.targets(kp), tips, atol=1e-12)
        retargeter.reset()
        cmd = retargeter.retarget(kp)
        worst.append(cmd.tip_errors.max())
        assert cmd.penetration <= 1e-3
    assert max(worst) <= 2e-3, f"tip errors {np.round(np.array(worst) * 1e3, 2)} mm"


@pytest.mark.parametrize("robot", ["allegro", "shadow", "leap"])
def test_real_data_guarantees(robot: str, real_keypoints: np.ndarray) -> None:
    """All 621 real frames: no limit violation, no penetration > 1 mm; errors reported."""
    cfg = _config(robot, "right")
    retargeter = build_retargeter(cfg)
    commands = retargeter.retarget_sequence(real_keypoints)
    s = summarize(commands, retargeter.robot.limits, 1e-3, cfg.fingers)
    print(
        f"{robot}: tip error median {s['tip_error_mm']['median']:.2f} mm, "
        f"p95 {s['tip_error_mm']['p95']:.2f} mm, time median {s['time_ms']['median']:.3f} ms"
    )
    assert s["frames"] == 621
    assert s["limit_violations"] == 0
    assert s["penetration_frames"] == 0
    assert np.isfinite(s["tip_error_mm"]["median"])
    # Joints that are coupled in the config stay coupled (Shadow J1 = J2).
    for c in cfg.couplings:
        a, b = retargeter.robot.joint_indices([c.joint, c.follows])
        q = np.array([cmd.q for cmd in commands if "backoff" not in cmd.flags])
        assert np.max(np.abs(q[:, a] - c.ratio * q[:, b] - c.offset)) < 1e-6 or np.any(
            np.isclose(q[:, a], retargeter.robot.limits[a]).any()
        )


@pytest.fixture(scope="module")
def allegro() -> FingertipRetargeter:
    r = build_retargeter(_config("allegro", "right"))
    assert isinstance(r, FingertipRetargeter)
    return r


def test_nan_and_missing_keypoints_hold_last_valid(
    allegro: FingertipRetargeter, real_keypoints: np.ndarray
) -> None:
    allegro.reset()
    first = allegro.retarget(real_keypoints[0])
    assert not first.held
    bad = real_keypoints[1].copy()
    bad[8] = np.nan
    held = allegro.retarget(bad)
    assert held.held and "held" in held.flags and not held.success
    np.testing.assert_array_equal(held.q, first.q)
    none = allegro.retarget(None)
    assert none.held
    np.testing.assert_array_equal(none.q, first.q)
    allegro.reset()
    cold = allegro.retarget(np.full((21, 3), np.nan))
    assert cold.held
    np.testing.assert_array_equal(cold.q, allegro.neutral)
    with pytest.raises(Exception, match=r"shape \(21, 3\)"):
        allegro.retarget(np.zeros((20, 3)))


def test_unreachable_targets_best_effort(allegro: FingertipRetargeter) -> None:
    allegro.reset()
    kp = _template_keypoints()
    kp[[4, 8, 12, 16]] += np.array([0.0, 0.0, 1.0])  # a metre beyond the hand
    for _ in range(5):
        cmd = allegro.retarget(kp)
    assert not cmd.success and "unreachable" in cmd.flags and not cmd.held
    lo, hi = allegro.robot.limits.T
    assert np.all((cmd.q >= lo) & (cmd.q <= hi))
    assert cmd.penetration <= 1e-3
    assert np.all(cmd.tip_errors > 0.5)


def test_velocity_limit_bounds_each_frame(allegro: FingertipRetargeter) -> None:
    allegro.reset()
    kp = _template_keypoints()
    kp[[8, 12, 16]] += np.array([0.06, 0.0, -0.06])  # curl the fingers: a big jump
    cmd = allegro.retarget(kp)
    vmax = allegro.config.ik.velocity_limit
    assert vmax is not None
    step = np.abs(cmd.q - allegro.neutral).max()
    assert step <= vmax / allegro.config.ik.rate + 1e-9


def test_position_task_matches_frame_task(
    allegro: FingertipRetargeter, rng: np.random.Generator
) -> None:
    conf = allegro.configuration
    model = allegro.ik_robot.model
    conf.update(allegro.ik_robot.qpos_from_q(allegro.ik_robot.random_q(rng)))
    task = FingertipPositionTask(model, allegro._ik_sites[:1], 1.0)
    target = conf.data.site_xpos[allegro._ik_sites[0]] + [0.01, -0.02, 0.005]
    task.set_targets(target[None])
    frame = mink.FrameTask(allegro.config.tip_sites[0], "site", 1.0, 0.0)
    frame.set_target(
        mink.SE3.from_rotation_and_translation(
            mink.SO3.from_matrix(conf.data.site_xmat[allegro._ik_sites[0]].reshape(3, 3)), target
        )
    )
    # mink's frame error is in the site frame and of opposite sign (target minus frame,
    # with Jacobian -J): the same QP. Rotate ours into the site frame to compare.
    rot = conf.data.site_xmat[allegro._ik_sites[0]].reshape(3, 3)
    np.testing.assert_allclose(
        -rot.T @ task.compute_error(conf), frame.compute_error(conf)[:3], atol=1e-9
    )
    np.testing.assert_allclose(
        -rot.T @ task.compute_jacobian(conf), frame.compute_jacobian(conf)[:3], atol=1e-6
    )


def test_direct_daqp_qp_equals_mink_solve_ik(
    allegro: FingertipRetargeter, real_keypoints: np.ndarray
) -> None:
    """The hand-assembled QP (box bounds) has the same solution as mink.solve_ik with
    ConfigurationLimit and CollisionAvoidanceLimit through qpsolvers. mink's collision
    bound is per unit velocity (divided by dt); with dt = 1 it is the step bound of ours.
    The trust region is made wide, so that both have the same bounds."""
    cfg = allegro.config
    for delta in (None, 0.01):  # least squares; Huber weights (mink: per-row task costs)
        ik = dataclasses.replace(cfg.ik, max_step=10.0, tip_loss_delta=delta)
        r = FingertipRetargeter(cfg.replace(ik=ik))
        for kp in real_keypoints[:20]:
            r.retarget(kp)
        targets = r.targets(real_keypoints[20] * 1.3)  # some tips beyond delta
        world = r._palm_pos + targets @ r._palm_rot.T
        r.tip_task.set_targets(world)
        r._targets_world = world
        r.configuration.update(r.configuration.q)  # mink's Jacobians need mj_comPos
        fast = r._displacement(r._dof_lower, r._dof_upper)
        dist = r._tip_error_ik()
        if delta is not None:
            assert dist.max() > delta  # the weights are exercised
            weight = np.minimum(1.0, delta / dist)
            r.tip_task.cost = np.repeat(np.sqrt(weight), 3) * cfg.ik.position_cost
        reference = mink.solve_ik(
            r.configuration, r.tasks, 1.0, "daqp", damping=cfg.ik.damping, limits=r.limits_offline
        )
        scale = max(1.0, np.abs(reference).max())
        np.testing.assert_allclose(fast, reference, atol=1e-6 * scale)


def _qp_only(r: FingertipRetargeter, **ik: object) -> FingertipRetargeter:
    """The same robot with every finger on the QP path (no finger search)."""
    cfg = r.config
    out = FingertipRetargeter(
        cfg.replace(ik=dataclasses.replace(cfg.ik, finger_search=False, **ik))  # type: ignore[arg-type]
    )
    assert out._search is None
    return out


def test_restart_not_repeated_for_the_same_unreachable_target(
    allegro: FingertipRetargeter,
) -> None:
    """QP path: a restart that finds nothing better is not tried again while the target
    stays put (an unreachable target stalls on every frame; the cooldown alone would allow
    one every 30 frames): once a restart has found nothing, there are no more."""
    r = _qp_only(allegro)
    kp = _template_keypoints()
    kp[[4, 8, 12, 16]] += np.array([0.0, 0.0, 1.0])  # a metre beyond the hand
    flags = [r.retarget(kp).flags for _ in range(200)]
    tries = [i for i, f in enumerate(flags) if ("restarted" in f) or ("stalled" in f)]
    assert 0 < len(tries) <= 2, tries
    assert "stalled" in flags[tries[-1]]  # the last one found nothing better
    assert np.all(np.isfinite(r._failed[r._tip_error_ik() > 0.01]))


def test_search_does_not_flip_for_a_still_unreachable_target(
    allegro: FingertipRetargeter,
) -> None:
    """Finger search: a target a metre beyond the hand, held still: a finger moves to a
    better basin at most once, then stays (the hysteresis), and the output settles."""
    assert allegro._search is not None
    allegro.reset()
    kp = _template_keypoints()
    kp[[4, 8, 12, 16]] += np.array([0.0, 0.0, 1.0])
    cmds = [allegro.retarget(kp) for _ in range(60)]
    moves = [i for i, c in enumerate(cmds) if "restarted" in c.flags]
    assert len(moves) <= 1, moves
    np.testing.assert_allclose(cmds[-1].q, cmds[-2].q, atol=1e-5)
    assert all("unreachable" in c.flags for c in cmds)


def with_robot_tips(r: FingertipRetargeter, hand: np.ndarray, q: np.ndarray) -> np.ndarray:
    """A copy of keypoints ``hand`` (21, 3) [m] whose fingertips are where the robot's are at
    joint angles ``q`` (scaled back to the human hand): targets ``r`` reaches exactly."""
    cfg = r.config
    tips = r.guard.site_positions(q, r._site_ids, r._palm_id)
    kp = hand.copy()
    bases = kp[[BASE_INDICES[FINGERS.index(f)] for f in cfg.fingers]]
    for f, tip in zip(
        cfg.fingers, cfg.scaling.fingertips_to_hand(tips, bases, cfg.fingers), strict=True
    ):
        kp[BASE_INDICES[FINGERS.index(f)] + 3] = tip
    return kp


def test_restart_from_neutral_when_stalled(allegro: FingertipRetargeter) -> None:
    """QP path: warm start curled at the limits, targets at the neutral pose's tips:
    counted as a stall (stall_step made huge; no speed limit, else fingers moving at full
    speed are not stalled), the restart from neutral reaches the targets at once."""
    r = _qp_only(allegro, stall_step=10.0, velocity_limit=None)
    kp = with_robot_tips(r, _template_keypoints(), r.neutral)
    curled = r.guard.enforce(r.robot.limits[:, 1], r.neutral).q
    r._last_safe = curled
    r._after_safety(curled)
    cmd = r.retarget(kp)
    assert "restarted" in cmd.flags
    assert cmd.tip_errors.max() < 1e-3


def test_timing_recorded(allegro: FingertipRetargeter, real_keypoints: np.ndarray) -> None:
    allegro.reset()
    cmds = allegro.retarget_sequence(real_keypoints[:30])
    assert all(c.time > 0 for c in cmds)
    assert [c.index for c in cmds] == list(range(30))
    assert all(np.isfinite(c.min_distance) for c in cmds)


def test_penetration_matches_mj_forward(allegro: FingertipRetargeter) -> None:
    m = allegro.robot.model
    data = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    for _ in range(40):
        q = allegro.robot.random_q(rng)
        allegro.robot.qpos_from_q(q, data.qpos)
        mujoco.mj_forward(m, data)
        ref = max(0.0, -min(data.contact.dist[: data.ncon], default=0.0))
        assert allegro.guard.penetration(q) == pytest.approx(ref, abs=1e-12)


def test_active_rows_into_a_reused_buffer_equal_fresh_ones(rng: np.random.Generator) -> None:
    """An IK step hands its QP buffer to the collision limit: the rows written there (over
    whatever the last step left) are the rows and distances a fresh call returns."""
    r = build_retargeter(_config("leap", "right"))
    assert isinstance(r, FingertipRetargeter)
    lim = r._collision_limit
    assert lim is not None
    conf = r.configuration
    buffer = np.full((len(lim.geom_id_pairs), conf.model.nv), np.nan)
    active = 0
    for _ in range(30):
        conf.update(r.ik_robot.qpos_from_q(r.ik_robot.random_q(rng)))
        rows, dist = lim.active_rows(conf.data)
        dist = dist.copy()
        into, dist_into = lim.active_rows(conf.data, out=buffer)
        assert len(dist) == 0 or np.shares_memory(into, buffer)
        np.testing.assert_array_equal(into, rows)
        np.testing.assert_array_equal(dist_into, dist)
        active += len(dist)
    assert active > 0


def test_box_filtered_collision_limit_equals_mink(rng: np.random.Generator) -> None:
    """The tighter broad phase drops only pairs that produce no constraint."""
    r = build_retargeter(_config("leap", "right"))
    assert isinstance(r, FingertipRetargeter)
    lim = r._collision_limit
    assert lim is not None
    ref = mink.CollisionAvoidanceLimit(
        lim.model,
        [],
        gain=lim.gain,
        minimum_distance_from_collisions=lim.minimum_distance_from_collisions,
        collision_detection_distance=lim.collision_detection_distance,
        broadphase=False,
    )
    # The same pairs (mink's own filter would drop the children of a world-welded palm,
    # which MuJoCo does collide; ours follows MuJoCo), every one queried.
    ref.geom_id_pairs = list(lim.geom_id_pairs)
    ref.max_num_contacts = len(ref.geom_id_pairs)
    allowed = {tuple(p) for p in r.ik_robot.collision_pairs().tolist()}
    assert set(lim.geom_id_pairs) <= allowed
    conf = r.configuration
    dt = 0.01
    active = 0
    for _ in range(30):
        conf.update(r.ik_robot.qpos_from_q(r.ik_robot.random_q(rng)))
        a = lim.compute_qp_inequalities(conf, dt)
        b = ref.compute_qp_inequalities(conf, dt)
        np.testing.assert_array_equal(a.h, b.h)
        np.testing.assert_array_equal(a.G, b.G)
        # The compiled active rows are mink's finite rows, in the pairs' order.
        rows, dist = lim.active_rows(conf.data)
        finite = np.isfinite(b.h)
        np.testing.assert_allclose(rows, b.G[finite], atol=1e-12)
        bound = lim.gain * np.maximum(dist - lim.minimum_distance_from_collisions, 0.0) / dt
        np.testing.assert_allclose(bound, b.h[finite], rtol=1e-12, atol=1e-12)
        active += int(finite.sum())
    assert active > 0
