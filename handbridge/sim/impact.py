"""Shorter physics steps, and a contact as stiff as they allow, while the object falls onto
the table.

A dropped object hit the table 0.5-1.5 m/s fast and sank 1.1-2.9 mm into it (frame ends;
a cylinder falling 6 cm, a mug 15 cm; the hand's lost cylinder in tuning run Shadow
cylinder 201): a contact is only found once the geoms overlap, up to one step's travel
(1.5 m/s x 2 ms = 3 mm) after they touch, and its time constant (the object's ``solref``,
4 ms) then resolves the overlap no faster. Shorter steps alone make it worse (the same 4 ms
is softer, relative to them: a ball falling 10 cm sank 2.1 mm instead of 0.35 mm at
eighth steps); so while the object may reach the table within the frame at speed,
`ImpactRefiner` splits the steps until one step's travel is at most
`ImpactConfig.step_travel` and the object's contacts take a time constant of two of the
shorter steps (the smallest MuJoCo keeps stable), restored after the frame. Whether the
object may reach the table within the frame, and how fast, counts gravity's pull over the
frame (a cube the hand let go of 63 mm up, falling at 0.71 m/s, covers 68 mm in a 66 ms
frame, not 47, and met the table at 1.26 m/s, 1.2 mm deep, in held-out pick Shadow cube
702). Frames without
a fast approach (the object resting, far above the table, or touched by the hand: held,
pushed or tipped, where a stiffer object contact would change the grasp) run as before.

Units: m, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from handbridge.errors import SimulationError


@dataclass(frozen=True)
class ImpactConfig:
    """When the steps of a frame are split for an object falling onto the table."""

    step_travel: float = 2.5e-4
    """[m] the most the object may move toward the table in one physics step while it may
    reach it within the frame; 0: never split."""
    max_split: int = 8
    """The largest split of one configured physics step."""

    def __post_init__(self) -> None:
        if not (
            isinstance(self.step_travel, int | float)
            and math.isfinite(self.step_travel)
            and self.step_travel >= 0
        ):
            raise SimulationError(f"impact step_travel must be >= 0 [m]; got {self.step_travel!r}")
        if not (isinstance(self.max_split, int) and self.max_split >= 1):
            raise SimulationError(f"impact max_split must be an int >= 1; got {self.max_split!r}")


def _boxes(
    data: mujoco.MjData, ids: np.ndarray, centre: np.ndarray, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World-aligned boxes around geoms ``ids``: (k, 3) centres and half sizes [m], from
    their local boxes (``centre``, ``half``: (ngeom, 3))."""
    rot = data.geom_xmat[ids].reshape(-1, 3, 3)
    world_centre = data.geom_xpos[ids] + (rot * centre[ids][:, None, :]).sum(axis=2)
    world_half = (np.abs(rot) * half[ids][:, None, :]).sum(axis=2)
    return world_centre, world_half


