"""The grasp controller: engages on the human's closing, closes a free finger further,
lets go when the human opens, stays in the joint limits, and refuses bad settings."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import SimulationError
from handbridge.hand.joints import finger_joint_indices
from handbridge.retarget.command import RobotCommand
from handbridge.sim.grasp import GraspConfig, GraspController


@pytest.fixture(scope="module")
def rig():
    require_menagerie()
    from handbridge.retarget.registry import config_for
    from handbridge.sim import HandSimulation

    config = config_for("allegro", "right")
    robot = config.build_robot()
    sim = HandSimulation(robot, "cylinder")
    far = np.eye(4)
    far[:3, 3] = (0.3, 0.3, 0.9)  # nothing to touch up there
    sim.reset(base=far)
    return config, robot, sim


def _command(robot, q: np.ndarray, i: int) -> RobotCommand:
    names = tuple(robot.joint_names)
    return RobotCommand("allegro_right", names, q, np.zeros(4), 0.01, True, index=i)


def _angles(flex: float) -> np.ndarray:
    """(20,) human angles: every finger's three flexion joints at ``flex`` / 3 each."""
    a = np.zeros(20)
    for finger in ("thumb", "index", "middle", "ring", "little"):
        a[list(finger_joint_indices(finger))[1:]] = flex / 3.0
    return a


def test_a_closing_finger_engages_keeps_closing_without_contact_and_lets_go(rig):
    config, robot, sim = rig
    grasp = GraspController(sim, config, tuple(robot.joint_names))
    lo, hi = np.asarray(robot.limits).T
    q_open = np.clip(np.zeros(len(lo)), lo, hi)
    q_half = q_open + 0.3 * (hi - q_open)
    t, i = 0.0, 0
    # the human closes over 0.5 s: the robot command follows to q_half
    for k in range(16):
        c = k / 15
        out = grasp.adjust(_command(robot, q_open + c * (q_half - q_open), i), _angles(c), t)
        sim.step(out)
        t, i = t + 1 / 30, i + 1
    assert set(grasp.engaged) == set(config.fingers)
    assert "grasp" in out.flags
    # holding still: no contact, so the fingers keep closing beyond the human's command
    gains = []
    for _ in range(10):
        out = grasp.adjust(_command(robot, q_half, i), _angles(1.0), t)
        sim.step(out)
        gains.append(float(np.sum(np.abs(out.q - q_half))))
        t, i = t + 1 / 30, i + 1
    assert gains[-1] > gains[0] > 0
    assert np.all(out.q >= lo - 1e-12) and np.all(out.q <= hi + 1e-12)
    assert np.max(np.abs(out.q - q_half)) <= GraspConfig().max_offset + 1e-12
    # the human opens: released, the offsets return to zero and the command passes as is
    for _ in range(40):
        cmd = _command(robot, q_open, i)
        out = grasp.adjust(cmd, _angles(0.0), t)
        sim.step(out)
        t, i = t + 1 / 30, i + 1
    assert grasp.engaged == ()
    assert out is cmd


