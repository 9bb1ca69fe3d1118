"""A derived hand (`handbridge.retarget.derive`) written as a commented retarget config.

`derived_yaml` writes the YAML that ``handbridge robots init`` saves for a user to edit
(the schema of ``handbridge/data/robots/*.yaml``, every finding commented); `derived_config` reads
that same text back into a `RetargetConfig`, so that what ``retarget --robot`` uses for a
hand without a config is exactly what ``robots init`` would write. Units: m, rad.
"""

from __future__ import annotations

import json
from typing import Any

import mujoco
import numpy as np
import yaml

from handbridge.retarget.config import RetargetConfig, config_from_dict
from handbridge.retarget.derive import DerivedHand, derive_hand
from handbridge.retarget.robot import RobotHand

SITE_PREFIX = "hb_"
"""Derived fingertip sites are called ``hb_<finger>_tip`` (not to clash with the model's)."""

IK_DEFAULTS: dict[str, Any] = {
    "max_iterations": 8,
    "overshoot_shrink": 0.25,
    "tip_loss_delta": 0.02,
    "posture_cost": 0.001,
    "velocity_limit": 12.0,
    "rate": 30.0,
    "success_tolerance": 0.01,
}
"""IK settings of a derived hand config (those of the shipped Allegro config)."""

DENSE_IK: dict[str, Any] = {
    "max_iterations": 3,
    "posture_cost": 0.001,
    "velocity_limit": 12.0,
    "rate": 30.0,
    "success_tolerance": 0.01,
}
"""IK settings of a derived config with dense geometry (those of the shipped LEAP config)."""

DENSE_PAIRS = 1000
"""A model with more collidable geom pairs than this (many small boxes close together: the
LEAP hand's 1621) gets the shipped LEAP config's cheaper guard: 1 mm clearance, 4 mm
detection, its IK settings (`DENSE_IK`; the per-iteration cost grows with the pairs in
range)."""


def _flow(value: Any) -> str:
    """One YAML flow value (JSON is YAML)."""
    return json.dumps(value)


def _r(v: float, digits: int = 4) -> float:
    return round(float(v), digits) + 0.0  # + 0.0: no '-0.0'


def resting_contacts(robot: RobotHand) -> int:
    """Body pairs of ``robot`` already in contact at its neutral pose."""
    data = mujoco.MjData(robot.model)
    robot.qpos_from_q(robot.neutral(), data.qpos)
    mujoco.mj_forward(robot.model, data)
    m = robot.model
    return len(
        {
            tuple(sorted((int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2]))))
            for c in (data.contact[i] for i in range(data.ncon))
        }
    )


