"""Shorter physics steps near the object, where the robot's contacts with it are made.

A LEAP fingertip squeezing the cube at 3-4 N sat 1.3-2.3 mm inside it for tens of ms at the
2 ms step (fingertips closing at 0.1-2.5 m/s; the acceptance allows 1 mm): the contact (the
object's ``solref``, 4 ms, raised by MuJoCo to two physics steps at least) resolves its
light links' overlap in steps too coarse for it. At 1 ms steps, the same contact and time
constant, the same runs stay within 0.3 mm.

`StepRefiner` splits, for one frame at a time, each configured physics step into
`RefineConfig.near` steps while a robot geom may be within `RefineConfig.distance` of an
object geom (positions at the frame's start): both their bounding spheres and their
world-aligned bounding boxes are. Spheres alone counted Shadow's forearm (a 14 cm sphere)
near a cylinder it was 1-4 cm above, and split most in-air frames (latency +0.6 ms a
frame); the boxes are computed only for the pairs whose spheres are near. Far from the
object (reaching, the hand in the air) the physics runs at the configured step, so a frame
there costs what it did. The contacts keep their time constant: made two of the shorter
steps (2 ms) as well, the first touch pushed LEAP's sphere away in 3 of 3 tuning runs, and
split further while things move fast (up to 8 times, 0.5 mm a step) a ball falling 10 cm
onto the table sank 2.1 mm instead of 0.35 mm (the 4 ms contact is softer, relative to a
shorter step). Units: m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from handbridge.errors import SimulationError


@dataclass(frozen=True)
class RefineConfig:
    """When a frame's physics steps are split (see `StepRefiner`)."""

    near: int = 2
    """Physics steps per configured step while the robot is near the object; 1: never
    split."""
    distance: float = 0.01
    """[m] the gap between a robot geom's and an object geom's bounding spheres below which
    the robot is near the object."""

    def __post_init__(self) -> None:
        if not (isinstance(self.near, int) and self.near >= 1):
            raise SimulationError(f"refine near must be an int >= 1; got {self.near!r}")
        if not (
            isinstance(self.distance, int | float)
            and math.isfinite(self.distance)
            and self.distance >= 0
        ):
            raise SimulationError(f"refine distance must be >= 0 [m]; got {self.distance!r}")


class StepRefiner:
    """Into how many physics steps each configured step of the next frame is split.

    Args:
        model: the compiled scene.
        robot_geoms: (ngeom,) bool, the robot's geoms.
        object_geoms: (ngeom,) bool, the object's geoms (none: never split).
        config: a `RefineConfig`.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot_geoms: np.ndarray,
        object_geoms: np.ndarray,
        config: RefineConfig,
    ) -> None:
        collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        self._robot = np.flatnonzero(robot_geoms & collides)
        self._object = np.flatnonzero(object_geoms & collides)
        self._reach = model.geom_rbound[self._robot][:, None] + model.geom_rbound[self._object]
        # Each geom's bounding box in its own frame: centre and half sizes [m].
        self._box_centre = model.geom_aabb[:, :3].copy()
        self._box_half = model.geom_aabb[:, 3:].copy()
        self.config = config

    def _boxes(self, data: mujoco.MjData, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-aligned boxes around geoms ``ids``: (k, 3) centres and half sizes [m]."""
        rot = data.geom_xmat[ids].reshape(-1, 3, 3)
        centre = data.geom_xpos[ids] + (rot * self._box_centre[ids][:, None, :]).sum(axis=2)
        half = (np.abs(rot) * self._box_half[ids][:, None, :]).sum(axis=2)
        return centre, half

    def near(self, data: mujoco.MjData) -> bool:
        """Whether a robot geom may be within `RefineConfig.distance` of an object geom now:
        both their bounding spheres and their world-aligned bounding boxes are (the boxes
        are tested only for the pairs whose spheres are near)."""
        if self._object.size == 0 or self._robot.size == 0:
            return False
        robot, obj = data.geom_xpos[self._robot], data.geom_xpos[self._object]
        spheres = np.linalg.norm(robot[:, None, :] - obj[None, :, :], axis=2) - self._reach
        i, j = np.nonzero(spheres < self.config.distance)
        if i.size == 0:
            return False
        rc, rh = self._boxes(data, self._robot[i])
        oc, oh = self._boxes(data, self._object[j])
        apart = np.maximum(np.abs(rc - oc) - (rh + oh), 0.0)
        return bool(np.min(np.einsum("ki,ki->k", apart, apart)) < self.config.distance**2)

    def factor(self, data: mujoco.MjData) -> int:
        """The split for the frame that starts now (1: the configured step)."""
        return self.config.near if self.config.near > 1 and self.near(data) else 1


__all__ = ["RefineConfig", "StepRefiner"]
