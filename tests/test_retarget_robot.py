"""RobotHand: loading from Menagerie / MJCF / URDF, names, limits, couplings, sites."""

from __future__ import annotations

import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import require_menagerie, shared_path

from handbridge.errors import RobotModelError
from handbridge.retarget.robot import RobotHand, SiteSpec, urdf_fixed_links


@pytest.fixture(scope="module", autouse=True)
def _menagerie() -> None:
    require_menagerie()


@pytest.mark.parametrize(
    ("name", "side", "njoints", "nact"),
    [
        ("wonik_allegro", "right", 16, 16),
        ("wonik_allegro", "left", 16, 16),
        ("shadow_hand", "right", 24, 20),
        ("shadow_hand", "left", 24, 20),
        ("leap_hand", "right", 16, 16),
        ("robotiq_2f85", "right", 8, 1),
    ],
)
def test_load_menagerie_hands(name: str, side: str, njoints: int, nact: int) -> None:
    hand = RobotHand.load(name, side)  # type: ignore[arg-type]
    assert hand.n_joints == njoints
    assert len(hand.actuators) == nact
    assert hand.limits.shape == (njoints, 2)
    assert np.all(hand.limits[:, 0] < hand.limits[:, 1])
    q = hand.neutral()
    assert np.all((q >= hand.limits[:, 0]) & (q <= hand.limits[:, 1]))


def test_left_allegro_maps_by_name_not_order() -> None:
    right = RobotHand.load("wonik_allegro", "right")
    left = RobotHand.load("wonik_allegro", "left")
    assert right.joint_names != left.joint_names  # qpos order differs
    assert set(right.joint_names) == set(left.joint_names)
    idx = left.joint_indices(["ffj1", "rfj1"])
    assert [left.joint_names[i] for i in idx] == ["ffj1", "rfj1"]


def test_unknown_robot_lists_known() -> None:
    with pytest.raises(RobotModelError, match=r"unknown robot hand 'allegro'.*'wonik_allegro'"):
        RobotHand.load("allegro")


def test_side_the_model_lacks() -> None:
    with pytest.raises(RobotModelError, match=r"no side 'left'.*'right'"):
        RobotHand.load("robotiq_2f85", "left")


def test_leap_left_missing_mesh_is_mirrored_and_said() -> None:
    left = RobotHand.load("leap_hand", "left")
    assert len(left.notes) == 1
    assert "'palm_left.obj' is missing" in left.notes[0] and "mirrored" in left.notes[0]
    right = RobotHand.load("leap_hand", "right")
    assert left.n_joints == right.n_joints == 16
    assert right.notes == ()


def test_mjcf_with_missing_mesh(tmp_path: Path) -> None:
    xml = tmp_path / "hand.xml"
    xml.write_text(
        """<mujoco><asset><mesh name="m" file="nowhere.stl"/></asset>
        <worldbody><body name="palm"><geom type="mesh" mesh="m"/>
        <body name="f"><joint name="j" range="0 1"/><geom size="0.01"/></body></body>
        </worldbody></mujoco>"""
    )
    with pytest.raises(RobotModelError, match=r"missing: 'nowhere\.stl'"):
        RobotHand.from_file(xml)


def test_from_file_errors(tmp_path: Path) -> None:
    with pytest.raises(RobotModelError, match="not found"):
        RobotHand.from_file(tmp_path / "none.xml")
    bad = tmp_path / "hand.obj"
    bad.write_text("x")
    with pytest.raises(RobotModelError, match=r"unknown file type '\.obj'"):
        RobotHand.from_file(bad)


def test_mjcf_inline_model(tmp_path: Path) -> None:
    xml = tmp_path / "two.xml"
    xml.write_text(
        """<mujoco><worldbody><body name="palm"><geom type="box" size=".02 .02 .02"/>
        <body name="a" pos="0 0 .03"><joint name="ja" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 .04" size=".008"/></body></body>
        </worldbody><actuator><position joint="ja" kp="2"/></actuator></mujoco>"""
    )
    hand = RobotHand.from_file(xml, sites=[SiteSpec("tip", "a", (0, 0, 0.04))])
    assert hand.joint_names == ("ja",)
    top = hand.site_positions([0.0], ["tip"], "palm")
    np.testing.assert_allclose(top, [[0, 0, 0.07]], atol=1e-12)
    bent = hand.site_positions([np.pi / 2], ["tip"], "palm")  # +y rotation: z -> x
    np.testing.assert_allclose(bent, [[0.04, 0, 0.03]], atol=1e-12)
    np.testing.assert_allclose(hand.ctrl_from_q([0.3]), [0.3])