def derived_yaml(
    robot: RobotHand,
    source: dict[str, str],
    name: str,
    display_name: str = "",
    derived: DerivedHand | None = None,
    notes: tuple[str, ...] = (),
) -> str:
    """The commented config YAML derived from ``robot``.

    Args:
        robot: The loaded model.
        source: The ``robot:`` section (``{menagerie: ..., side: ...}`` or ``{file: ...}``).
        name: Config name.
        display_name: Human-readable name (default: ``name``).
        derived: A `derive_hand` result to write (default: derived here).
        notes: Extra lines for the header (how the model was obtained).

    Raises:
        RobotModelError: No fingers found (see `derive_hand`).
    """
    d = derived if derived is not None else derive_hand(robot)
    resting = resting_contacts(robot)
    out: list[str] = [
        f"# {display_name or name}: retargeting config derived from the model's kinematics and",
        "# geometry at its neutral pose by `handbridge robots init`. Units: m, rad, s, Hz.",
        "# Check the finger map and the fingertip sites, then tune (as the shipped configs in",
        "# handbridge/data/robots/*.yaml are).",
    ]
    out += [f"# note: {n}" for n in (*notes, *d.notes)]
    out += [
        f"name: {_flow(name)}",
        f"display_name: {_flow(display_name or name)}",
        f"kind: {d.kind}",
        f"robot: {_flow(source)}",
        f"palm_body: {_flow(d.palm)}  # the body every finger hangs from (the target frame)",
        f"default_method: {'gripper' if d.kind == 'gripper' else 'fingertip'}",
    ]
    if d.kind == "gripper":
        out.append("fingertips:  # the jaws stand in for thumb and index (sites at the pads)")
    else:
        out.append(
            "fingertips:  # human finger -> robot site, added at body/pos: the centre of the "
            "distal geom's rounded end"
        )
    for f in d.fingers:
        spec = {
            "site": f"{SITE_PREFIX}{f.human}_tip",
            "body": f.tip_body,
            "pos": [_r(v) for v in f.tip_pos],
        }
        out.append(f"  {f.human}: {_flow(spec)}  # joints: {' '.join(f.joints)}")
    if d.kind == "gripper":
        out += [
            "gripper:  # thumb-index aperture -> opening between the two jaw bodies",
            "  closed_aperture: 0.02",
            "  open_aperture: 0.10",
            f"  left_pad: {_flow(d.fingers[1].tip_body)}",
            f"  right_pad: {_flow(d.fingers[0].tip_body)}",
            "  table_points: 17",
        ]
    else:
        out += [
            "scaling:  # p_palm = rotation @ (scale * p_hand) + translation; rotation columns:",
            "  # the human hand axes in the palm frame (+z along the fingers but the thumb, +y",
            "  # across their bases toward the thumb, x = y x z)",
            f"  scale: {_r(d.scale, 3)}  # mean robot / human finger length (index.. little)",
            "  rotation:",
        ]
        out += [f"    - {_flow([_r(v, 7) for v in row])}" for row in d.rotation]
        out.append(
            f"  translation: {_flow([_r(v) for v in d.translation])}  # human MCP row on the "
            "robot's finger bases"
        )
        out.append("  finger_scales:  # robot finger length / (scale * human finger length)")
        out += [f"    {k}: {v}" for k, v in d.finger_scales.items()]
        if d.finger_offsets:
            out.append("  finger_offsets:  # [m] palm frame: targets about the robot finger's base")
            out += [f"    {k}: {_flow([_r(x) for x in v])}" for k, v in d.finger_offsets.items()]
    if d.freeze:
        out.append("freeze:  # joints above the palm, held (the targets are palm-relative)")
        out += [f"  {_flow(k)}: {_r(v)}" for k, v in d.freeze.items()]
    if d.couplings:
        out.append("couplings:  # from the model's joint equalities and actuated tendons")
        for joint, follows, ratio, offset in d.couplings:
            c = {"joint": joint, "follows": follows, "ratio": _r(ratio), "offset": _r(offset)}
            out.append(f"  - {_flow(c)}")
    n_pairs = len(robot.collision_pairs())
    dense = n_pairs > DENSE_PAIRS
    out += [
        "collision:  # body groups the IK keeps apart: fingers against later fingers,",
        "  # non-adjacent links of a finger, the distal links against the palm",
    ]
    if dense:
        out += [
            f"  # {n_pairs} collidable geom pairs: the LEAP config's cheaper guard",
            "  min_distance: 0.001",
            "  detection_distance: 0.004",
        ]
    else:
        out += ["  min_distance: 0.002", "  detection_distance: 0.01"]
    if resting:
        out.append(
            f"  exclude_resting: true  # {resting} body pair(s) already touch at the neutral "
            "pose (model artefacts): not collision-checked"
        )
    out.append("  pairs:")
    out += [f"    - {_flow([list(a), list(b)])}" for a, b in d.pairs]
    if d.kind != "gripper":
        out.append("ik:")
        ik = DENSE_IK if dense else IK_DEFAULTS
        out += [f"  {k}: {_flow(v)}" for k, v in ik.items()]
    out += [
        "safety:",
        "  penetration_tolerance: 0.001",
        "  backoff_steps: 8",
        "# actuators (model order): " + (", ".join(f"{a} ({t})" for a, t in d.actuators) or "none"),
    ]
    return "\n".join(out) + "\n"


def derived_config(
    robot: RobotHand,
    source: dict[str, str],
    name: str,
    display_name: str = "",
    notes: tuple[str, ...] = (),
) -> RetargetConfig:
    """The `RetargetConfig` of `derived_yaml` (the same text, parsed)."""
    text = derived_yaml(robot, source, name, display_name, notes=notes)
    return config_from_dict(yaml.safe_load(text), "")


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """[deg] angle between two vectors."""
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


__all__ = [
    "DENSE_IK",
    "DENSE_PAIRS",
    "IK_DEFAULTS",
    "SITE_PREFIX",
    "angle_between",
    "derived_config",
    "derived_yaml",
    "resting_contacts",
]