def test_two_fingers_flexing_alone_do_not_keep_closing(rig):
    """Closed loop, the tracker's noise on the reach engaged one or two fingers, which
    kept closing and knocked the object over: two engaged fingers are no grasp, their
    commands pass as they are; a third finger joining makes it one."""
    config, robot, sim = rig
    grasp = GraspController(sim, config, tuple(robot.joint_names))
    lo, hi = np.asarray(robot.limits).T
    q_open = np.clip(np.zeros(len(lo)), lo, hi)
    q = q_open + 0.3 * (hi - q_open)
    t, i = 0.0, 0

    def angles(flex: float, fingers: tuple[str, ...]) -> np.ndarray:
        a = np.zeros(20)
        for finger in fingers:
            a[list(finger_joint_indices(finger))[1:]] = flex / 3.0
        return a

    for k in range(16):  # index and ring flex by 1 rad (the tracker's ring + little)
        cmd = _command(robot, q_open + k / 15 * (q - q_open), i)
        out = grasp.adjust(cmd, angles(k / 15, ("index", "ring")), t)
        sim.step(out)
        t, i = t + 1 / 30, i + 1
    assert set(grasp.engaged) == {"index", "ring"}
    for _ in range(10):  # held there: nothing touched, nothing closes further
        cmd = _command(robot, q, i)
        out = grasp.adjust(cmd, angles(1.0, ("index", "ring")), t)
        sim.step(out)
        t, i = t + 1 / 30, i + 1
        assert out is cmd
    for k in range(16):  # the middle finger closes too: a grasp, the free fingers close on
        cmd = _command(robot, q, i)
        out = grasp.adjust(cmd, angles(1.0, ("index", "ring")) + angles(k / 15, ("middle",)), t)
        sim.step(out)
        t, i = t + 1 / 30, i + 1
    assert set(grasp.engaged) == {"index", "middle", "ring"}
    assert not np.array_equal(out.q, cmd.q)
    with pytest.raises(SimulationError, match="grasp_fingers must be an int >= 1"):
        GraspConfig(grasp_fingers=0)


def test_steady_human_angles_do_not_engage(rig):
    config, robot, sim = rig
    grasp = GraspController(sim, config, tuple(robot.joint_names))
    lo, hi = np.asarray(robot.limits).T
    q = 0.5 * (lo + hi)
    rng = np.random.default_rng(0)
    for k in range(60):  # tracker-like noise, 0.02 rad per joint, on a half-closed hand
        cmd = _command(robot, q, k)
        out = grasp.adjust(cmd, _angles(1.0) + rng.normal(0, 0.02, 20), k / 30)
        assert out is cmd
    assert grasp.engaged == ()


def test_bad_settings_and_a_scene_without_an_object(rig):
    config, robot, _ = rig
    from handbridge.sim import HandSimulation

    with pytest.raises(SimulationError, match="grasp force must be a finite number > 0; got -1"):
        GraspConfig(force=-1.0)
    with pytest.raises(SimulationError, match="grasp margin must be >= 0"):
        GraspConfig(margin=-0.001)
    empty = HandSimulation(robot, "table")
    with pytest.raises(SimulationError, match="needs an object; scene 'table' has none"):
        GraspController(empty, config, tuple(robot.joint_names))


def test_the_loop_builds_the_controller_in_object_scenes_unless_turned_off():
    require_menagerie()
    from handbridge.pipeline import LoopConfig, build_loop

    loop = build_loop(LoopConfig(robot="allegro", scene="cylinder"))
    try:
        assert isinstance(loop.grasp, GraspController)
        assert loop.pipeline([]).grasp is loop.grasp
    finally:
        loop.close()
    off = LoopConfig(robot="allegro", scene="cylinder", grasp=False)
    assert LoopConfig.from_record(off.to_record()) == off
    loop = build_loop(off)
    try:
        assert loop.grasp is None
    finally:
        loop.close()
    loop = build_loop(LoopConfig(robot="allegro", scene="table"))  # no object: none
    try:
        assert loop.grasp is None
    finally:
        loop.close()


def test_the_palm_moves_only_toward_a_held_object_along_its_volar_normal(rig):
    config, robot, sim = rig
    grasp = GraspController(sim, config, tuple(robot.joint_names))
    lo, hi = np.asarray(robot.limits).T
    q = np.clip(np.zeros(len(lo)), lo, hi)
    root = np.eye(4)
    root[:3, 3] = (0.3, 0.3, 0.9)
    for k in range(16):  # the fingers engage, but touch nothing up here
        sim.step(grasp.adjust(_command(robot, q, k), _angles(k / 15), k / 30))
    assert grasp.engaged and grasp.palm_offset == 0.0
    np.testing.assert_array_equal(grasp.base_target(root), root)
    grasp.palm_offset = 0.01
    moved = grasp.base_target(root)
    palm = sim.model.body("robot/" + config.palm_body).id
    volar = sim.data.xmat[palm].reshape(3, 3) @ np.array([1.0, 0.0, 0.0])  # Allegro: +x
    np.testing.assert_allclose(moved[:3, 3] - root[:3, 3], 0.01 * volar, atol=1e-12)
    np.testing.assert_array_equal(moved[:3, :3], root[:3, :3])
    # Nothing held: the offset returns to zero at palm_rate.
    grasp.adjust(_command(robot, q, 16), _angles(1.0), 15 / 30 + 0.1)  # 0.1 s later
    assert grasp.palm_offset == pytest.approx(0.01 - GraspConfig().palm_rate * 0.1)
    grasp.reset()
    assert grasp.palm_offset == 0.0
    with pytest.raises(SimulationError, match="grasp palm_reach must be >= 0"):
        GraspConfig(palm_reach=-0.01)
    with pytest.raises(SimulationError, match="grasp palm_rate must be > 0"):
        GraspConfig(palm_rate=0.0)