class ImpactRefiner:
    """Into how many physics steps each configured step of the next frame is split while
    the object falls onto the table, and the object's contact time constant meanwhile.

    Args:
        model: the compiled scene.
        robot_geoms: (ngeom,) bool, the robot's geoms.
        object_geoms: (ngeom,) bool, the object's geoms.
        table_geoms: (ngeom,) bool, the fixed scene's geoms (the table).
        object_dof: the first dof of the object's free joint (-1: no object).
        config: an `ImpactConfig`.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot_geoms: np.ndarray,
        object_geoms: np.ndarray,
        table_geoms: np.ndarray,
        object_dof: int,
        config: ImpactConfig,
    ) -> None:
        collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
        self._object = np.flatnonzero(object_geoms & collides)
        self._table = np.flatnonzero(table_geoms & collides)
        self._dof = int(object_dof)
        self._robot_geom = robot_geoms.copy()
        self._object_geom = object_geoms.copy()
        self._centre = model.geom_aabb[:, :3].copy()
        self._half = model.geom_aabb[:, 3:].copy()
        # How far the object's geoms reach from its body origin [m] (rotation's lever).
        body = model.geom_bodyid[self._object]
        lever = (
            np.linalg.norm(model.geom_pos[self._object], axis=1) + model.geom_rbound[self._object]
        )
        self._lever = float(np.max(lever)) if self._object.size and np.all(body == body[0]) else 0.0
        self._solref = model.geom_solref[self._object].copy()
        self._gravity = max(0.0, -float(model.opt.gravity[2]))
        # How far the object's world-aligned boxes reach from its body origin [m]: the body
        # height less this bounds their bottom from below (-1: several bodies, no bound).
        box_reach = (
            np.linalg.norm(model.geom_pos[self._object], axis=1)
            + np.linalg.norm(self._centre[self._object], axis=1)
            + np.linalg.norm(self._half[self._object], axis=1)
        )
        single = self._object.size > 0 and bool(np.all(body == body[0]))
        self._body = int(body[0]) if single else -1
        self._box_reach = float(np.max(box_reach)) if single else -1.0
        # The table's boxes never move (its geoms are welded to the world, none on a mocap
        # body): made once, from the model's own kinematics.
        self._table_boxes: tuple[np.ndarray, np.ndarray] | None = None
        self._table_top = math.inf
        if self._table.size and np.all(model.body_mocapid[model.geom_bodyid[self._table]] < 0):
            scratch = mujoco.MjData(model)
            mujoco.mj_kinematics(model, scratch)
            self._table_boxes = _boxes(scratch, self._table, self._centre, self._half)
            tc, th = self._table_boxes
            self._table_top = float(np.max(tc[:, 2] + th[:, 2]))
        self.config = config

    @property
    def active(self) -> bool:
        """Whether there is an object, a table and a split to make."""
        return (
            self._dof >= 0
            and self._object.size > 0
            and self._table.size > 0
            and self.config.step_travel > 0
            and self.config.max_split > 1
        )

    def approach_speed(self, data: mujoco.MjData) -> float:
        """[m/s] a bound on how fast a point of the object moves toward the table (down):
        its origin's downward speed plus its spin times its reach."""
        v = data.qvel[self._dof : self._dof + 6]
        return max(0.0, -float(v[2])) + float(np.linalg.norm(v[3:])) * self._lever

    def touched(self, data: mujoco.MjData) -> bool:
        """Whether a robot geom touches the object now."""
        geom = data.contact.geom[: data.ncon]
        if not len(geom):
            return False
        robot, obj = self._robot_geom[geom], self._object_geom[geom]
        pair = (robot[:, 0] & obj[:, 1]) | (obj[:, 0] & robot[:, 1])
        return bool(np.any(pair & (data.contact.dist[: data.ncon] <= 0)))

    def gap(self, data: mujoco.MjData) -> float:
        """[m] a lower bound on the object's distance to the table now (its geoms' and the
        table's world-aligned boxes)."""
        oc, oh = _boxes(data, self._object, self._centre, self._half)
        if self._table_boxes is None:
            tc, th = _boxes(data, self._table, self._centre, self._half)
        else:
            tc, th = self._table_boxes
        apart = np.abs(oc[:, None, :] - tc[None, :, :]) - (oh[:, None, :] + th[None, :, :])
        return float(np.sqrt(np.min(np.sum(np.maximum(apart, 0.0) ** 2, axis=2))))

    def factor(self, data: mujoco.MjData, timestep: float, frame_time: float) -> int:
        """The split for the frame that starts now (1: none), for configured ``timestep`` and
        ``frame_time`` [s]."""
        if not self.active:
            return 1
        speed = self.approach_speed(data)
        g = self._gravity
        # Falling freely, it covers at most this much within the frame.
        reach = speed * frame_time + 0.5 * g * frame_time**2
        if self._body >= 0:
            # Its boxes' bottom that far above the table's top: farther apart than the gap
            # test below would find (a cheap early answer for a held or falling object).
            bottom = float(data.xpos[self._body, 2]) - self._box_reach
            if bottom - self._table_top > reach:
                return 1
        gap = self.gap(data)
        if gap > reach:
            return 1
        # The speed at which it meets the table, falling the gap freely (at least its own).
        hit = math.sqrt(speed * speed + 2.0 * g * gap)
        if hit * timestep <= self.config.step_travel:
            return 1
        if self.touched(data):
            return 1
        return min(self.config.max_split, math.ceil(hit * timestep / self.config.step_travel))

    def stiffen(self, model: mujoco.MjModel, timestep: float) -> None:
        """Give the object's contacts a time constant of two physics steps of ``timestep``
        [s] (where theirs is longer)."""
        ref = self._solref.copy()
        ref[:, 0] = np.minimum(ref[:, 0], 2.0 * timestep)
        model.geom_solref[self._object] = ref

    def restore(self, model: mujoco.MjModel) -> None:
        """The object's own contact time constants back."""
        model.geom_solref[self._object] = self._solref


__all__ = ["ImpactConfig", "ImpactRefiner"]
