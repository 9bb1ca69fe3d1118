"""Two robot hands over the network bridge: ``serve --hands 2`` and ``sim --hands 2``.

The publisher sends, per frame, each hand's `RobotCommand` as an ordinary ``command``
message (the left hand's first; each names its robot, e.g. ``allegro_left``, and carries
its root as ``base_pose``), each present hand's ``pose``, and a ``heartbeat`` when neither
hand is there. The subscriber routes commands to its hands by robot name
(`PairFollower`): once both hands' commands of one frame are in, it steps the
`PairSimulation` with them (built at the first complete frame, the bases where those
commands put them). A command for another robot is refused (a `SimulationError` that
`handbridge.remote.follow` counts).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from handbridge.errors import SimulationError, choices


class PairPublisherSink:
    """Publishes both hands' commands (and poses) of every `BimanualResult`."""

    def __init__(self, publisher: Any, *, poses: bool = True) -> None:
        self.publisher = publisher
        self.poses = poses

    def consume(self, result: Any) -> None:
        p, t, i = self.publisher, float(result.frame.timestamp), result.index
        for pose in result.poses:
            if self.poses and pose is not None:
                p.publish("pose", pose, t, i)
        for command in result.command.commands:
            p.publish("command", command, t, i)
        if all(pose is None for pose in result.poses):
            p.publish("heartbeat", {}, t, i)

    def close(self) -> None:
        self.publisher.close()


class PairFollower:
    """Steps a pair simulation with the (left, right) commands of each frame.

    Args:
        robots: the (left, right) `RobotHand`s.
        names: the (left, right) robot names commands carry (their configs' names).
        scene: the simulation scene.
        config: a `SimConfig` (None: the defaults).
    """

    def __init__(
        self, robots: Sequence[Any], names: Sequence[str], scene: str = "table", config: Any = None
    ) -> None:
        self.robots = tuple(robots)
        self.names = (str(names[0]), str(names[1]))
        self.scene = scene
        self.config = config
        self.simulation: Any = None
        self._pending: list[Any] = [None, None]
        self.frames = 0

    def step(self, command: Any) -> Any:
        """Take one hand's command; step when the frame's other hand is in.

        Returns:
            The `PairState` after a step, or None while the frame waits for a hand.

        Raises:
            SimulationError: a command for neither of the pair's robots.
        """
        if command.robot not in self.names:
            raise SimulationError(
                f"command is for robot {command.robot!r}; this pair runs "
                f"{choices(self.names)} (left, right)"
            )
        hand = self.names.index(command.robot)
        other = self._pending[1 - hand]
        if other is not None and int(other.index) < int(command.index):
            self._pending[1 - hand] = None  # that frame's partner never came: drop it
        self._pending[hand] = command
        left, right = self._pending
        if left is None or right is None or int(left.index) != int(right.index):
            return None
        self._pending = [None, None]
        if self.simulation is None:
            self.simulation = self._build(left, right)
        self.frames += 1
        return self.simulation.step((left, right))

    def _build(self, left: Any, right: Any) -> Any:
        from handbridge.sim import SimConfig
        from handbridge.sim.base import matrix_from_pose7
        from handbridge.sim.pair import PairSimulation

        starts = []
        for h, c in enumerate((left, right)):
            if np.size(c.base_pose) != 7:
                raise SimulationError(
                    f"the {('left', 'right')[h]} hand's command has no base_pose; a pair of "
                    "floating robot hands needs each root (serve --hands 2 sends them)"
                )
            starts.append(matrix_from_pose7(c.base_pose))
        return PairSimulation(
            self.robots, np.stack(starts), self.scene, self.config or SimConfig(), self.names
        )

    def render(self, width: int, height: int) -> np.ndarray:
        """An RGB image of both robots (black before the first frame)."""
        if self.simulation is None:
            return np.zeros((height, width, 3), np.uint8)
        return np.asarray(self.simulation.render(width, height))

    def close(self) -> None:
        """Release the simulation's renderers."""
        if self.simulation is not None:
            self.simulation.close()


__all__ = ["PairFollower", "PairPublisherSink"]
