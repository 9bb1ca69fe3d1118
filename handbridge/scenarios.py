"""The pick-and-lift scenario: the human's script and the robot's loop settings.

``--sequence pick_and_lift`` plays a scripted reach, grasp and lift. The human's table is
the robot's table mapped back by the workspace map, the robot's object starts where the
human's maps to, and the floating robot hand starts where the human's first wrist pose
maps. `handbridge demo` and ``benchmarks/bench_pick.py`` build the scenario from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from handbridge.errors import ConfigError
from handbridge.hand.joints import Side
from handbridge.render.pick import PickObject, PickScript
from handbridge.retarget.workspace import WorkspaceMap

PICK_SEQUENCE = "pick_and_lift"
"""The synthetic sequence that plays a `PickScript`."""


@dataclass(frozen=True)
class PickSetup:
    """What ``--sequence pick_and_lift`` changes in the loop."""

    script: PickScript
    """The human's reach, grasp and lift."""
    scene: str
    """The robot's scene: the object's own (its name)."""
    workspace: WorkspaceMap
    """Human wrist motion -> robot wrist motion, with its scale resolved."""


def pick_setup(
    sequence: str,
    obj: PickObject | None,
    robot: str,
    side: Side,
    workspace_scale: float | None = None,
) -> PickSetup | None:
    """The pick scenario of ``sequence`` with object ``obj``; None for other sequences.

    Args:
        sequence: the synthetic sequence's name.
        obj: the object (``cube``, ``cylinder``, ``mug``, ``sphere``); only with
            ``pick_and_lift``, which needs one.
        robot, side: the robot config whose hand scale fills an unset workspace scale.
        workspace_scale: robot metres per human metre of wrist motion (default: the
            robot's hand scale).
    """
    from handbridge.retarget.registry import config_for
    from handbridge.sim.scenes import OBJECT_SPAWN_SITE, load_scene

    if sequence != PICK_SEQUENCE:
        if obj is not None:
            raise ConfigError(f"--object goes with --sequence pick_and_lift, not {sequence!r}")
        return None
    if obj is None:
        raise ConfigError(
            "--sequence pick_and_lift needs --object: 'cube', 'cylinder', 'mug', 'sphere'"
        )
    ws = WorkspaceMap() if workspace_scale is None else WorkspaceMap(scale=workspace_scale)
    if ws.scale is None:
        ws = ws.with_scale(config_for(robot, side).scaling.scale)
    spec = load_scene(obj)
    table_to_world = np.eye(4)
    table_to_world[:3, 3] = spec.site(OBJECT_SPAWN_SITE).pos
    scale = float(config_for(robot, side).scaling.scale if ws.scale is None else ws.scale)
    script = PickScript(obj, scale, tuple(map(tuple, ws.pose_to_left(table_to_world))))
    return PickSetup(script=script, scene=obj, workspace=ws)


def place_robot(loop: Any, source: Any) -> None:
    """Start the floating robot hand where the human's first wrist pose maps (the
    scenario's start, like the object's place; from then on only the tracked wrist moves
    it). A loop without a floating wrist is left as it is."""
    if loop.wrist is None:
        return
    first = source.motion.sample([0.0]).wrist_poses[0]
    root = loop.wrist.mapper.target(source.world_to_left @ first)
    loop.simulation.reset(base=root)
    loop.wrist.safety.reset(root)


def object_start(source: Any, workspace: WorkspaceMap) -> tuple[float, ...]:
    """(7,) the robot object's start pose: the human's mapped by the workspace map."""
    from handbridge.retarget.teleop_safety import pose7

    first = source.motion.sample([0.0]).object_poses[0]
    return tuple(pose7(workspace.pose(source.world_to_left @ first)).tolist())