def test_urdf_loads_with_yourdfpy_check_and_fixed_tip_links() -> None:
    urdf = shared_path("peers", "dex-urdf", "allegro_hand", "allegro_hand_right.urdf")
    links = urdf_fixed_links(urdf)
    assert "link_3.0_tip" in links
    tip = links["link_3.0_tip"]
    hand = RobotHand.from_file(urdf, sites=[SiteSpec("tip", tip.parent, tip.pos)])
    assert hand.n_joints == 16
    assert "tip" in hand.site_names


def test_urdf_missing_mesh(tmp_path: Path) -> None:
    src = shared_path("peers", "dex-urdf", "allegro_hand")
    dst = tmp_path / "allegro"
    shutil.copytree(src, dst)
    meshes = sorted((dst / "meshes").rglob("*.*"))
    meshes[0].unlink()
    with pytest.raises(RobotModelError, match="mesh file"):
        RobotHand.from_file(dst / "allegro_hand_right.urdf")


def test_sites_added_and_validated() -> None:
    hand = RobotHand.load("wonik_allegro")
    with pytest.raises(RobotModelError, match=r"no body 'nope'.*'ff_tip'"):
        hand.with_sites([SiteSpec("t", "nope")])
    tipped = hand.with_sites([SiteSpec("ff_tip_site", "ff_tip", (0, 0, 0.029))])
    assert "ff_tip_site" in tipped.site_names and "ff_tip_site" not in hand.site_names
    with pytest.raises(RobotModelError, match="already exists"):
        tipped.with_sites([SiteSpec("ff_tip_site", "ff_tip")])
    with pytest.raises(RobotModelError, match=r"site 'x' does not exist"):
        tipped.site_id("x")


def test_frozen_joints_keep_the_kinematics(rng: np.random.Generator) -> None:
    hand = RobotHand.load("shadow_hand", sites=[SiteSpec("t", "rh_ffdistal", (0, 0, 0.025))])
    values = {"rh_WRJ1": 0.3, "rh_WRJ2": -0.2}
    frozen = hand.frozen(values)
    assert frozen.n_joints == 22 and "rh_WRJ1" not in frozen.joint_names
    assert "rh_A_WRJ1" not in frozen.actuator_names
    q = hand.random_q(rng)
    q[hand.joint_indices(list(values))] = list(values.values())
    qf = q[hand.joint_indices(frozen.joint_names)]
    np.testing.assert_allclose(
        hand.site_positions(q, ["t"]), frozen.site_positions(qf, ["t"]), atol=1e-12
    )


def test_couplings_and_tendon_controls() -> None:
    hand = RobotHand.load("shadow_hand")
    tendons = {c.name: c for c in hand.couplings if c.kind == "tendon"}
    assert set(tendons) == {"rh_FFJ0", "rh_MFJ0", "rh_RFJ0", "rh_LFJ0"}
    assert set(tendons["rh_FFJ0"].joints) == {"rh_FFJ1", "rh_FFJ2"}
    q = hand.neutral()
    q[hand.joint_indices(["rh_FFJ1", "rh_FFJ2"])] = [0.4, 0.7]
    ctrl = hand.ctrl_from_q(q)
    assert ctrl[hand.actuator_names.index("rh_A_FFJ0")] == pytest.approx(1.1)
    gripper = RobotHand.load("robotiq_2f85")
    assert any(c.kind == "equality" for c in gripper.couplings)
    qg = gripper.neutral()
    qg[gripper.joint_indices(["right_driver_joint", "left_driver_joint"])] = 0.8
    assert gripper.ctrl_from_q(qg)[0] == pytest.approx(255.0, abs=1e-3)


