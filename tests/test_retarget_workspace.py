"""The workspace map, the wrist safety (limits, box, hold) and the clutch."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require_menagerie

from handbridge.errors import ConfigError, HandbridgeError
from handbridge.retarget.teleop_safety import (
    WristDrive,
    WristFollower,
    WristSafety,
    WristSafetyConfig,
    pose7,
    quat_from_rotation,
)
from handbridge.retarget.workspace import LEVEL_CAMERA, WorkspaceMap, WristMapper, check_rigid


def pose(rot: np.ndarray | None = None, pos=(0.0, 0.0, 0.0)) -> np.ndarray:
    out = np.eye(4)
    if rot is not None:
        out[:3, :3] = rot
    out[:3, 3] = pos
    return out


def turn_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_the_default_map_puts_the_workspace_centre_above_the_table_centre():
    ws = WorkspaceMap().with_scale(1.5)
    np.testing.assert_allclose(ws.points(ws.centre_left), (0.0, 0.0, 0.60))
    # 10 cm down in the image (camera +y) is 15 cm down in the world; forward is +y.
    np.testing.assert_allclose(
        ws.points(np.add(ws.centre_left, (0.0, 0.1, 0.2))), (0.0, 0.3, 0.45), atol=1e-12
    )
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(20, 3))
    np.testing.assert_allclose(ws.points_to_left(ws.points(pts)), pts, atol=1e-12)
    a = pose(turn_z(0.4), (0.1, -0.02, 0.5))
    np.testing.assert_allclose(ws.pose_to_left(ws.pose(a)), a, atol=1e-12)


def test_bad_maps_raise_clear_errors():
    with pytest.raises(ConfigError, match="workspace rotation is not a rigid rotation"):
        WorkspaceMap(rotation=((1, 0, 0), (0, 2, 0), (0, 0, 1)))
    with pytest.raises(ConfigError, match="workspace rotation is not a rigid rotation"):
        WorkspaceMap(rotation=((-1, 0, 0), (0, 1, 0), (0, 0, 1)))  # a mirror
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="workspace scale must be > 0"):
            WorkspaceMap(scale=bad)
    with pytest.raises(ConfigError, match="left_to_world is not a rigid transform"):
        WorkspaceMap.from_transform(np.diag([1.0, 1.0, 1.0, 2.0]))
    with pytest.raises(ConfigError, match="left_to_world is not a rigid transform"):
        WorkspaceMap.from_transform(pose(np.diag([1.0, 1.0, 1.5])))
    with pytest.raises(ConfigError, match="offset must be 3 finite numbers"):
        WorkspaceMap(offset=(0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="resolve it with with_scale"):
        WorkspaceMap().points(np.zeros(3))
    with pytest.raises(ConfigError, match="box_min"):
        WristSafetyConfig(box_min=(0, 0, 1), box_max=(1, 1, 0.5))
    with pytest.raises(ConfigError, match="max_speed must be > 0"):
        WristSafetyConfig(max_speed=0.0)
    with pytest.raises(ConfigError, match="clutch span must be START < END"):
        WristDrive(clutch=((2.0, 1.0),))
    assert issubclass(ConfigError, HandbridgeError)
    m = WorkspaceMap.from_transform(pose(np.array(LEVEL_CAMERA), (0.0, -0.5, 1.0)), scale=2.0)
    np.testing.assert_allclose(m.points((0.0, 0.0, 0.25)), (0.0, 0.0, 1.0))


def test_the_robot_fingertip_targets_land_on_the_mapped_human_fingertips():
    require_menagerie()
    import mujoco

    from handbridge.retarget.registry import config_for
    from handbridge.retarget.workspace import wrist_mapper

    rng = np.random.default_rng(7)
    for robot_name in ("allegro", "shadow", "leap"):
        config = config_for(robot_name, "right")
        robot = config.build_robot()
        mapper = wrist_mapper(None, config, robot, forearm_clearance=False)
        ws = mapper.workspace
        assert ws.scale == pytest.approx(config.scaling.scale)
        hand_to_left = pose(turn_z(0.7), (0.02, 0.05, 0.5))
        root = mapper.target(hand_to_left)
        # Any hand-frame point: palm-frame target (config's scaling) placed by the root
        # pose and the robot's kinematics == the human point mapped by the workspace.
        d = mujoco.MjData(robot.model)
        robot.qpos_from_q(robot.neutral(), d.qpos)
        mujoco.mj_kinematics(robot.model, d)
        palm = robot.body_id(config.palm_body)
        p_hand = rng.normal(scale=0.05, size=(6, 3))
        p_palm = config.scaling.apply(p_hand)
        p_root = p_palm @ d.xmat[palm].reshape(3, 3).T + d.xpos[palm]
        p_world = p_root @ root[:3, :3].T + root[:3, 3]
        human = p_hand @ hand_to_left[:3, :3].T + hand_to_left[:3, 3]
        np.testing.assert_allclose(p_world, ws.points(human), atol=1e-9)


def test_a_robot_whose_forearm_reaches_below_its_fingers_is_turned_fingers_down():
    """Shadow's forearm reaches 33 mm further down the hand's -y (the table side of a side
    grasp) than its little finger: the mapper turns the robot about the palm normal
    (fingers down, forearm up) until its fingers are its lowest part; Allegro and LEAP,
    whose fingers are, keep the plain map. Both sides turn alike (the left hand mirrors
    x, the axis of the turn)."""
    require_menagerie()
    import mujoco

    from handbridge.retarget.registry import config_for
    from handbridge.retarget.workspace import _collision_points, forearm_tilt, wrist_mapper

    hand_to_left = pose(turn_z(0.7), (0.02, 0.05, 0.5))
    for robot_name, side in (("allegro", "right"), ("leap", "right"), ("shadow", "right"),
                             ("shadow", "left")):  # fmt: skip
        config = config_for(robot_name, side)
        robot = config.build_robot()
        angle, pivot = forearm_tilt(config, robot)
        plain = wrist_mapper(None, config, robot, forearm_clearance=False)
        turned = wrist_mapper(None, config, robot)
        if robot_name != "shadow":
            assert angle == 0.0
            np.testing.assert_array_equal(turned.root_in_hand, plain.root_in_hand)
            continue
        assert 0.05 < angle < 0.3
        # the turn is about the hand's x axis through the pivot: the pivot stays put
        got = turned.target(hand_to_left) @ np.linalg.inv(plain.target(hand_to_left))
        p_world = plain.workspace.pose(hand_to_left)
        pivot_world = p_world[:3, :3] @ pivot + p_world[:3, 3]
        np.testing.assert_allclose(got[:3, :3] @ pivot_world + got[:3, 3], pivot_world, atol=1e-9)
        axis = p_world[:3, 0]
        np.testing.assert_allclose(got[:3, :3] @ axis, axis, atol=1e-9)
        # the forearm no longer reaches below the fingers along the hand's -y
        d = mujoco.MjData(robot.model)
        robot.qpos_from_q(robot.neutral(), d.qpos)
        mujoco.mj_kinematics(robot.model, d)
        points = _collision_points(robot.model, d)
        prefix = "rh_" if side == "right" else "lh_"
        forearm = robot.body_id(prefix + "forearm")
        finger = [robot.body_id(prefix + b) for b in ("lfdistal", "ffdistal")]
        for mapper, below in ((plain, True), (turned, False)):
            r = mapper.root_in_hand
            low = {
                b: np.min((points[b] @ r[:3, :3].T + r[:3, 3])[:, 1]) for b in [forearm, *finger]
            }
            assert bool(low[forearm] < min(low[b] for b in finger) - 0.02) == below, (side, low)


def identity_mapper() -> WristMapper:
    return WristMapper(WorkspaceMap.from_transform(np.eye(4), scale=1.0), np.eye(4))


OPEN_BOX = WristSafetyConfig(box_min=(-2, -2, -2), box_max=(2, 2, 2))


def test_a_50_cm_wrist_jump_between_frames_is_rate_limited_not_followed():
    cfg = WristSafetyConfig(box_min=(-2, -2, -2), box_max=(2, 2, 2))
    follower = WristFollower(identity_mapper(), np.eye(4), cfg)
    dt = 1 / 30
    out = None
    for k in range(10):  # at rest at the origin
        out = follower.step(pose(), k * dt)
    jump = pose(pos=(0.5, 0.0, 0.0))
    positions = []
    for k in range(10, 20):
        out = follower.step(jump, k * dt)
        positions.append(out.pose[0, 3])
        assert out.limited
    steps = np.diff([0.0, *positions])
    assert np.all(steps <= cfg.max_speed * dt + 1e-12)  # never faster than the limit
    assert np.all(np.diff(steps) <= cfg.max_acceleration * dt * dt + 1e-12)  # nor a jerk
    assert positions[0] <= cfg.max_acceleration * dt * dt + 1e-12
    assert positions[-1] < 0.2
    for k in range(20, 120):  # it gets there in the end, and stops there
        out = follower.step(jump, k * dt)
    assert out is not None
    np.testing.assert_allclose(out.pose, jump, atol=1e-6)


def test_turns_are_rate_limited_and_the_box_holds():
    cfg = WristSafetyConfig(box_min=(-0.1, -0.1, 0.0), box_max=(0.1, 0.1, 0.3))
    safety = WristSafety(pose(pos=(0.0, 0.0, 0.1)), cfg)
    dt = 1 / 30
    safety.step(pose(pos=(0.0, 0.0, 0.1)), 0.0)
    out = safety.step(pose(turn_z(3.0), (0.0, 0.0, 0.1)), dt)
    angle = np.arccos((np.trace(out.pose[:3, :3]) - 1) / 2)
    assert 0 < angle <= cfg.max_angular_acceleration * dt * dt + 1e-9 and out.limited
    for k in range(2, 200):
        out = safety.step(pose(pos=(1.0, 0.0, -1.0)), k * dt)  # outside the box
        assert out.boxed
        assert np.all(out.pose[:3, 3] >= cfg.box_min) and np.all(out.pose[:3, 3] <= cfg.box_max)
    np.testing.assert_allclose(out.pose[:3, 3], (0.1, 0.0, 0.0), atol=1e-6)


def test_tracking_loss_holds_the_wrist():
    follower = WristFollower(identity_mapper(), pose(pos=(0, 0, 0.5)), OPEN_BOX)
    dt = 1 / 30
    for k in range(60):
        out = follower.step(pose(pos=(0.0, 0.1 * k * dt, 0.5)), k * dt)
    moving = out.pose[:3, 3].copy()
    for k in range(60, 120):  # lost: it stops (within its acceleration) and stays
        out = follower.step(None, k * dt)
        assert out.mode == "holding"
    held = out.pose[:3, 3]
    assert np.linalg.norm(held - moving) < 0.1**2 / (2 * 4.0) + 0.1 * dt + 1e-9
    nan = np.full((4, 4), np.nan)
    assert follower.step(nan, 121 * dt).mode == "holding"
    np.testing.assert_allclose(follower.step(None, 122 * dt).pose[:3, 3], held, atol=1e-12)


def test_the_clutch_recentres_without_moving_the_robot():
    follower = WristFollower(identity_mapper(), np.eye(4), OPEN_BOX)
    dt = 1 / 30
    t = 0.0
    for _ in range(90):  # follow the hand to (0.05, 0, 0)
        out = follower.step(pose(pos=(0.05, 0.0, 0.0)), t)
        t += dt
    np.testing.assert_allclose(out.pose[:3, 3], (0.05, 0, 0), atol=1e-6)
    follower.clutch(True)
    assert follower.clutched
    for _ in range(30):  # the human moves away, turning; the robot stays
        out = follower.step(pose(turn_z(0.5), (-0.2, 0.1, 0.0)), t)
        t += dt
        assert out.mode == "clutched"
    np.testing.assert_allclose(out.pose[:3, 3], (0.05, 0, 0), atol=1e-6)
    follower.clutch(False)
    out = follower.step(pose(turn_z(0.5), (-0.2, 0.1, 0.0)), t)  # re-centred here
    t += dt
    np.testing.assert_allclose(out.pose, pose(pos=(0.05, 0, 0)), atol=1e-6)
    for _ in range(90):  # then 3 cm of human motion move the robot 3 cm from there
        out = follower.step(pose(turn_z(0.5), (-0.2, 0.13, 0.0)), t)
        t += dt
    np.testing.assert_allclose(out.pose[:3, 3], (0.05, 0.03, 0), atol=1e-6)
    np.testing.assert_allclose(out.pose[:3, :3], np.eye(3), atol=1e-6)
    offset, _turn = follower.mapper.correction
    np.testing.assert_allclose(offset, (0.25, -0.1, 0.0), atol=1e-9)


def test_a_scripted_clutch_holds_during_its_span():
    follower = WristFollower(identity_mapper(), np.eye(4), OPEN_BOX, schedule=((1.0, 2.0),))
    dt = 1 / 30
    modes = [follower.step(pose(pos=(0.01 * k * dt, 0, 0)), k * dt).mode for k in range(90)]
    assert set(modes[31:59]) == {"clutched"} and modes[10] == modes[70] == "tracking"


def test_the_wrist_drive_round_trips_and_quaternions_are_unit():
    drive = WristDrive(
        workspace=WorkspaceMap(scale=1.2, offset=(0.1, 0.0, 0.7)), clutch=((1.0, 2.5),)
    )
    assert WristDrive.from_record(drive.to_record()) == drive
    with pytest.raises(ConfigError, match="workspace rotation must be a finite 3x3"):
        WristDrive.from_record({"workspace": {"rotation": 3}})
    with pytest.raises(ConfigError, match="wrist drive record is malformed"):
        WristDrive.from_record({"workspace": None, "speed": 3})
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        r = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(quat_from_rotation(r), q * np.sign(w), atol=1e-9)
    assert pose7(np.eye(4)).tolist() == [0, 0, 0, 1, 0, 0, 0]
    with pytest.raises(ConfigError, match="root_in_hand is not a rigid"):
        WristMapper(WorkspaceMap(scale=1.0), np.diag([2.0, 1, 1, 1]))
    check_rigid(np.eye(4), "x")
