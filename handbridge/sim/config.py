"""`SimConfig`: the settings of a `handbridge.sim.simulation.HandSimulation`.

Units: m, s, N.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import SimulationError
from handbridge.sim.base import BaseMode, FloatingBaseConfig, check_base_mode
from handbridge.sim.force_limit import check_finger_force
from handbridge.sim.impact import ImpactConfig
from handbridge.sim.refine import RefineConfig
from handbridge.sim.touch_speed import check_touch_speed
from handbridge.transforms import check_transform, transform_from

MAX_TIMESTEP = 0.002
"""Largest physics timestep [s] allowed: physics runs at >= 500 Hz."""


@dataclass(frozen=True)
class SimConfig:
    """Settings of a `HandSimulation`."""

    timestep: float = MAX_TIMESTEP
    """Physics timestep [s]; at most `MAX_TIMESTEP` (>= 500 Hz)."""
    frame_time: float = 1.0 / 30.0
    """Simulated time per `step` call [s]; rounded to whole substeps."""
    mount: tuple[tuple[float, ...], ...] | None = None
    """(4, 4) hand_to_world pose of the robot's model frame; None: the scene's ``hand_mount``
    site."""
    object_pose: tuple[float, ...] | None = None
    """(7,) initial object position [m] + quaternion (w, x, y, z) in the world; None: where the
    scene spawns it."""
    gravity_compensation: bool = True
    """Cancel gravity on the robot's bodies (as a real hand's controller does), so the position
    servos track without a gravity sag."""
    quality: bool = True
    """Compute the grasp quality (epsilon, force closure) every frame (0.1-2 ms for up to ~20
    contacts); when False, epsilon and volume are NaN."""
    volume: bool = False
    """Also compute the volume quality every frame; it needs the full 6-D hull of the grasp
    wrench space (10-500 ms for 4-20 contacts, too slow for a live loop); when False (the
    default) the volume is NaN under force closure (0 without) and `HandSimulation.grasp_quality`
    gives it on request."""
    mu: float | None = None
    """Friction coefficient for the grasp quality; None: each contact's own (MuJoCo's sliding
    friction of the geom pair)."""
    torsion: float | None = None
    """Soft-finger torsional friction for the quality [m]; None: each contact's own (what MuJoCo
    simulates: the pair's torsional friction where its condim >= 4, else 0); 0 = GraspIt's hard
    point contacts."""
    fallback_kp: float | None = 2.0
    """Stiffness [N m/rad or N/m] of the position actuator (critically damped) added to each
    joint that no actuator, tendon actuator or joint equality drives (models imported from URDF
    have none); None: add none."""
    finger_force: float | None = 8.0
    """[N] about the hardest a robot actuator pushes any one contact with the object: while
    the robot touches it, each actuator's force range that way is this times its lever at
    the contact (`handbridge.sim.force_limit`); None: the models' own ranges only."""
    touch_speed: float | None = 0.3
    """[m/s] the fastest a robot point keeps moving into the object once they touch: the
    rest of its approach speed is taken by a plastic impact at the contact
    (`handbridge.sim.touch_speed`); None: MuJoCo's soft contacts alone."""
    contact_margin: float = 1e-3
    """Contacts up to this distance apart [m] count for the quality."""
    merge_distance: float = 5e-3
    """Contacts of one robot body within this distance [m] of a cluster's first contact are
    merged into one (MuJoCo reports several per geom pair for one patch) before the quality; 0
    merges only exact repeats."""
    base: BaseMode = "auto"
    """``"fixed"`` (bolted to the mount), ``"floating"`` (the root on a soft weld to a target
    pose, `HandSimulation.set_base_target`; see `handbridge.sim.base`) or ``"auto"``: floating in
    scenes with an object."""
    floating: FloatingBaseConfig = field(default_factory=FloatingBaseConfig)
    """The weld's softness when floating."""
    refine: RefineConfig = field(default_factory=RefineConfig)
    """How much shorter the physics steps are near the object (`handbridge.sim.refine`)."""
    impact: ImpactConfig = field(default_factory=ImpactConfig)
    """How much shorter the physics steps are while the object falls onto the table
    (`handbridge.sim.impact`)."""

    def __post_init__(self) -> None:
        check_base_mode(self.base)
        if not isinstance(self.impact, ImpactConfig):
            raise SimulationError(
                f"impact must be an ImpactConfig; got {type(self.impact).__name__}"
            )
        if not isinstance(self.refine, RefineConfig):
            raise SimulationError(
                f"refine must be a RefineConfig; got {type(self.refine).__name__}"
            )
        if not isinstance(self.floating, FloatingBaseConfig):
            raise SimulationError(
                f"floating must be a FloatingBaseConfig; got {type(self.floating).__name__}"
            )
        if not (math.isfinite(self.timestep) and 0 < self.timestep <= MAX_TIMESTEP):
            raise SimulationError(
                f"timestep must be in (0, {MAX_TIMESTEP}] s (physics >= 500 Hz); got "
                f"{self.timestep}"
            )
        if not (math.isfinite(self.frame_time) and self.frame_time >= self.timestep):
            raise SimulationError(
                f"frame_time must be >= timestep ({self.timestep} s); got {self.frame_time}"
            )
        if self.mount is not None:
            m = check_transform(self.mount, "mount", SimulationError)
            object.__setattr__(self, "mount", tuple(map(tuple, m.tolist())))
        if self.object_pose is not None:
            p = np.asarray(self.object_pose, dtype=float)
            if p.shape != (7,) or not np.all(np.isfinite(p)) or np.linalg.norm(p[3:]) < 1e-9:
                raise SimulationError(
                    f"object_pose must be (7,): position + non-zero quaternion; got {p.shape}"
                )
            object.__setattr__(self, "object_pose", tuple(p.tolist()))
        if self.fallback_kp is not None and not (
            math.isfinite(self.fallback_kp) and self.fallback_kp > 0
        ):
            raise SimulationError(f"fallback_kp must be > 0 or None; got {self.fallback_kp}")
        check_finger_force(self.finger_force)
        check_touch_speed(self.touch_speed)
        if self.mu is not None and not (math.isfinite(self.mu) and self.mu >= 0):
            raise SimulationError(f"mu must be >= 0 or None; got {self.mu}")
        for name in ("torsion", "contact_margin", "merge_distance"):
            value = getattr(self, name)
            if name == "torsion" and value is None:
                continue
            if not (math.isfinite(value) and value >= 0):
                extra = " or None (each contact's own)" if name == "torsion" else ""
                raise SimulationError(f"{name} must be a finite number >= 0{extra}; got {value}")

    @property
    def substeps(self) -> int:
        """Physics steps per frame."""
        return max(1, round(self.frame_time / self.timestep))


def mount_from_pose(position: ArrayLike, rotation: ArrayLike) -> tuple[tuple[float, ...], ...]:
    """A `SimConfig.mount` from a position [m] (3,) and a rotation matrix (3, 3)."""
    return tuple(map(tuple, transform_from(rotation, position).tolist()))


__all__ = ["MAX_TIMESTEP", "SimConfig", "mount_from_pose"]