def test_collision_pairs_follow_mujoco_filters() -> None:
    hand = RobotHand.load("wonik_allegro")
    m = hand.model
    pairs = {tuple(p) for p in hand.collision_pairs().tolist()}
    bodies = {(m.geom_bodyid[a], m.geom_bodyid[b]) for a, b in pairs}
    palm, ffbase, ffprox = (m.body(n).id for n in ("palm", "ff_base", "ff_proximal"))
    assert (palm, ffbase) not in bodies  # excluded in the model
    assert (ffbase, ffprox) not in bodies  # parent and child
    mf = m.body("mf_tip").id
    assert (m.body("ff_tip").id, mf) in bodies
    # Every contact MuJoCo finds at random poses is one of those pairs.
    data = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    seen = 0
    for _ in range(100):
        hand.qpos_from_q(hand.random_q(rng), data.qpos)
        mujoco.mj_forward(m, data)
        for i in range(data.ncon):
            c = data.contact[i]
            assert (min(c.geom1, c.geom2), max(c.geom1, c.geom2)) in pairs
            seen += 1
    assert seen > 0


def test_collision_pairs_keep_children_of_the_world() -> None:
    """MuJoCo's parent filter spares bodies welded to the world: a fixed palm and its
    child finger do collide, so they are a pair (and MuJoCo reports their contact)."""
    xml = """
    <mujoco><worldbody>
      <body name="palm"><geom name="palm" type="box" size="0.04 0.04 0.01"/>
        <body name="finger" pos="0 0 0.015"><joint name="j" type="hinge" axis="1 0 0"/>
          <geom name="finger" type="capsule" fromto="0 0 0 0 0 0.05" size="0.008"/>
        </body>
      </body>
    </worldbody></mujoco>"""
    hand = RobotHand(mujoco.MjSpec.from_string(xml), name="t", side="right", source="inline")
    m = hand.model
    pairs = {tuple(p) for p in hand.collision_pairs().tolist()}
    assert (m.geom("palm").id, m.geom("finger").id) in pairs
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    assert data.ncon > 0


def test_pair_filter_keeps_every_close_pair(rng: np.random.Generator) -> None:
    """The compiled broad phase (spheres, body spheres, oriented boxes) drops only pairs
    farther apart than the margin: checked against MuJoCo's distance on every pair."""
    from handbridge.retarget.safety import PairFilter

    require_menagerie()
    hand = RobotHand.load("leap_hand")
    m = hand.model
    pairs = hand.collision_pairs()
    filt = PairFilter(m, pairs)
    data = mujoco.MjData(m)
    fromto = np.empty(6)
    close = dropped = bounded = 0
    for _ in range(10):
        hand.qpos_from_q(hand.random_q(rng), data.qpos)
        mujoco.mj_kinematics(m, data)
        near = set(filt.near(data, 0.006).tolist())
        idx, lower = filt.near_bounds(data, 0.006)
        assert set(idx.tolist()) == near and np.all(np.diff(lower) >= 0)
        bound = dict(zip(idx.tolist(), lower.tolist(), strict=True))
        for i, (a, b) in enumerate(pairs):
            dist = mujoco.mj_geomDistance(m, data, int(a), int(b), 0.05, fromto)
            if i in bound:  # a lower bound on the distance, up to MuJoCo's tolerance
                assert bound[i] <= dist + 1e-6
                bounded += np.isfinite(bound[i]) and bound[i] > 0
            if dist < 0.006:
                close += 1
                assert i in near
        dropped += len(pairs) - len(near)
    assert close > 0 and dropped > 0 and bounded > 0


def test_min_distance_equals_every_pair(rng: np.random.Generator) -> None:
    """`SafetyGuard.min_distance` (broad phase, nearest bound first, early stop) equals
    MuJoCo's distance minimised over every guarded pair, capped at `DISTANCE_RANGE`."""
    from handbridge.retarget.safety import DISTANCE_RANGE, SafetyGuard
    from handbridge.retarget.settings import SafetySettings

    require_menagerie()
    hand = RobotHand.load("leap_hand")
    pairs = hand.collision_pairs()
    guard = SafetyGuard(hand, SafetySettings(), pairs)
    m = hand.model
    data = mujoco.MjData(m)
    fromto = np.empty(6)
    near = 0
    for _ in range(10):
        q = hand.random_q(rng)
        hand.qpos_from_q(q, data.qpos)
        mujoco.mj_kinematics(m, data)
        ref = min(
            [DISTANCE_RANGE]
            + [
                mujoco.mj_geomDistance(m, data, int(a), int(b), DISTANCE_RANGE, fromto)
                for a, b in pairs
            ]
        )
        assert guard.min_distance(q) == pytest.approx(ref, abs=1e-9)
        near += ref < DISTANCE_RANGE
    assert near > 0
