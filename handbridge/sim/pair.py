"""`PairSimulation`: two robot hands, each on its own floating base, in one MuJoCo scene.

Hand 0 is the user's LEFT hand (the tracker's hand axis). Each robot's spec is attached
with its own prefix (``left/``, ``right/``) on its own free-joint base, welded softly to
its own mocap target (`handbridge.sim.base`), so both hands move where their commands'
``base_pose`` says, contacts (with the table, the object, and with each other) pushing
back on the welds. Joint targets map BY NAME onto each robot's actuators, as in
`HandSimulation`. `step` takes a `handbridge.retarget.pair.PairCommand` (or two
`RobotCommand`s, None for a hand to keep its targets) and returns a `PairState`: a
`SimState` per hand (its joints, base and the contacts of its fingers with the object;
the grasp quality is not computed, NaN) and the deepest penetrations now, between the
hands and inside each.

Contacts between the two hands are stiff (`between_hands_contacts`: explicit contact
pairs with the solver's stiffest stable ``solref``, the dynamic ones between the two
robots excluded), and so are a hand's contacts with itself, as in `HandSimulation`
(`handbridge.sim.self_contact`); contacts with the table and the object are MuJoCo's.
With MuJoCo's default contact (0.02 s) two hands that meet at 0.1-0.3 m/s (fingers
and soft-welded bases lagging their commands) press several mm into each other
before the contact stops them.

Units: m, rad, s. World frame: z up (see `handbridge.sim.scenes`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.closing import Closeable
from handbridge.errors import SimulationError, choices
from handbridge.retarget.pair_guard import PAIR_PREFIXES, between_hands_pairs
from handbridge.sim.actuators import actuator_map, add_fallback_actuators, compensate_gravity
from handbridge.sim.base import (
    BASE_BODY,
    FloatingBaseConfig,
    PosePath,
    add_floating_base,
    check_root_pose,
    free_joints,
    pose7_from_matrix,
)
from handbridge.sim.config import SimConfig
from handbridge.sim.rendering import cached_renderer
from handbridge.sim.scenes import load_scene
from handbridge.sim.self_contact import SELF_CONTACT_TIMECONST_STEPS, stiff_self_contacts
from handbridge.sim.state import SimState

TARGETS: tuple[str, str] = ("left/handbridge_base_target", "right/handbridge_base_target")
"""The mocap body each hand's base is welded to."""

_ROBOT_OPTIONS = ("cone", "impratio", "integrator", "solver", "iterations", "ls_iterations",
                  "tolerance", "noslip_iterations", "jacobian")  # fmt: skip

PAIR_WELD = FloatingBaseConfig(timeconst=0.004)
"""The welds of a pair's bases (`PairSimulation`'s ``weld`` default): ``timeconst`` 4 ms
(2 physics steps at the 2 ms default; `FloatingBaseConfig`'s 10 ms lets a base moving
1 m/s trail its target by 1-3 cm, off the way the pair guard checked, into the other
hand), the rest `FloatingBaseConfig`'s defaults."""

BETWEEN_HANDS_TIMECONST_STEPS: float = 2.0
"""``solref`` time constant of the contacts between the two hands, in physics timesteps
(2 is MuJoCo's smallest stable one: the stiffest contact; at the 2 ms default, 4 ms
against MuJoCo's default 20 ms)."""

_CHUNK = 4
"""Physics steps between moves of the base targets within a frame (as `HandSimulation`)."""


def between_hands_contacts(spec: mujoco.MjSpec, timeconst: float) -> int:
    """Make the contacts between the two robots of a pair scene ``spec`` explicit pairs
    with ``solref`` (``timeconst`` [s], critically damped), excluding the dynamic ones
    between their bodies (`handbridge.retarget.pair_guard.between_hands_pairs`, which
    the pair guard builds its pairs with too). Returns the number of pairs added."""
    return between_hands_pairs(spec, solref=(timeconst, 1.0))


@dataclass(frozen=True, eq=False)
class PairState:
    """Both simulated hands after one frame.

    Attributes:
        states: (left, right) `SimState`s.
        between: [m] deepest penetration between the two robot hands now (0: none).
        within: (2,) [m] deepest penetration inside each hand now.
    """

    states: tuple[SimState, SimState]
    between: float
    within: np.ndarray

    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return self.states[0].time


