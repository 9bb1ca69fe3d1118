"""Configs derived from a robot model: close to the shipped ones, every Menagerie hand by
name, file models, `robots init`, and clear errors on models that are not hands."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import require_menagerie, shared_path

from handbridge.cli import main
from handbridge.errors import RetargetConfigError, RobotModelError
from handbridge.retarget import build_retargeter, config_for, load_config
from handbridge.retarget.catalog import resolve_config
from handbridge.retarget.derive import derive_hand
from handbridge.retarget.robot import RobotHand

SHIPPED = [
    ("allegro", "wonik_allegro", "right"),
    ("allegro", "wonik_allegro", "left"),
    ("shadow", "shadow_hand", "right"),
    ("shadow", "shadow_hand", "left"),
    ("leap", "leap_hand", "right"),
]

MIMIC_URDF = """<robot name="mimic_hand">
  <link name="palm"><collision><geometry><box size="0.08 0.02 0.08"/></geometry></collision>
  </link>
  {links}
  {joints}
</robot>"""


def _mimic_urdf(path: Path) -> Path:
    links, joints = [], []
    for name, x, y, rpy, axis in (
        ("a", 0.025, 0.0, "0 0 0", "0 1 0"),
        ("b", -0.025, 0.0, "0 0 0", "0 1 0"),
        ("t", 0.03, 0.03, "-1.2 0 0", "1 0 0"),
    ):
        for k in (1, 2):
            links.append(
                f'<link name="{name}{k}"><collision><origin xyz="0 0 0.02"/><geometry>'
                f'<cylinder radius="0.007" length="0.03"/></geometry></collision></link>'
            )
        parent_pos = f"{x} {y} {0.05 if name != 't' else 0.0}"
        mimic = '<mimic joint="a_j1" multiplier="0.8" offset="0.1"/>' if name == "a" else ""
        joints.append(
            f'<joint name="{name}_j1" type="revolute"><parent link="palm"/><child '
            f'link="{name}1"/><origin xyz="{parent_pos}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            '<limit lower="0" upper="1.5" effort="1" velocity="1"/></joint>'
        )
        joints.append(
            f'<joint name="{name}_j2" type="revolute"><parent link="{name}1"/><child '
            f'link="{name}2"/><origin xyz="0 0 0.04"/><axis xyz="{axis}"/>'
            f'<limit lower="0" upper="1.5" effort="1" velocity="1"/>{mimic}</joint>'
        )
    path.write_text(MIMIC_URDF.format(links="\n".join(links), joints="\n".join(joints)))
    return path


@pytest.mark.parametrize(("short", "menagerie", "side"), SHIPPED)
def test_derived_config_matches_shipped(short: str, menagerie: str, side: str) -> None:
    require_menagerie()
    shipped = config_for(short, side)  # type: ignore[arg-type]
    derived = resolve_config(menagerie, side, derive=True)  # type: ignore[arg-type]
    assert derived.fingers == shipped.fingers  # same finger map
    assert [f.body for f in derived.fingertips] == [f.body for f in shipped.fingertips]
    assert derived.palm_body == shipped.palm_body
    rs, rd = shipped.build_robot(), derived.build_robot()
    ps = rs.site_positions(rs.neutral(), shipped.tip_sites, shipped.palm_body)
    pd = rd.site_positions(rd.neutral(), derived.tip_sites, derived.palm_body)
    assert np.linalg.norm(ps - pd, axis=1).max() < 0.005  # sites within 5 mm
    cos = np.sum(shipped.scaling.matrix * derived.scaling.matrix, axis=0)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 3.0  # palm axes within 3 deg
    assert dict(derived.freeze) == dict(shipped.freeze)
    assert {(c.joint, c.follows) for c in derived.couplings} == {
        (c.follows, c.joint) for c in shipped.couplings
    } or {(c.joint, c.follows) for c in derived.couplings} == {
        (c.joint, c.follows) for c in shipped.couplings
    }


@pytest.mark.parametrize("menagerie", ["wonik_allegro", "shadow_hand", "tetheria_aero_hand_open"])
def test_left_fitted_on_left_hands(menagerie: str) -> None:
    """A left model that mirrors its right one gets the right one's finger factors: the
    fit takes left-hand poses (right-hand ones curl toward the back of a left palm, and
    every factor fell to the smallest candidates, 0.5-0.55)."""
    require_menagerie()
    right = resolve_config(menagerie, "right", derive=True).scaling
    left = resolve_config(menagerie, "left", derive=True).scaling
    assert dict(left.finger_scales) == dict(right.finger_scales)
    assert min(dict(left.finger_scales).values()) >= 0.7
    assert np.allclose(np.abs(left.translation), np.abs(right.translation), atol=1e-4)


@pytest.mark.parametrize(
    ("name", "side", "kind", "fingers"),
    [
        ("shadow_dexee", "right", "hand", 3),
        ("tetheria_aero_hand_open", "right", "hand", 5),
        ("tetheria_aero_hand_open", "left", "hand", 5),
        ("leap_hand", "left", "hand", 4),
        ("aero", "right", "hand", 5),
    ],
)
def test_menagerie_names_retarget(
    name: str, side: str, kind: str, fingers: int, rng: np.random.Generator
) -> None:
    require_menagerie()
    config = resolve_config(name, side)  # type: ignore[arg-type]
    assert config.kind == kind and len(config.fingers) == fingers
    assert config.fingers[0] == "thumb"
    retargeter = build_retargeter(config)
    kp = np.load(shared_path("data", "human_hand_keypoints_right.npy"))[:5]
    for cmd in retargeter.retarget_sequence(kp):
        lo, hi = retargeter.robot.limits.T
        assert np.all(cmd.q >= lo - 1e-9) and np.all(cmd.q <= hi + 1e-9)
        assert cmd.penetration <= 1e-3


def test_aero_couplings_from_equalities() -> None:
    require_menagerie()
    config = resolve_config("tetheria_aero_hand_open", "right")
    coupled = {(c.joint, c.follows) for c in config.couplings}
    assert ("right_index_pip", "right_index_dip") in coupled
    assert len(coupled) == 5


def test_shipped_names_and_menagerie_names_agree() -> None:
    require_menagerie()
    assert resolve_config("wonik_allegro").name == config_for("allegro").name
    assert resolve_config("shadow_hand", "left").name == "shadow_left"
    assert resolve_config("leap").name == "leap_right"


def test_gripper_recognised() -> None:
    require_menagerie()
    config = resolve_config("robotiq_2f85", derive=True)
    assert config.kind == "gripper" and config.gripper is not None
    assert {config.gripper.left_pad, config.gripper.right_pad} == {
        "left_silicone_pad",
        "right_silicone_pad",
    }
    retargeter = build_retargeter(config)
    lo, hi = retargeter.opening_range  # type: ignore[attr-defined]
    assert hi - lo > 0.05


def test_unknown_name_lists_menagerie_and_paths() -> None:
    with pytest.raises(RetargetConfigError, match=r"unknown robot 'r2d2'.*'shadow_dexee'.*URDF"):
        resolve_config("r2d2")
    with pytest.raises(RetargetConfigError, match=r"no 'left' side"):
        resolve_config("shadow_dexee", "left")


def test_urdf_path_derives(tmp_path: Path) -> None:
    urdf = shared_path("peers", "dex-urdf", "leap_hand", "leap_hand_right.urdf")
    config = resolve_config(str(urdf))
    assert config.kind == "hand" and config.fingers == ("thumb", "index", "middle", "ring")
    assert config.robot.file == str(urdf.resolve())


def test_robots_init_keeps_mimic_coupled(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    urdf = _mimic_urdf(tmp_path / "mimic.urdf")
    out = tmp_path / "hand.yaml"
    assert main(["robots", "init", str(urdf), "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("#") and "# joints:" in text  # commented
    data = yaml.safe_load(text)
    assert data["couplings"] == [{"joint": "a_j2", "follows": "a_j1", "ratio": 0.8, "offset": 0.1}]
    config = load_config(out)
    retargeter = build_retargeter(config)
    kp = np.load(shared_path("data", "human_hand_keypoints_right.npy"))[:20]
    q = np.array([c.q for c in retargeter.retarget_sequence(kp)])
    idx = retargeter.robot.joint_indices(["a_j2", "a_j1"])
    lo, hi = retargeter.robot.limits[idx[0]]
    expected = np.clip(0.8 * q[:, idx[1]] + 0.1, lo, hi)
    assert np.abs(q[:, idx[0]] - expected).max() < 1e-3
    # and `retarget --robot FILE.yaml` takes it
    kp_file = tmp_path / "kp.npy"
    np.save(kp_file, kp)
    args = ["retarget", "--robot", str(out), "--keypoints", str(kp_file), "--out"]
    assert main([*args, str(tmp_path / "q.npz")]) == 0


def _mjcf(tmp_path: Path, body: str) -> Path:
    xml = tmp_path / "model.xml"
    xml.write_text(f"<mujoco><worldbody>{body}</worldbody></mujoco>")
    return xml


def test_no_fingers(tmp_path: Path) -> None:
    xml = _mjcf(tmp_path, '<body name="palm"><geom size="0.05"/></body>')
    with pytest.raises(RobotModelError, match=r"no fingers found: looked for leaf bodies.*'palm'"):
        derive_hand(RobotHand.from_file(xml))


def test_single_chain(tmp_path: Path) -> None:
    xml = _mjcf(
        tmp_path,
        '<body name="palm"><geom size="0.05"/><body name="f1"><joint name="j1"/>'
        '<geom size="0.01"/><body name="f2"><joint name="j2"/><geom size="0.01"/>'
        "</body></body></body>",
    )
    with pytest.raises(RobotModelError, match=r"one finger chain found \(ending at 'f2'\)"):
        derive_hand(RobotHand.from_file(xml))


def test_free_and_ball_joints(tmp_path: Path) -> None:
    xml = _mjcf(
        tmp_path,
        '<body name="palm"><freejoint name="float"/><geom size="0.05"/><body name="f">'
        '<joint name="knuckle" type="ball"/><geom size="0.01"/></body></body>',
    )
    with pytest.raises(RobotModelError, match=r"free or ball joints: float \(free\), knuckle"):
        RobotHand.from_file(xml)


def test_missing_mesh_named(tmp_path: Path) -> None:
    xml = tmp_path / "hand.xml"
    xml.write_text(
        '<mujoco><asset><mesh name="m" file="palm_mesh.stl"/></asset><worldbody>'
        '<body name="palm"><geom type="mesh" mesh="m"/></body></worldbody></mujoco>'
    )
    with pytest.raises(RobotModelError, match=r"missing: 'palm_mesh\.stl'"):
        resolve_config(str(xml))


def test_urdf_package_paths_unresolved(tmp_path: Path) -> None:
    urdf = tmp_path / "hand.urdf"
    urdf.write_text(
        '<robot name="h"><link name="palm"><visual><geometry><mesh '
        'filename="package://my_hand/meshes/palm.stl"/></geometry></visual></link></robot>'
    )
    with pytest.raises(
        RobotModelError,
        match=r"looked for under .*'package://my_hand/meshes/palm\.stl'.*package://",
    ):
        resolve_config(str(urdf))


def test_tripod_thumb_takes_targets_about_its_base(rng: np.random.Generator) -> None:
    require_menagerie()
    config = resolve_config("shadow_dexee")
    offsets = dict(config.scaling.finger_offsets)
    assert set(offsets) == {"thumb"}  # the DEX-EE thumb sits across from the fingers
    kp = rng.normal(scale=0.05, size=(21, 3))
    targets = config.scaling.fingertip_targets(kp, config.fingers)
    retargeter = build_retargeter(config)
    np.testing.assert_allclose(retargeter.targets(kp), targets, atol=1e-12)
    bases = kp[[1, 5, 9]]
    back = config.scaling.fingertips_to_hand(targets, bases, config.fingers)
    np.testing.assert_allclose(back, kp[[4, 8, 12]], atol=1e-12)
    assert resolve_config("wonik_allegro", derive=True).scaling.finger_offsets == ()
