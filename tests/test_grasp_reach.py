"""The thumb first and the palm's reach: a retargeter's fingertip targets follow a shifted
palm, and while a grasp closes untouched with its thumb blocked, the other fingers wait
and the floating palm moves toward the thumb's target (Shadow's ball)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import require_menagerie
from test_sim_grasp import _angles
from test_sim_grasp import rig as allegro_in_a_cylinder

from handbridge.errors import SimulationError
from handbridge.hand.joints import finger_joint_indices
from handbridge.retarget.command import RobotCommand
from handbridge.sim.grasp import GraspConfig, GraspController


def test_the_targets_follow_a_shifted_palm():
    """With ``palm_shift`` s the retargeter solves for the targets taken relative to the
    moved palm: the tips (palm frame) move by -s; ``reach_errors`` are the targets minus
    the tips; a reset forgets the shift."""
    require_menagerie()
    from handbridge.hand.model import HandModel
    from handbridge.retarget import build_retargeter
    from handbridge.retarget.registry import config_for

    rt = build_retargeter(config_for("allegro", "right"))
    angles = np.zeros(20)
    for finger in ("thumb", "index", "middle", "ring"):
        angles[list(finger_joint_indices(finger))[1:]] = 0.25  # a relaxed, reachable hand
    kp = HandModel.default(side="right").forward_hand(angles)
    for _ in range(10):
        cmd = rt.retarget(kp)
    ok = cmd.tip_errors < 1e-3  # the fingers that reach their targets (the thumb: not)
    assert ok.sum() >= 2
    np.testing.assert_allclose(np.linalg.norm(rt.reach_errors, axis=1), cmd.tip_errors)
    tips = rt.targets(kp) - rt.reach_errors
    shift = np.array([0.004, -0.003, 0.002])
    rt.palm_shift = shift.copy()
    for _ in range(10):
        cmd = rt.retarget(kp)
    moved = rt.targets(kp) - shift - rt.reach_errors
    np.testing.assert_allclose(moved[ok], (tips - shift)[ok], atol=1e-3)
    rt.reset()
    np.testing.assert_array_equal(rt.palm_shift, np.zeros(3))


rig = allegro_in_a_cylinder  # the fixture of test_sim_grasp: config, robot, simulation


def _in_the_air(rig, errors, settings):  # type: ignore[no-untyped-def]
    """The rig's hand reset far above the table and a grasp controller whose retargeter
    reports the reach errors ``errors`` (and takes the palm shift it is given)."""
    config, robot, sim = rig
    far = np.eye(4)
    far[:3, 3] = (0.3, 0.3, 0.9)  # nothing to touch up here
    sim.reset(base=far)
    rt = SimpleNamespace(reach_errors=errors, palm_shift=np.zeros(3))
    grasp = GraspController(sim, config, tuple(robot.joint_names), settings=settings,
                            retargeter=rt)  # fmt: skip
    return grasp, rt


def test_the_fingers_wait_for_a_blocked_thumb_while_the_palm_reaches(rig):
    """Every finger closes in the air, the thumb's command at a joint limit with its tip
    1 cm short of its target along the palm's +x: once the grasp engages, the other
    fingers hold their last command for `wait_max` while the thumb follows the human;
    the palm's reach shift grows along +x (the retargeter is told), moves the base
    target by as much and stops at `reach_max`; the wait over and nothing touched, it
    returns to zero."""
    config, robot, sim = rig
    errors = np.zeros((4, 3))
    errors[0] = (0.01, 0.0, 0.0)  # the thumb (config order: thumb, index, middle, ring)
    settings = GraspConfig(reach_max=0.006)
    grasp, rt = _in_the_air(rig, errors, settings)
    names = tuple(robot.joint_names)
    lo, hi = np.asarray(robot.limits).T
    q_open = np.clip(np.zeros(len(lo)), lo, hi)
    q_closed = q_open + 0.4 * (hi - q_open)
    thumb = np.arange(12, 16)  # Allegro thj0..thj3
    fingers = np.arange(0, 12)
    t, dt, sent, waited, held = 0.0, 1 / 30, None, 0, None
    shifts, moved = [], 0
    root = np.eye(4)
    root[:3, 3] = (0.3, 0.3, 0.9)
    palm = sim.model.body("robot/" + config.palm_body).id
    for k in range(40):
        c = min(k / 20, 1.0)
        q = q_open + c * (q_closed - q_open)
        q[12] = hi[12]  # the thumb's first joint at its limit: blocked
        cmd = RobotCommand("allegro_right", names, q, np.zeros(4), 0.01, True, index=k)
        out = grasp.adjust(cmd, _angles(c), t)
        sim.step(out)
        if sent is not None and grasp._grasping() and 0 < grasp._waited < settings.wait_max:
            np.testing.assert_allclose(out.q[fingers], sent[fingers], atol=1e-12)  # they wait
            assert np.max(np.abs(out.q[thumb] - sent[thumb])) > 1e-4  # the thumb moves on
            waited += 1
            held = sent[fingers].copy()
        sent = out.q.copy()
        shifts.append(grasp.reach_shift.copy())
        np.testing.assert_array_equal(rt.palm_shift, grasp.reach_shift)
        if np.any(grasp.reach_shift):
            rot = sim.data.xmat[palm].reshape(3, 3)
            target = grasp.base_target(root)[:3, 3]
            np.testing.assert_allclose(target, root[:3, 3] + rot @ grasp.reach_shift)
            moved += 1
        t += dt
    assert set(grasp.engaged) == set(config.fingers)
    assert waited >= 10  # 0.4 s at 30 fps, less the frames the grasp engages in
    assert held is not None and np.max(np.abs(out.q[fingers] - held)) > 0.01  # on again
    shifts = np.array(shifts)
    peak = int(np.argmax(shifts[:, 0]))
    assert shifts[peak] == pytest.approx(np.array([0.006, 0.0, 0.0]))  # along +x, bounded
    assert np.all(np.diff(shifts[: peak + 1, 0]) >= -1e-12)
    assert moved >= 5
    np.testing.assert_array_equal(shifts[-1], np.zeros(3))  # untouched: it returned
    for _ in range(30):  # the human opens: released, the shift returns at reach_rate
        cmd = RobotCommand("allegro_right", names, q_open, np.zeros(4), 0.01, True)
        grasp.adjust(cmd, _angles(0.0), t)
        t += dt
    assert grasp.engaged == ()
    np.testing.assert_array_equal(grasp.reach_shift, np.zeros(3))
    np.testing.assert_array_equal(rt.palm_shift, np.zeros(3))


def _close_in_the_air(rig, errors, blocked_joint, settings, frames=40):
    """Every finger closes in the air over ``frames`` at 30 fps with joint
    ``blocked_joint`` of the command at its upper limit and the retargeter's reach errors
    fixed at ``errors``: the reach shift after each frame and the frames waited."""
    config, robot, sim = rig
    grasp, _ = _in_the_air(rig, errors, settings)
    names = tuple(robot.joint_names)
    lo, hi = np.asarray(robot.limits).T
    q_open = np.clip(np.zeros(len(lo)), lo, hi)
    q_closed = q_open + 0.4 * (hi - q_open)
    shifts, waited = [], []
    for k in range(frames):
        c = min(k / 20, 1.0)
        q = q_open + c * (q_closed - q_open)
        q[blocked_joint] = hi[blocked_joint]
        cmd = RobotCommand("allegro_right", names, q, np.zeros(4), 0.01, True, index=k)
        sim.step(grasp.adjust(cmd, _angles(c), k / 30))
        shifts.append(grasp.reach_shift.copy())
        waited.append(grasp._waited)
    assert set(grasp.engaged) == set(config.fingers)
    return np.array(shifts), np.array(waited)


def test_only_the_wait_for_the_thumb_moves_the_palm(rig):
    """The palm reaches only while the fingers wait for a blocked thumb: a blocked index
    finger (its target 1 cm out of reach, the thumb's reached) moves nothing, and after
    `wait_max` the shift holds though the thumb stays blocked and nothing is touched (in
    the closed loop the tracked targets jitter out of reach through the whole approach:
    a shift that integrated them drifted Shadow's palm 1.5-3 cm off the wrist); with
    nothing touched after the wait, it returns to zero at `reach_rate`."""
    settings = GraspConfig(reach_max=0.05)
    errors = np.zeros((4, 3))
    errors[1] = (0.01, 0.0, 0.0)  # the index finger (config order: thumb, index, ...)
    shifts, waited = _close_in_the_air(rig, errors, 0, settings)  # index joint 0 at limit
    np.testing.assert_array_equal(shifts, np.zeros_like(shifts))
    assert np.all(waited == 0.0)  # the thumb is not blocked: nobody waits
    errors = np.zeros((4, 3))
    errors[0] = (0.01, 0.0, 0.0)
    shifts, waited = _close_in_the_air(rig, errors, 12, settings)  # thumb joint 0 at limit
    done = np.flatnonzero(waited >= settings.wait_max)
    assert done.size > 5  # the wait is over well before the end
    grown = shifts[done[0]]
    assert 0.005 < grown[0] < settings.reach_max  # it grew along +x while waiting ...
    norms = np.linalg.norm(shifts[done[0] :], axis=1)  # ... then returns, untouched
    step = settings.reach_rate / 30
    np.testing.assert_allclose(np.diff(norms), np.maximum(-step, -norms[:-1]), atol=1e-12)
    assert norms[-1] == 0.0


def test_bad_reach_settings():
    with pytest.raises(SimulationError, match=r"grasp reach_gain must be >= 0 \[1/s\]; got -1"):
        GraspConfig(reach_gain=-1.0)
    with pytest.raises(SimulationError, match=r"grasp wait_max must be >= 0 \[s\]"):
        GraspConfig(wait_max=float("nan"))
    with pytest.raises(SimulationError, match=r"grasp reach_rate must be > 0 \[m/s\]"):
        GraspConfig(reach_rate=0.0)


def test_a_thumb_far_from_its_target_is_waited_for_without_a_joint_at_a_limit(rig):
    """A thumb `GraspConfig.far` (4 cm) or more short of its target with no joint at a
    limit (only an index joint is): the fingers wait for it, and the palm does not reach
    (that is for a thumb at a limit); 3 cm short (a closing finger's lag), nobody waits."""
    settings = GraspConfig(reach_max=0.05)
    assert settings.far == 0.04
    for short, waits in ((0.05, True), (0.03, False)):
        errors = np.zeros((4, 3))
        errors[0] = (short, 0.0, 0.0)  # the thumb (config order: thumb, index, ...)
        shifts, waited = _close_in_the_air(rig, errors, 0, settings)  # index joint 0
        assert (waited.max() >= settings.wait_max) == waits
        np.testing.assert_array_equal(shifts, np.zeros_like(shifts))


def test_the_palm_touching_the_object_does_not_end_the_wait_for_the_thumb(rig):
    """A touch of the palm alone (LEAP's palm meets the cube first) leaves the wait for a
    blocked thumb on; a finger's touch ends it for the rest of the grasp."""
    _, robot, _ = rig
    grasp, _ = _in_the_air(rig, np.zeros((4, 3)), GraspConfig())
    grasp._sent = np.zeros(len(robot.joint_names))
    blocked = [f.name == "thumb" for f in grasp.fingers]
    palm = {-1: [(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0)]}
    assert grasp._thumb_waits(True, palm, blocked, 1 / 30)
    assert 0 < grasp._waited < grasp.settings.wait_max
    index = {1: palm[-1]}
    assert not grasp._thumb_waits(True, index, blocked, 1 / 30)
    assert not grasp._thumb_waits(True, palm, blocked, 1 / 30)  # over for this grasp
    with pytest.raises(SimulationError, match=r"grasp far must be >= 0 \[m\]"):
        GraspConfig(far=-0.01)