class PairSimulation(Closeable):
    """Two robot hands on floating bases in one scene (see the module docstring).

    Args:
        robots: (left, right) `handbridge.retarget.RobotHand`s (specs copied, never
            changed); different robots may pair.
        starts: (2, 4, 4) root_to_world where each base starts (e.g.
            `PairRetargeter.roots` as matrices).
        scene: a name in `handbridge.sim.SCENES` or an MJCF path.
        config: timestep, frame time, gravity compensation, fallback actuators (its
            ``base``, ``mount`` and ``floating`` do not apply: both hands float, on
            ``weld``). The solver settings are the right robot's (one scene has one set).
        robot_names: (left, right) the names commands for each hand carry (their
            retarget configs' names); a command for another robot is refused.
        weld: the softness of both bases' welds (None: `PAIR_WELD`); its ``timeconst``
            at least two physics steps.

    Raises:
        SimulationError: a robot with a free joint, an unknown scene, a bad start pose,
            or a pair that does not compile.
    """

    def __init__(
        self,
        robots: Sequence[Any],
        starts: ArrayLike,
        scene: str | os.PathLike[str] = "empty",
        config: SimConfig | None = None,
        robot_names: Sequence[str] | None = None,
        weld: FloatingBaseConfig | None = None,
    ) -> None:
        if len(robots) != 2:
            raise SimulationError(
                f"a pair simulation needs 2 robots (left, right), got {len(robots)}"
            )
        self.robots = tuple(robots)
        self.config = cfg = config or SimConfig()
        self.weld = weld or PAIR_WELD
        if self.weld.timeconst < 2 * cfg.timestep:
            raise SimulationError(
                f"weld timeconst {self.weld.timeconst} s is under two physics steps "
                f"(2 x {cfg.timestep} s)"
            )
        self.scene = os.fspath(scene)
        start = np.asarray(starts, dtype=float)
        if start.shape != (2, 4, 4):
            raise SimulationError(
                f"starts must be (2, 4, 4) root_to_world poses; got {start.shape}"
            )
        self._start = np.stack([pose7_from_matrix(check_root_pose(s)) for s in start])
        names = robot_names or [r.name for r in robots]
        self.robot_names = (str(names[0]), str(names[1]))
        spec = load_scene(scene)
        spec.option.timestep = cfg.timestep
        for opt in _ROBOT_OPTIONS:
            setattr(spec.option, opt, getattr(self.robots[1].spec.option, opt))
        for h, (robot, prefix) in enumerate(zip(self.robots, PAIR_PREFIXES, strict=True)):
            if free_joints(robot.model):
                raise SimulationError(
                    f"robot {robot.name!r} already has a free joint "
                    f"({choices(free_joints(robot.model))}); a floating base needs a fixed root"
                )
            child = robot.spec.copy()
            for key in list(child.keys):
                child.delete(key)
            for opt in _ROBOT_OPTIONS:  # the right robot's solver settings for both
                setattr(child.option, opt, getattr(spec.option, opt))
            if cfg.fallback_kp is not None:
                add_fallback_actuators(child, robot, cfg.fallback_kp)
            frame = add_floating_base(
                spec, self._start[h, :3], self._start[h, 3:], prefix, self.weld, TARGETS[h]
            )
            spec.attach(child, prefix=prefix, frame=frame)
        if cfg.gravity_compensation:
            compensate_gravity(spec, PAIR_PREFIXES)
        between_hands_contacts(spec, BETWEEN_HANDS_TIMECONST_STEPS * cfg.timestep)
        for prefix in PAIR_PREFIXES:
            stiff_self_contacts(spec, prefix, SELF_CONTACT_TIMECONST_STEPS * cfg.timestep)
        try:
            self.model = spec.compile()
        except ValueError as exc:
            pair = " + ".join(r.name for r in self.robots)
            raise SimulationError(
                f"robot pair {pair} in scene {self.scene!r} does not compile: {exc}"
            ) from None
        m = self.model
        self.data = mujoco.MjData(m)
        self._maps = [
            actuator_map(m, p, tuple(r.joint_names))
            for r, p in zip(self.robots, PAIR_PREFIXES, strict=True)
        ]
        self._mocap = [int(m.body_mocapid[m.body(t).id]) for t in TARGETS]
        self._base_body = [int(m.body(p + BASE_BODY).id) for p in PAIR_PREFIXES]
        self._base_qadr = [int(m.jnt_qposadr[m.body_jntadr[b]]) for b in self._base_body]
        hand_of_body = np.full(m.nbody, -1, dtype=int)
        for b in range(m.nbody):
            for h, p in enumerate(PAIR_PREFIXES):
                if m.body(b).name.startswith(p):
                    hand_of_body[b] = h
        self.geom_hand = hand_of_body[m.geom_bodyid]
        """(ngeom,) the hand of each geom (0 left, 1 right, -1 the scene)."""
        free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
                and not m.joint(j).name.startswith(PAIR_PREFIXES)]  # fmt: skip
        self._object_qadr = int(m.jnt_qposadr[free[0]]) if free else -1
        obj_body = int(m.jnt_bodyid[free[0]]) if free else -1
        self._object_geom = (m.geom_bodyid == obj_body) if free else np.zeros(m.ngeom, bool)
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.reset()

    def reset(self, starts: ArrayLike | None = None) -> PairState:
        """Back to time 0: both robots at their reference poses (clipped into the
        limits), bases at ``starts`` (2, 4, 4) (None: as built)."""
        if starts is not None:
            s = np.asarray(starts, dtype=float).reshape(2, 4, 4)
            self._start = np.stack([pose7_from_matrix(check_root_pose(x)) for x in s])
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._targets = []
        for h, mp in enumerate(self._maps):
            q0 = np.clip(m.qpos0[mp.qpos_adr], mp.limits[:, 0], mp.limits[:, 1])
            d.qpos[mp.qpos_adr] = q0
            d.ctrl[mp.actuator_ids] = np.clip(mp.ctrl_from_q @ q0, mp.ctrl_lo, mp.ctrl_hi)
            self._targets.append(np.full(len(mp.joint_names), np.nan))
            d.mocap_pos[self._mocap[h]] = self._start[h, :3]
            d.mocap_quat[self._mocap[h]] = self._start[h, 3:]
            a = self._base_qadr[h]
            d.qpos[a : a + 7] = self._start[h]
        self._goal = self._start.copy()
        self._index = 0
        mujoco.mj_forward(m, d)
        return self.state()

    def set_targets(self, hand: int, command: Any) -> None:
        """Set one hand's joint targets [rad] (a `RobotCommand` for that hand's robot) and
        its base goal (the command's ``base_pose``, when it has one).

        Raises:
            SimulationError: a command for another robot, unknown joint names, non-finite
                targets.
        """
        if command.robot != self.robot_names[hand]:
            raise SimulationError(
                f"hand {hand} runs {self.robot_names[hand]!r}; the command is for robot "
                f"{command.robot!r}; valid: {choices(self.robot_names)} (left, right)"
            )
        mp = self._maps[hand]
        lookup = {n: i for i, n in enumerate(mp.joint_names)}
        unknown = [n for n in command.joint_names if n not in lookup]
        if unknown:
            raise SimulationError(
                f"command names joints the {self.robots[hand].name} robot does not have: "
                f"{choices(unknown)}"
            )
        q = np.asarray(command.q, dtype=float)
        if not np.all(np.isfinite(q)):
            raise SimulationError(f"non-finite joint targets for hand {hand}")
        cols = np.array([lookup[n] for n in command.joint_names], dtype=int)
        self._targets[hand][cols] = q
        d = self.data
        full = np.where(np.isnan(self._targets[hand]), d.qpos[mp.qpos_adr], self._targets[hand])
        d.ctrl[mp.actuator_ids] = np.clip(mp.ctrl_from_q @ full, mp.ctrl_lo, mp.ctrl_hi)
        base = np.asarray(getattr(command, "base_pose", np.zeros(0)), dtype=float)
        if base.size == 7:
            self._goal[hand] = base

    def step(self, command: Any = None) -> PairState:
        """Apply a `PairCommand` (or a (left, right) pair of `RobotCommand`s, either None
        to keep that hand's targets; None: keep both) and simulate one frame."""
        if command is not None:
            cmds = getattr(command, "commands", command)
            for h in range(2):
                if cmds[h] is not None:
                    self.set_targets(h, cmds[h])
            # a PairCommand's index, else (a tuple) the right hand's or the left's command's
            given = [c for c in cmds[::-1] if c is not None]
            index = (
                command.index if hasattr(command, "commands") else given[0].index if given else None
            )
        else:
            index = None
        d, n = self.data, self.config.substeps
        paths = [PosePath(self.base_target(h), self._goal[h]) for h in range(2)]
        done = 0
        while done < n:
            chunk = min(_CHUNK, n - done)
            done += chunk
            for h in range(2):
                paths[h].at(done / n, d.mocap_pos[self._mocap[h]], d.mocap_quat[self._mocap[h]])
            mujoco.mj_step(self.model, d, nstep=chunk)
        if not np.all(np.isfinite(d.qpos)):
            raise SimulationError(f"simulation diverged at t = {d.time:.3f} s (NaN in qpos)")
        self._index = int(index) if index is not None else self._index + 1
        return self.state()

    def base_pose(self, hand: int) -> np.ndarray:
        """(7,) the hand's root pose now (position [m] + quaternion, world)."""
        b = self._base_body[hand]
        return np.concatenate([self.data.xpos[b], self.data.xquat[b]])

    def base_target(self, hand: int) -> np.ndarray:
        """(7,) where the hand's weld pulls its root now."""
        k = self._mocap[hand]
        return np.concatenate([self.data.mocap_pos[k], self.data.mocap_quat[k]])

    def penetrations(self) -> tuple[float, np.ndarray]:
        """[m] deepest penetration between the hands now, and (2,) inside each."""
        d, n = self.data, self.data.ncon
        within = np.zeros(2)
        if n == 0:
            return 0.0, within
        depth = np.maximum(-d.contact.dist[:n], 0.0)
        hands = self.geom_hand[d.contact.geom[:n]]
        robot = hands >= 0
        between = robot.all(axis=1) & (hands[:, 0] != hands[:, 1])
        for h in range(2):
            sel = (hands[:, 0] == h) & (hands[:, 1] == h)
            if sel.any():
                within[h] = float(depth[sel].max())
        return (float(depth[between].max()) if between.any() else 0.0), within

    def _hand_state(self, h: int) -> SimState:
        m, d, mp = self.model, self.data, self._maps[h]
        n = d.ncon
        geom = d.contact.geom[:n]
        mine = self.geom_hand[geom] == h
        obj = self._object_geom[geom]
        sel = np.flatnonzero((mine[:, 0] & obj[:, 1]) | (obj[:, 0] & mine[:, 1]))
        frames = d.contact.frame[sel].reshape(-1, 3, 3)
        forces = np.zeros((len(sel), 3))
        local = np.zeros(6)
        for row, c in enumerate(sel):
            mujoco.mj_contactForce(m, d, int(c), local)
            onto = 1.0 if mine[c, 0] else -1.0  # the force acts on geom2
            forces[row] = onto * local[:3] @ frames[row]
        sign = np.where(mine[sel, 0], 1.0, -1.0)[:, None]
        robot_geom = np.where(mine[sel, 0], geom[sel, 0], geom[sel, 1])
        bodies = [
            m.body(int(b)).name.removeprefix(PAIR_PREFIXES[h]) for b in m.geom_bodyid[robot_geom]
        ]
        pose = (
            d.qpos[self._object_qadr : self._object_qadr + 7].copy()
            if self._object_qadr >= 0
            else np.zeros(0)
        )
        return SimState(
            time=float(d.time),
            index=self._index,
            robot=self.robots[h].name,
            joint_names=mp.joint_names,
            qpos=d.qpos[mp.qpos_adr],
            qvel=d.qvel[mp.dof_adr],
            targets=self._targets[h],
            object_pose=pose,
            contact_positions=d.contact.pos[sel].copy(),
            contact_normals=sign * frames[:, 0, :],
            contact_forces=forces,
            contact_distances=d.contact.dist[sel].copy(),
            contact_bodies=tuple(bodies),
            grasp_epsilon=math.nan,
            grasp_volume=math.nan,
            force_closure=False,
            base_pose=self.base_pose(h),
            base_target=self.base_target(h),
        )

    def state(self) -> PairState:
        """The current `PairState`."""
        between, within = self.penetrations()
        return PairState((self._hand_state(0), self._hand_state(1)), between, within)

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of both hands from a free camera that
        frames them (shadows and reflections off, no multisampling)."""
        m = self.model
        renderer = cached_renderer(m, self._renderers, width, height)
        points = self.data.geom_xpos[self.geom_hand >= 0]
        lo, hi = points.min(axis=0), points.max(axis=0)
        cam = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(m, cam)
        cam.lookat[:] = 0.5 * (lo + hi)
        radius = 0.5 * float(np.linalg.norm(hi - lo)) + 0.05
        cam.distance = max(0.35, radius / math.sin(0.5 * math.radians(float(m.vis.global_.fovy))))
        cam.azimuth, cam.elevation = 90.0, -20.0
        renderer.update_scene(self.data, camera=cam)
        return renderer.render().copy()

    def close(self) -> None:
        """Release the renderers (safe to call twice)."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


__all__ = [
    "BETWEEN_HANDS_TIMECONST_STEPS",
    "PAIR_PREFIXES",
    "PAIR_WELD",
    "TARGETS",
    "PairSimulation",
    "PairState",
    "between_hands_contacts",
]
