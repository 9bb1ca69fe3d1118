"""Retarget configs: every shipped config loads and builds; bad names list what exists."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import require_menagerie

from handbridge.errors import RetargetConfigError
from handbridge.retarget import (
    HandScaling,
    build_retargeter,
    config_for,
    config_from_dict,
    known_robots,
    load_config,
    shipped_configs,
)

SHIPPED = sorted(shipped_configs())


def test_shipped_configs_present() -> None:
    assert {"allegro_right", "allegro_left", "shadow_right", "shadow_left", "leap_right"} <= set(
        SHIPPED
    )
    assert "robotiq_2f85" in SHIPPED
    assert known_robots()["allegro"] == ("left", "right")


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_config_loads_and_builds(name: str) -> None:
    require_menagerie()
    config = load_config(shipped_configs()[name])
    assert config.name == name
    retargeter = build_retargeter(config)
    neutral_tips = retargeter.guard.site_positions(
        retargeter.neutral, retargeter._site_ids, retargeter._palm_id
    )
    assert np.all(np.isfinite(neutral_tips))
    kp = np.zeros((21, 3))
    kp[1:] = np.linspace([0, 0.02, 0.05], [0.05, -0.05, 0.18], 20)
    cmd = retargeter.retarget(kp)
    assert cmd.robot == name and not cmd.held
    lo, hi = retargeter.robot.limits.T
    assert np.all((cmd.q >= lo) & (cmd.q <= hi))


def _raw(name: str) -> dict:
    return yaml.safe_load(shipped_configs()[name].read_text())


def test_nonexistent_joint_lists_joints() -> None:
    require_menagerie()
    raw = _raw("allegro_right")
    raw["joint_map"][0]["robot"] = "ffj9"
    config = config_from_dict(raw, "bad.yaml")
    with pytest.raises(RetargetConfigError, match=r"joint 'ffj9'.*joints: .*'ffj0'"):
        config.build_robot()


def test_nonexistent_site_lists_sites() -> None:
    require_menagerie()
    raw = _raw("shadow_right")
    raw["fingertips"]["index"] = {"site": "no_such_site"}
    with pytest.raises(RetargetConfigError, match=r"site 'no_such_site'.*sites: 'grasp_site'"):
        config_from_dict(raw).build_robot()


def test_nonexistent_body_lists_bodies() -> None:
    require_menagerie()
    raw = _raw("leap_right")
    raw["fingertips"]["ring"]["body"] = "rf_nope"
    with pytest.raises(RetargetConfigError, match=r"body 'rf_nope'.*'rf_ds'"):
        config_from_dict(raw).build_robot()
    raw = _raw("leap_right")
    raw["collision"]["pairs"][0][0] = ["nobody"]
    with pytest.raises(RetargetConfigError, match=r"body 'nobody'.*bodys?: "):
        config_from_dict(raw).build_robot()


def test_schema_errors() -> None:
    raw = _raw("allegro_right")
    with pytest.raises(RetargetConfigError, match=r"unknown key 'colour'.*valid keys"):
        config_from_dict({**raw, "colour": 1})
    with pytest.raises(RetargetConfigError, match=r"human joint 'index_knuckle'.*'index_pip'"):
        config_from_dict({**raw, "joint_map": [{"human": "index_knuckle", "robot": "ffj0"}]})
    with pytest.raises(RetargetConfigError, match=r"finger 'pinky'.*'little'"):
        config_from_dict({**raw, "fingertips": {"pinky": {"site": "x"}}})
    with pytest.raises(RetargetConfigError, match=r"ik: unknown key 'iters'"):
        config_from_dict({**raw, "ik": {"iters": 3}})
    with pytest.raises(RetargetConfigError, match=r"ik.finger_search must be true or false"):
        config_from_dict({**raw, "ik": {"finger_search": "yes"}})
    with pytest.raises(RetargetConfigError, match=r"filter.kind 'kalman'.*'one_euro'"):
        config_from_dict({**raw, "filter": {"kind": "kalman"}})
    with pytest.raises(RetargetConfigError, match="exactly one of"):
        config_from_dict({**raw, "robot": {"menagerie": "x", "file": "y"}})


def test_load_config_errors(tmp_path: Path) -> None:
    with pytest.raises(RetargetConfigError, match="not found"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(RetargetConfigError, match="invalid YAML"):
        load_config(bad)


def test_config_for_errors() -> None:
    with pytest.raises(RetargetConfigError, match=r"unknown robot 'robonaut'.*'allegro'.*'shadow'"):
        config_for("robonaut")
    with pytest.raises(RetargetConfigError, match=r"'leap' has no 'left' config"):
        config_for("leap", "left")  # no shipped config: `catalog.resolve_config` derives one
    assert config_for("robotiq_2f85").kind == "gripper"


def test_scaling_round_trip(rng: np.random.Generator) -> None:
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    s = HandScaling(
        scale=1.4,
        rotation=rot.tolist(),
        translation=(0.01, -0.02, 0.1),
        finger_scales=(("index", 0.9),),
    )
    p = rng.normal(size=(7, 3))
    np.testing.assert_allclose(s.invert(s.apply(p)), p, atol=1e-12)
    kp = rng.normal(size=(21, 3))
    tips = s.fingertip_targets(kp, ["index", "thumb"])
    back = s.fingertips_to_hand(tips, kp[[5, 1]], ["index", "thumb"])
    np.testing.assert_allclose(back, kp[[8, 4]], atol=1e-12)
    np.testing.assert_allclose(tips[1], s.apply(kp[4]), atol=1e-12)
    with pytest.raises(RetargetConfigError, match="orthonormal"):
        HandScaling(rotation=((1, 0, 0), (0, 2, 0), (0, 0, 1)))
    with pytest.raises(RetargetConfigError, match="scale must be > 0"):
        HandScaling(scale=0)


def test_retargeter_targets_match_the_config_scaling(real_keypoints: np.ndarray) -> None:
    require_menagerie()
    for name in ("shadow_right", "allegro_left"):
        config = load_config(shipped_configs()[name])
        r = build_retargeter(config)
        for kp in real_keypoints[::100]:
            np.testing.assert_allclose(
                r.targets(kp), config.scaling.fingertip_targets(kp, config.fingers), atol=1e-15
            )