def test_grasp_offsets_never_drive_the_hand_into_itself(rig):
    """Every finger engaged and closing in the air for 2 s: without the guard the offsets
    curl the fingers into each other; with it, every command stays within its tolerance
    (a finger touching nothing backed off toward the frame's safe command, so never
    behind it: backed off once, it does not freeze while the human closes on) and inside
    the joint limits, even when the command it adjusts penetrates itself."""
    config, robot, sim = rig
    from handbridge.retarget import build_retargeter

    guard = build_retargeter(config).guard
    tol = guard.settings.penetration_tolerance
    lo, hi = np.asarray(robot.limits).T
    q_open = np.clip(np.zeros(len(lo)), lo, hi)
    q_half = q_open + 0.3 * (hi - q_open)
    depths = {}
    for name, g in (("free", None), ("guarded", guard)):
        grasp = GraspController(sim, config, tuple(robot.joint_names), guard=g)
        worst, backed = 0.0, 0
        for k in range(76):
            c = min(k / 15, 1.0)
            # the human closes over 0.5 s, and 1 s later by 15 % of the range more at once
            more = (0.15 if k >= 45 else 0.0) * (hi - q_open)
            cmd = _command(robot, q_open + c * (q_half - q_open) + more, k)
            out = grasp.adjust(cmd, _angles(c), k / 30)
            sim.step(out)
            assert np.all(out.q >= lo - 1e-12) and np.all(out.q <= hi + 1e-12)
            worst = max(worst, guard.penetration(out.q))
            if g is not None and guard.penetration(cmd.q) <= tol:
                # between the safe command and its offset target, joint by joint
                target = cmd.q.copy()
                for f in grasp.fingers:
                    target[f.cols] += f.offset
                    ahead = (out.q - cmd.q)[f.cols] * f.offset
                    assert np.all(ahead >= -1e-9), (k, f.name, ahead)
                backed += int(np.any(np.abs(out.q - np.clip(target, lo, hi)) > 1e-6))
        depths[name] = worst
        if g is not None:  # a command that penetrates itself (an upstream rate limit's)
            bad = q_half.copy()
            bad[12:16] = hi[12:16]  # the thumb curled into the palm, ~22 mm deep
            assert guard.penetration(bad) > 10 * tol
            out = grasp.adjust(_command(robot, bad, 76), _angles(1.0), 76 / 30)
            assert "grasp" in out.flags
            assert guard.penetration(out.q) <= tol
        if g is not None:
            assert backed > 0  # the guard did back fingers off
    assert depths["free"] > 2 * tol
    assert depths["guarded"] <= tol


