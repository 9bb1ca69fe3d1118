"""Scripted sequences: every action and variant, smoothness, limits, objects in the hand."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.hand import HandModel
from handbridge.render import OBJECT_FOR, SEQUENCES, make_motion
from handbridge.render.scene import DEFAULT_LEFT_TO_WORLD
from handbridge.render.sequences import DEPTH_RANGE, pinch_ball, power_cylinder

VARIANTS = [(name, False) for name in SEQUENCES if name != "pick_and_lift"] + [
    (name, True) for name in OBJECT_FOR
]


@pytest.mark.parametrize(("name", "with_object"), VARIANTS)
@pytest.mark.parametrize(("side", "length"), [("right", 0.21), ("left", 0.15)])
def test_every_sequence_is_smooth_in_range_and_in_front(
    name: str, with_object: bool, side: str, length: float
) -> None:
    model = HandModel.default(side=side, hand_length=length)
    motion = make_motion(name, model, with_object, rng=np.random.default_rng(5), duration=8.0)
    t = np.arange(0.0, 8.0, 1.0 / 60.0)
    s = motion.sample(t)
    assert s.wrist_poses.shape == (len(t), 4, 4) and s.angles.shape == (len(t), 20)
    assert not model.violations(s.angles, tol=1e-9).any()
    kp = motion.keypoints(s)
    w2l = np.linalg.inv(DEFAULT_LEFT_TO_WORLD)
    depth = (kp @ w2l[:3, :3].T + w2l[:3, 3])[..., 2]
    assert depth.min() >= DEPTH_RANGE[0] and depth.max() <= DEPTH_RANGE[1], (
        depth.min(),
        depth.max(),
    )
    # Smooth: at 60 Hz no keypoint jumps more than 2.5 cm and no joint more than 0.1 rad.
    assert np.linalg.norm(np.diff(kp, axis=0), axis=-1).max() < 0.025
    assert np.abs(np.diff(s.angles, axis=0)).max() < 0.1
    assert (s.object_poses is not None) == with_object
    if with_object:
        assert motion.scene_object is not None
        assert motion.scene_object.kind == OBJECT_FOR[name]


def test_random_is_seeded() -> None:
    model = HandModel.default()
    t = np.linspace(0, 5, 40)
    a = make_motion("random", model, rng=np.random.default_rng(1), duration=5).sample(t)
    b = make_motion("random", model, rng=np.random.default_rng(1), duration=5).sample(t)
    c = make_motion("random", model, rng=np.random.default_rng(2), duration=5).sample(t)
    assert np.array_equal(a.angles, b.angles) and np.array_equal(a.wrist_poses, b.wrist_poses)
    assert not np.allclose(a.angles, c.angles)


def test_fps_samples_the_same_motion() -> None:
    model = HandModel.default()
    m = make_motion("waving", model)
    np.testing.assert_array_equal(m.sample([0.4]).angles[0], m.sample([0.0, 0.2, 0.4]).angles[2])


@pytest.mark.parametrize("side", ["right", "left"])
def test_objects_touch_the_grasping_fingers(side: str) -> None:
    model = HandModel.default(side=side)
    from handbridge.render.sequences import Postures

    post = Postures(model)
    q = post.pinch(gap=0.03)
    centre, radius = pinch_ball(model, q)
    kp = model.forward_hand(q)
    r = model.finger_radii
    for tip, rad in ((4, r[0]), (8, r[1])):
        d = kp[tip] - kp[tip - 1]
        c = kp[tip] - rad * d / np.linalg.norm(d)
        assert abs(np.linalg.norm(c - centre) - (radius + rad)) < 2e-3
    assert 0.008 < radius < 0.025
    q = post.cup
    axis, radius = power_cylinder(model, q, model.palm_half_thickness)
    assert 0.015 < radius < 0.05
    assert np.sign(axis[0]) == (1 if side == "right" else -1)  # on the palm side


def test_bad_sequence_requests() -> None:
    model = HandModel.default()
    with pytest.raises(ConfigError, match=r"unknown sequence 'juggling'.*'waving'"):
        make_motion("juggling", model)
    with pytest.raises(ConfigError, match=r"no object variant.*'pinch_grasp'"):
        make_motion("waving", model, with_object=True)


# ---------------------------------------------------------------------- pick and lift


def pick_script(obj: str, scale: float = 1.4, grasp: str | None = None):
    from handbridge.render.pick import PickScript
    from handbridge.retarget.workspace import WorkspaceMap

    table = np.eye(4)
    table[:3, 3] = (0.0, 0.0, 0.40)
    tl = WorkspaceMap(scale=scale).pose_to_left(table)
    return PickScript(obj, scale, tuple(map(tuple, tl)), grasp)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("obj", "grasp"),
    [("cube", None), ("cylinder", None), ("sphere", None), ("mug", None), ("cube", "pinch"),
     ("sphere", "pinch")],
)  # fmt: skip
@pytest.mark.parametrize(("side", "length"), [("right", 0.18), ("left", 0.16)])
def test_pick_and_lift_reaches_grasps_lifts_and_puts_down(
    obj: str, grasp: str | None, side: str, length: float
):
    from handbridge.render.pick import LIFT_HEIGHT, PICK_PERIOD, SQUEEZE

    model = HandModel.default(side=side, hand_length=length)
    script = pick_script(obj, grasp=grasp)
    motion = make_motion("pick_and_lift", model, rng=np.random.default_rng(3), pick=script)
    t = np.arange(0.0, PICK_PERIOD, 1.0 / 60.0)
    s = motion.sample(t)
    assert not model.violations(s.angles, tol=1e-9).any()
    kp = motion.keypoints(s)
    w2l = np.linalg.inv(DEFAULT_LEFT_TO_WORLD)
    kp_left = kp @ w2l[:3, :3].T + w2l[:3, 3]
    assert kp_left[..., 2].min() >= DEPTH_RANGE[0] and kp_left[..., 2].max() <= DEPTH_RANGE[1]
    assert np.linalg.norm(np.diff(kp, axis=0), axis=-1).max() < 0.025
    # The object rests on the table, goes up LIFT_HEIGHT with the hand, comes back down.
    l2t = np.linalg.inv(np.asarray(script.table_to_left))
    obj_table = l2t @ w2l @ s.object_poses
    rest = script.shape.rest_height / script.scale
    height = obj_table[:, 2, 3]
    assert height[0] == pytest.approx(rest) and height[-1] == pytest.approx(rest)
    assert height.max() == pytest.approx(rest + LIFT_HEIGHT, abs=1e-6)
    held = (t > 4.5) & (t < 5.8)
    assert np.all(height[held] > rest + LIFT_HEIGHT - 1e-6)
    np.testing.assert_allclose(obj_table[0, 2, :3], (0.0, 0.0, 1.0), atol=1e-9)  # upright
    # At the grasp the gripping fingertips press into the object (by about SQUEEZE).
    k = int(np.argmin(np.abs(t - 3.5)))
    pts = kp[k].copy()
    for tip, f in ((4, 0), (8, 1), (12, 2)):  # tip keypoints -> tip sphere centres
        u = pts[tip] - pts[tip - 1]
        pts[tip] -= u / np.linalg.norm(u) * model.finger_radii[f]
    tips = (l2t @ w2l)[:3, :3] @ pts.T + (l2t @ w2l)[:3, 3:4]
    centre = obj_table[k, :3, 3]
    r = script.shape.radius / script.scale
    pinch = script.grasp_kind == "pinch"
    if pinch:
        fingers = [4, 8]
        d = np.linalg.norm(tips.T[fingers] - centre, axis=1)
        radii = model.finger_radii[[0, 1]]
    else:  # the closest phalanx of each of index, middle and ring is on the surface
        u = np.linspace(0.0, 1.0, 11)[:, None]
        d = []
        for base in (5, 9, 13):
            chain = tips.T[base : base + 4]
            pts = np.vstack([a + u * (b - a) for a, b in itertools.pairwise(chain)])
            d.append(np.linalg.norm((pts - centre)[:, :2], axis=1).min())
        d = np.array(d)
        fingers = [0, 1, 2]
        radii = model.finger_radii[[1, 2, 3]]
    if obj == "cube" and pinch:
        d = np.abs((tips.T[fingers] - centre) @ obj_table[k, :3, 0])  # across the faces
    gap = d - radii - r  # negative: inside the object
    assert np.all(gap < 0.003) and np.all(gap > -3 * SQUEEZE * r - 0.004), gap


def test_the_pick_objects_are_the_simulation_scenes_objects():
    # The render's object table duplicates data/scenes/objects/*.xml: this keeps them equal.
    import mujoco

    from handbridge.render.pick import OBJECT_SHAPES
    from handbridge.sim.scenes import scenes_dir

    for name, shape in OBJECT_SHAPES.items():
        spec = mujoco.MjSpec.from_file(str(scenes_dir() / "objects" / f"{name}.xml"))
        model = spec.compile()
        body = model.body("object")
        geom = model.geom(int(model.body_geomadr[body.id]))
        assert float(model.body_pos[body.id][2]) == pytest.approx(shape.rest_height)
        if name == "mug":
            wall = model.geom("mug_wall00")
            assert wall.pos[0] + wall.size[0] == pytest.approx(shape.size[0])
            assert 2 * wall.size[2] == pytest.approx(2 * shape.size[1])
        else:
            n = {"cube": 3, "cylinder": 2, "sphere": 1}[name]
            np.testing.assert_allclose(geom.size[:n], shape.size)


def test_bad_pick_requests():
    from handbridge.render.pick import PickScript

    model = HandModel.default()
    with pytest.raises(ConfigError, match="needs a PickScript"):
        make_motion("pick_and_lift", model)
    with pytest.raises(ConfigError, match=r"unknown pick object 'bottle'; valid: 'cube'"):
        PickScript("bottle", 1.4, tuple(map(tuple, np.eye(4))))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown grasp 'hook'; valid: 'pinch', 'power'"):
        PickScript("cube", 1.0, tuple(map(tuple, np.eye(4))), "hook")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="pick scale must be > 0"):
        PickScript("cube", 0.0, tuple(map(tuple, np.eye(4))))
    with pytest.raises(
        ConfigError, match="table_to_left has a rotation block that is not a proper"
    ):
        PickScript("cube", 1.0, tuple(map(tuple, np.diag([1.0, 2.0, 1.0, 1.0]))))