def test_a_free_finger_backed_off_once_follows_the_human_closing_on(rig):
    """The frozen thumb of the LEAP and Allegro cube picks: the thumb engages closing its
    thj2 (the offset keeps curling thj2 until the guard backs it off, the thumb against
    the palm), then the human closes thj1 by 0.5 rad, a command that is safe. Backed off
    toward the last command sent, the thumb stayed where the back-off first left it (thj1
    0.5 rad behind the human's, every frame after); backed off toward the frame's
    command, it follows the human (never behind it) and stays within the tolerance."""
    config, robot, sim = rig
    from handbridge.retarget import build_retargeter

    guard = build_retargeter(config).guard
    tol = guard.settings.penetration_tolerance
    lo, hi = np.asarray(robot.limits).T
    thumb = np.arange(12, 16)  # Allegro thj0..thj3
    qa = np.clip(np.zeros(len(lo)), lo, hi)
    qa[thumb] = (0.71, 0.05, 0.61, -0.11)
    qb = qa.copy()
    qb[14] += 0.4  # the closing that engages the thumb: its direction is thj2
    qc = qb.copy()
    qc[13] += 0.5  # then the human closes thj1
    assert max(guard.penetration(q) for q in (qa, qb, qc)) <= tol
    angles = np.zeros(20)
    flex = list(finger_joint_indices("thumb"))[1:]
    far = np.eye(4)
    far[:3, 3] = (0.3, 0.3, 0.9)  # nothing to touch up there
    sim.reset(base=far)
    # a lone engaged thumb closes only with grasp_fingers=1 (the default waits for three)
    grasp = GraspController(
        sim, config, tuple(robot.joint_names), guard=guard, settings=GraspConfig(grasp_fingers=1)
    )
    backed, lags = 0, []
    for k in range(46):
        if k <= 15:
            q, c = qa + k / 15 * (qb - qa), k / 15
        else:
            q, c = qb + (k - 15) / 30 * (qc - qb), 1.0 + (k - 15) / 30
        angles[flex] = c / 3.0
        out = grasp.adjust(_command(robot, q, k), angles, k / 30)
        sim.step(out)
        assert guard.penetration(out.q) <= tol
        thumb_f = next(f for f in grasp.fingers if f.name == "thumb")
        target = np.clip(q[thumb] + thumb_f.offset, lo[thumb], hi[thumb])
        backed += int(np.any(np.abs(out.q[thumb] - target) > 1e-6))
        if k > 15:
            lags.append(q[13] - out.q[13])  # how far thj1 is behind the human's command
    assert grasp.engaged == ("thumb",)
    assert backed > 10  # the guard backed the thumb off, frame after frame
    assert max(lags) <= 1e-6, max(lags)
    assert out.q[13] >= qc[13] - 1e-6


def test_the_hand_pressed_onto_the_table_holds_above_it_until_lifted():
    """The wrist target goes 15 cm down onto the table and stays there 1 s, then rises
    30 cm:
    without the press limit the soft weld presses the hand onto the table with ~80 N
    all along; with it, the target is held at the root's height once the hand presses
    harder than `press_force` (a frame's spike, then the hand rests), and follows the
    lift again."""
    require_menagerie()
    from handbridge.retarget.registry import config_for
    from handbridge.sim import HandSimulation

    config = config_for("allegro", "right")
    robot = config.build_robot()
    sim = HandSimulation(robot, "cube")
    start = np.eye(4)
    start[:3, 3] = (0.25, 0.25, 0.45)  # beside the cube, 5 cm above the table top
    forces, heights = {}, {}
    for name, press in (("free", 1e9), ("limited", GraspConfig().press_force)):
        grasp = GraspController(sim, config, tuple(robot.joint_names),
                                settings=GraspConfig(press_force=press))  # fmt: skip
        sim.reset(base=start)
        forces[name], heights[name] = [], []
        for k in range(75):
            target = start.copy()
            target[2, 3] += -0.01 * min(k, 15) + 0.01 * max(0, k - 45)
            sim.set_base_target(grasp.base_target(target))
            sim.step()
            forces[name].append(grasp.scene_force())
            heights[name].append(float(sim.base_pose()[2]))
    free, limited = np.array(forces["free"]), np.array(forces["limited"])
    assert np.all(free[15:45] > 60.0)  # pressed with the weld's full pull
    assert np.sum(limited > GraspConfig().press_force) <= 2  # the spikes that set the floor
    assert np.all(limited[15:45] < 2.0)
    assert heights["limited"][-1] > heights["limited"][40] + 0.1  # lifted: follows again
    assert heights["limited"][-1] == pytest.approx(heights["free"][-1], abs=0.01)
