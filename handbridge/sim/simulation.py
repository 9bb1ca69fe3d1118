"""`HandSimulation`: a robot hand in a MuJoCo scene, its position actuators tracking commands.

The robot's spec is attached (``MjSpec.attach``, names prefixed ``robot/``) at the scene's
``hand_mount`` site or at a given mount pose, with its own actuators, tendons and contact
exclusions. `step` maps a `RobotCommand`'s joint targets BY NAME onto the actuators
(joint actuators take their joint's target times the gear; tendon actuators take the
tendon's length at the target, e.g. Shadow's ``*FJ0`` take J1 + J2), runs the physics for
one frame (several substeps of at most 2 ms, i.e. >= 500 Hz), and reports a `SimState`
with the robot-object contacts (forces from ``mj_contactForce``) and GraspIt's grasp
quality of those contacts.

Shadow's coupled fingers: one actuator drives J1 + J2 through a fixed tendon, so only their
sum is controlled; how it splits between J1 and J2 is left to the model's passive dynamics
(as on the real hand), and may differ from the split in the command.

Units: m, rad, s, N. World frame: z up (see `handbridge.sim.scenes`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.closing import Closeable
from handbridge.errors import HandbridgeError, SimulationError, choices
from handbridge.sim.actuators import actuator_map, add_fallback_actuators, compensate_gravity
from handbridge.sim.base import (
    TARGET_BODY,
    PosePath,
    add_floating_base,
    check_root_pose,
    free_joints,
    matrix_from_pose7,
    pose7_from_matrix,
    scene_has_free_body,
)
from handbridge.sim.config import SimConfig
from handbridge.sim.force_limit import ContactForceLimit
from handbridge.sim.impact import ImpactRefiner
from handbridge.sim.quality import NO_CLOSURE, GraspQuality, grasp_quality, merge_contacts
from handbridge.sim.refine import StepRefiner
from handbridge.sim.rendering import cached_renderer
from handbridge.sim.scenes import HAND_MOUNT_SITE, load_scene
from handbridge.sim.self_contact import SELF_CONTACT_TIMECONST_STEPS, stiff_self_contacts
from handbridge.sim.state import SimState
from handbridge.sim.table_contact import stiff_table_contacts
from handbridge.sim.touch_speed import TouchSpeedLimit
from handbridge.transforms import quat_from_matrix

ROBOT_PREFIX = "robot/"
"""Prefix of every robot name inside the simulation model."""

BASE_SUBSTEPS = 4
"""Physics steps between moves of a floating base's target within a frame."""


_ROBOT_OPTIONS = (
    "cone",
    "impratio",
    "integrator",
    "solver",
    "iterations",
    "ls_iterations",
    "tolerance",
    "noslip_iterations",
    "jacobian",
)


class _Robot(Protocol):
    """What the simulation needs of a `handbridge.retarget.RobotHand`."""

    @property
    def name(self) -> str: ...
    @property
    def side(self) -> str: ...
    @property
    def spec(self) -> mujoco.MjSpec: ...
    @property
    def model(self) -> mujoco.MjModel: ...
    @property
    def joint_names(self) -> tuple[str, ...]: ...


class _Command(Protocol):
    """What the simulation needs of a `handbridge.retarget.RobotCommand`."""

    robot: str
    joint_names: Sequence[str]
    q: np.ndarray
    index: int


class HandSimulation(Closeable):
    """A robot hand (fixed base) and optionally one free object in a MuJoCo scene.

    Args:
        robot: a `handbridge.retarget.RobotHand` (anything with ``name``, ``spec`` and
            ``joint_names``); its spec is copied, never changed.
        scene: a name in `handbridge.sim.scenes.SCENES` or a path to an MJCF file.
        config: a `SimConfig`; the defaults: 2 ms steps, 1/30 s frames.
        robot_name: another name commands for this robot may carry (`RobotCommand.robot`
            is the retarget config's name, e.g. ``allegro_right``; shipped config names
            are recognised without it).

    Raises:
        SimulationError: unknown scene (the valid ones are listed), a scene without a
            ``hand_mount`` site and no mount pose, or a model that does not compile.
    """

    def __init__(
        self,
        robot: _Robot,
        scene: str | os.PathLike[str] = "empty",
        config: SimConfig | None = None,
        robot_name: str | None = None,
    ) -> None:
        self.robot = robot
        self._names: dict[str, bool] = {robot.name: True}
        if robot_name is not None:
            self._names[robot_name] = True
        self.scene = os.fspath(scene)
        self.config = config or SimConfig()
        cfg = self.config
        spec = load_scene(scene)
        spec.option.timestep = cfg.timestep
        if cfg.mount is not None:
            mount = np.asarray(cfg.mount)
            pos, quat = mount[:3, 3], quat_from_matrix(mount[:3, :3])
        else:
            names = [s.name for s in spec.sites]
            if HAND_MOUNT_SITE not in names:
                raise SimulationError(
                    f"scene {self.scene!r} has no {HAND_MOUNT_SITE!r} site and no mount pose "
                    f"was given; its sites: {choices(names) or 'none'}"
                )
            site = spec.site(HAND_MOUNT_SITE)
            if site.parent.name != "world":
                raise SimulationError(f"site {HAND_MOUNT_SITE!r} must be a child of the world")
            pos, quat = np.array(site.pos), np.array(site.quat)
        child = robot.spec.copy()
        # The robot's solver settings are tuned for it: the scene adopts them (attach keeps
        # the parent's and warns otherwise); the timestep stays the configured one.
        for opt in _ROBOT_OPTIONS:
            setattr(spec.option, opt, getattr(child.option, opt))
        for key in list(child.keys):  # keyframes sized for the robot alone would not fit
            child.delete(key)
        self.floating = cfg.base == "floating" or (cfg.base == "auto" and scene_has_free_body(spec))
        if self.floating and free_joints(robot.model):
            raise SimulationError(
                f"robot {robot.name!r} already has a free joint "
                f"({choices(free_joints(robot.model))}); a floating base needs a hand whose "
                "root is fixed in its model: remove the free joint or use base='fixed'"
            )
        if cfg.fallback_kp is not None:
            add_fallback_actuators(child, robot, cfg.fallback_kp)
        if self.floating:
            frame = add_floating_base(spec, pos, quat, ROBOT_PREFIX, cfg.floating)
        else:
            frame = spec.worldbody.add_frame(pos=pos, quat=quat)
        spec.attach(child, prefix=ROBOT_PREFIX, frame=frame)
        if cfg.gravity_compensation:
            compensate_gravity(spec, ROBOT_PREFIX)
        stiff_self_contacts(spec, ROBOT_PREFIX, SELF_CONTACT_TIMECONST_STEPS * cfg.timestep)
        stiff_table_contacts(spec, ROBOT_PREFIX, SELF_CONTACT_TIMECONST_STEPS * cfg.timestep)
        try:
            self.model = spec.compile()
        except ValueError as exc:
            raise SimulationError(
                f"robot {robot.name!r} in scene {self.scene!r} does not compile: {exc}"
            ) from None
        self._spec = spec
        self.data = mujoco.MjData(self.model)
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._index = 0
        self._mount = np.concatenate([pos, quat / np.linalg.norm(quat)])
        self._setup_robot()
        self._setup_object()
        if cfg.object_pose is not None and self._object_body < 0:
            from handbridge.sim.scenes import SCENES

            with_object = [n for n, info in SCENES.items() if info.object_file]
            raise SimulationError(
                f"scene {self.scene!r} has no object to place at object_pose; scenes with "
                f"one: {choices(with_object)} (or an MJCF file with a free body)"
            )
        self._setup_base()
        self._refiner = StepRefiner(self.model, self._robot_geom, self._object_geom, cfg.refine)
        m = self.model
        fixed = (m.body_weldid[m.geom_bodyid] == 0) & ~self._robot_geom & ~self._object_geom
        dof = int(m.jnt_dofadr[m.body_jntadr[self._object_body]]) if self._object_body >= 0 else -1
        self._impact = ImpactRefiner(m, self._robot_geom, self._object_geom, fixed, dof, cfg.impact)
        self._force_limit = None
        if cfg.finger_force is not None and self._object_body >= 0:
            self._force_limit = ContactForceLimit(
                m, self._act_ids, self._act_map, self._vadr, self._robot_geom,
                self._object_geom, cfg.finger_force,
            )  # fmt: skip
        self._touch_speed = None
        if cfg.touch_speed is not None and self._object_body >= 0:
            self._touch_speed = TouchSpeedLimit(
                m, self._robot_geom, self._object_geom, cfg.touch_speed
            )
        self.reset()

    # ----------------------------------------------------------------- set-up
    def _setup_robot(self) -> None:
        m = self.model
        drive = actuator_map(m, ROBOT_PREFIX, tuple(self.robot.joint_names))
        self.joint_names: tuple[str, ...] = drive.joint_names
        self._jnt_ids = drive.joint_ids
        self._qadr = drive.qpos_adr
        self._vadr = drive.dof_adr
        self.limits = drive.limits
        self._act_ids = drive.actuator_ids
        self._act_map = drive.ctrl_from_q
        self._ctrl_lo, self._ctrl_hi = drive.ctrl_lo, drive.ctrl_hi
        body_is_robot = np.array(
            [m.body(b).name.startswith(ROBOT_PREFIX) for b in range(m.nbody)], dtype=bool
        )
        self._robot_geom = body_is_robot[m.geom_bodyid]
        self._cmd_cache: dict[tuple[str, ...], np.ndarray] = {}

    def _setup_object(self) -> None:
        m = self.model
        free = [
            j
            for j in range(m.njnt)
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
            and not m.joint(j).name.startswith(ROBOT_PREFIX)
        ]
        self._object_body = int(m.jnt_bodyid[free[0]]) if free else -1
        self._object_qadr = int(m.jnt_qposadr[free[0]]) if free else -1
        if self._object_body < 0:
            self._object_geom = np.zeros(m.ngeom, dtype=bool)
            self.object_radius = 0.0
            return
        # The object's subtree (a body and its children).
        in_obj = np.zeros(m.nbody, dtype=bool)
        for b in range(m.nbody):
            p = b
            while p > 0 and p != self._object_body:
                p = m.body_parentid[p]
            in_obj[b] = p == self._object_body
        self._object_geom = in_obj[m.geom_bodyid]
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        com = d.xipos[self._object_body]
        gid = np.flatnonzero(self._object_geom)
        # GraspIt's torque scale: the object's maximum radius about its centre of mass.
        reach = np.linalg.norm(d.geom_xpos[gid] - com, axis=1) + m.geom_rbound[gid]
        self.object_radius = float(np.max(reach))

    def _setup_base(self) -> None:
        m = self.model
        if not self.floating:
            self._mocap = -1
            return
        self._mocap = int(m.body_mocapid[m.body(TARGET_BODY).id])
        self._base_body = int(m.body(ROBOT_PREFIX + "handbridge_base").id)

    # ----------------------------------------------------------------- base
    def set_base_target(self, root_to_world: ArrayLike) -> None:
        """Where the floating root should go: a (4, 4) ``root_to_world`` pose [m] of the
        robot's model frame; the next `step` moves the weld's target there smoothly.

        Raises:
            SimulationError: a fixed base, or not a rigid (4, 4) pose.
        """
        if not self.floating:
            raise SimulationError(
                f"the {self.robot.name} hand in scene {self.scene!r} has a fixed base; "
                "build the simulation with SimConfig(base='floating') to move it"
            )
        self._base_goal = pose7_from_matrix(check_root_pose(root_to_world))

    def base_pose(self) -> np.ndarray:
        """(7,) the robot root's pose now, position [m] + quaternion (w, x, y, z), world;
        the mount for a fixed base."""
        if not self.floating:
            return self._mount.copy()
        d = self.data
        return np.concatenate([d.xpos[self._base_body], d.xquat[self._base_body]])

    def base_target(self) -> np.ndarray:
        """(7,) where the weld pulls the root to now (the mount for a fixed base)."""
        if not self.floating:
            return self._mount.copy()
        d = self.data
        return np.concatenate([d.mocap_pos[self._mocap], d.mocap_quat[self._mocap]])

    # ----------------------------------------------------------------- control
    def reset(self, base: ArrayLike | None = None) -> SimState:
        """Back to time 0: robot at its reference pose clipped into limits, held there.

        Args:
            base: (4, 4) root_to_world where a floating base starts (and its target);
                None: the mount. A scenario's start, not a move: nothing is simulated.
        """
        if base is not None:
            if not self.floating:
                raise SimulationError("a fixed base cannot be placed; it stays at its mount")
            self._mount = pose7_from_matrix(check_root_pose(base))
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        if self._force_limit is not None:
            self._force_limit.restore()
        q0 = np.clip(m.qpos0[self._qadr], self.limits[:, 0], self.limits[:, 1])
        d.qpos[self._qadr] = q0
        if self.config.object_pose is not None and self._object_qadr >= 0:
            pose = np.asarray(self.config.object_pose)
            d.qpos[self._object_qadr : self._object_qadr + 3] = pose[:3]
            d.qpos[self._object_qadr + 3 : self._object_qadr + 7] = pose[3:] / np.linalg.norm(
                pose[3:]
            )
        self._targets = np.full(len(self.joint_names), np.nan)
        d.ctrl[self._act_ids] = np.clip(self._act_map @ q0, self._ctrl_lo, self._ctrl_hi)
        self._index = 0
        self._base_goal = self._mount.copy()
        if self.floating:
            d.mocap_pos[self._mocap] = self._mount[:3]
            d.mocap_quat[self._mocap] = self._mount[3:]
            adr = m.jnt_qposadr[m.body_jntadr[self._base_body]]
            d.qpos[adr : adr + 7] = self._mount
        mujoco.mj_forward(m, d)
        return self.state()

    def _columns(self, names: tuple[str, ...]) -> np.ndarray:
        cols = self._cmd_cache.get(names)
        if cols is None:
            lookup = {n: i for i, n in enumerate(self.joint_names)}
            unknown = [n for n in names if n not in lookup]
            if unknown:
                raise SimulationError(
                    f"command names joints the {self.robot.name} robot does not have: "
                    f"{choices(unknown)}; valid: {', '.join(self.joint_names)}"
                )
            if len(set(names)) != len(names):
                raise SimulationError(f"command names a joint twice: {names}")
            cols = np.array([lookup[n] for n in names], dtype=int)
            self._cmd_cache[names] = cols
        return cols

    def _accepts(self, name: str) -> bool:
        """Whether a command naming robot ``name`` is meant for this robot.

        Accepted: the robot's own name, the ``robot_name`` given at construction, and the
        name of a shipped retarget config (``allegro_right``) that loads this Menagerie
        model on this side (what `RobotCommand.robot` carries).
        """
        known = self._names.get(name)
        if known is None:
            known = False
            try:
                from handbridge.retarget.config import load_config
                from handbridge.retarget.registry import shipped_configs

                path = shipped_configs().get(name)
                if path is not None:
                    cfg = load_config(path)
                    known = (cfg.robot.menagerie, cfg.robot.side) == (
                        self.robot.name,
                        getattr(self.robot, "side", cfg.robot.side),
                    )
            except HandbridgeError:
                known = False
            self._names[name] = known
        return known

    def set_targets(self, targets: Mapping[str, float] | _Command) -> None:
        """Set joint targets [rad] by name without stepping (joints not named keep theirs).

        Raises:
            SimulationError: a command for another robot, unknown or repeated joint
                names, a length mismatch, or non-finite targets.
        """
        if isinstance(targets, Mapping):
            names = tuple(str(k) for k in targets)
            q = np.array([float(v) for v in targets.values()], dtype=float)
        else:
            if not self._accepts(str(targets.robot)):
                raise SimulationError(
                    f"command is for robot {targets.robot!r}, this simulation runs "
                    f"{self.robot.name!r} ({self.robot.side}); accepted names: "
                    f"{choices(n for n, ok in self._names.items() if ok)}"
                )
            names = tuple(targets.joint_names)
            q = np.asarray(targets.q, dtype=float).reshape(-1)
            if len(q) != len(names):
                raise SimulationError(f"command has {len(q)} targets for {len(names)} joint names")
        cols = self._columns(names)
        if not np.all(np.isfinite(q)):
            bad = [n for n, v in zip(names, q, strict=True) if not np.isfinite(v)]
            raise SimulationError(f"non-finite joint targets for {choices(bad)}")
        self._targets[cols] = q
        full = np.where(np.isnan(self._targets), self.data.qpos[self._qadr], self._targets)
        self.data.ctrl[self._act_ids] = np.clip(self._act_map @ full, self._ctrl_lo, self._ctrl_hi)

    def step(self, command: Mapping[str, float] | _Command | None = None) -> SimState:
        """Apply a command (None keeps the current targets) and simulate one frame.

        Args:
            command: a `RobotCommand` for this robot, or a {joint name: target [rad]} map.

        Returns:
            The state at the end of the frame.
        """
        if command is not None:
            self.set_targets(command)
            base = getattr(command, "base_pose", None)
            if base is not None and np.size(base) and self.floating:
                self.set_base_target(matrix_from_pose7(base))
        cfg = self.config
        impact = self._impact.factor(self.data, cfg.timestep, cfg.frame_time)
        split = max(self._refiner.factor(self.data), impact)
        self.model.opt.timestep = cfg.timestep / split
        if impact > 1:
            self._impact.stiffen(self.model, self.model.opt.timestep)
        try:
            self._run(cfg.substeps * split, split)
        finally:
            if impact > 1:
                self._impact.restore(self.model)
        if not np.all(np.isfinite(self.data.qpos)):
            raise SimulationError(
                f"simulation diverged at t = {self.data.time:.3f} s (NaN in qpos); "
                "try a smaller timestep"
            )
        index = getattr(command, "index", None)
        self._index = int(index) if index is not None else self._index + 1
        return self.state()

    def _run(self, n: int, split: int) -> None:
        """``n`` physics steps, a floating base's target moved along the way, the
        fingers' force ranges set for their contacts (`ContactForceLimit`) and their fast
        touches arrested (`TouchSpeedLimit`)."""
        path = None
        if self.floating:
            pos, quat = self.data.mocap_pos[self._mocap], self.data.mocap_quat[self._mocap]
            goal = self._base_goal
            if not ((goal[:3] == pos).all() and (goal[3:] == quat).all()):
                path = PosePath(np.concatenate((pos, quat)), goal)
        limit, touch = self._force_limit, self._touch_speed
        if path is None and limit is None and touch is None:
            mujoco.mj_step(self.model, self.data, nstep=n)
            return
        # In steps of BASE_SUBSTEPS physics steps (8 ms): the weld never sees a frame's
        # jump, and the loop stays a few calls per frame. The target's poses at the ends
        # of the chunks are made in one go (`PosePath.waypoints`).
        size = BASE_SUBSTEPS * split
        if path is not None:
            ends = [*range(size, n, size), n]
            positions, quats = path.waypoints(np.array(ends) / n)
        done = 0
        while done < n:
            if path is not None:
                k = done // size
                pos[:] = positions[k]
                quat[:] = quats[k]
            chunk = min(size, n - done)
            done += chunk
            if limit is not None:
                limit.update(self.data)
            if touch is not None:
                touch.step(self.data, chunk)
            else:
                mujoco.mj_step(self.model, self.data, nstep=chunk)

    # ----------------------------------------------------------------- state
    def contacts(self) -> dict[str, Any]:
        """The robot-object contacts now: positions, inward normals, forces on the object
        [N], distances [m], robot geom ids, friction, torsional friction [m] (0 where the
        contact's condim < 4: no torsion simulated), all in the world frame."""
        m, d = self.model, self.data
        n = d.ncon
        empty = {
            "positions": np.zeros((0, 3)),
            "normals": np.zeros((0, 3)),
            "forces": np.zeros((0, 3)),
            "distances": np.zeros(0),
            "robot_geoms": np.zeros(0, dtype=int),
            "friction": np.zeros(0),
            "torsion": np.zeros(0),
        }
        if n == 0 or self._object_body < 0:
            return empty
        geom = d.contact.geom[:n]
        g1, g2 = geom[:, 0], geom[:, 1]
        obj2 = self._robot_geom[g1] & self._object_geom[g2]
        obj1 = self._object_geom[g1] & self._robot_geom[g2]
        sel = np.flatnonzero(obj1 | obj2)
        if len(sel) == 0:
            return empty
        frames = d.contact.frame[sel].reshape(-1, 3, 3)  # rows: normal (geom1 -> geom2), t1, t2
        local = np.zeros((len(sel), 6))
        for row, c in enumerate(sel):
            mujoco.mj_contactForce(m, d, int(c), local[row])
        # The force in the contact frame acts on geom2; flip where the object is geom1.
        sign = np.where(obj2[sel], 1.0, -1.0)[:, None]
        forces = sign * np.einsum("ki,kij->kj", local[:, :3], frames)
        return {
            "positions": d.contact.pos[sel].copy(),
            "normals": sign * frames[:, 0, :],
            "forces": forces,
            "distances": d.contact.dist[sel].copy(),
            "robot_geoms": np.where(obj2[sel], g1[sel], g2[sel]),
            "friction": d.contact.friction[sel, 0].copy(),
            "torsion": np.where(d.contact.dim[sel] >= 4, d.contact.friction[sel, 2], 0.0),
        }

    def penetrations(self) -> dict[str, float]:
        """The deepest penetration now [m] (0 when none) between the robot and the object,
        the robot and the rest of the scene (table, floor), and the object and the rest;
        ``robot_touching`` is 1.0 when any robot geom touches anything (contact distance
        <= 0), else 0.0."""
        d = self.data
        out = {"robot_object": 0.0, "robot_scene": 0.0, "object_scene": 0.0, "robot_touching": 0.0}
        n = d.ncon
        if n == 0:
            return out
        geom = d.contact.geom[:n]
        depth = -d.contact.dist[:n]
        robot = self._robot_geom[geom]  # (n, 2)
        obj = self._object_geom[geom]
        kinds = {
            "robot_object": (robot[:, 0] & obj[:, 1]) | (obj[:, 0] & robot[:, 1]),
            "robot_scene": robot.any(axis=1) & ~obj.any(axis=1) & ~robot.all(axis=1),
            "object_scene": obj.any(axis=1) & ~robot.any(axis=1) & ~obj.all(axis=1),
        }
        for key, sel in kinds.items():
            if np.any(sel):
                out[key] = float(max(0.0, np.max(depth[sel])))
        touching = robot.any(axis=1) & ~robot.all(axis=1) & (depth >= 0)
        out["robot_touching"] = float(np.any(touching))
        return out

    def _quality(self, c: Mapping[str, np.ndarray], volume: bool) -> GraspQuality:
        cfg = self.config
        keep = c["distances"] <= cfg.contact_margin
        if not np.any(keep):
            return NO_CLOSURE
        pos, nrm = c["positions"][keep], c["normals"][keep]
        mu = np.full(len(pos), cfg.mu) if cfg.mu is not None else c["friction"][keep]
        bodies = self.model.geom_bodyid[c["robot_geoms"][keep]]
        spin = cfg.torsion if cfg.torsion is not None else c["torsion"][keep]
        merged = merge_contacts(pos, nrm, mu, bodies, cfg.merge_distance, spin)
        center = self.data.xipos[self._object_body]
        return grasp_quality(
            merged.points,
            merged.normals,
            merged.mu,
            center,
            self.object_radius,
            torsion=merged.torsion,
            volume=volume,
        )

    def grasp_quality(self, volume: bool = True) -> GraspQuality:
        """The grasp quality of the current contacts, the volume included by default (the
        full hull: tens to hundreds of ms; `state` reports epsilon alone unless
        `SimConfig.volume`)."""
        return self._quality(self.contacts(), volume)

    def state(self) -> SimState:
        """The current `SimState` (contacts and grasp quality included)."""
        d = self.data
        c = self.contacts()
        if self.config.quality:
            q = self._quality(c, self.config.volume)
            eps, vol, closure = q.epsilon, q.volume, q.force_closure
        else:
            eps, vol, closure = math.nan, math.nan, False
        pose = (
            d.qpos[self._object_qadr : self._object_qadr + 7].copy()
            if self._object_qadr >= 0
            else np.zeros(0)
        )
        names = [self.model.body(int(b)).name for b in self.model.geom_bodyid[c["robot_geoms"]]]
        return SimState(
            time=float(d.time),
            index=self._index,
            robot=self.robot.name,
            joint_names=self.joint_names,
            qpos=d.qpos[self._qadr],
            qvel=d.qvel[self._vadr],
            targets=self._targets,
            object_pose=pose,
            contact_positions=c["positions"],
            contact_normals=c["normals"],
            contact_forces=c["forces"],
            contact_distances=c["distances"],
            contact_bodies=tuple(n.removeprefix(ROBOT_PREFIX) for n in names),
            grasp_epsilon=eps,
            grasp_volume=vol,
            force_closure=closure,
            base_pose=self.base_pose() if self.floating else np.zeros(0),
            base_target=self.base_target() if self.floating else np.zeros(0),
        )

    @property
    def robot_geoms(self) -> np.ndarray:
        """(ngeom,) bool: the robot's geoms."""
        return self._robot_geom

    @property
    def object_geoms(self) -> np.ndarray:
        """(ngeom,) bool: the object's geoms."""
        return self._object_geom

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The scene's (and robot's) named cameras."""
        return tuple(self.model.camera(i).name for i in range(self.model.ncam))

    # ----------------------------------------------------------------- rendering
    def render(self, width: int = 640, height: int = 480, camera: str | None = None) -> np.ndarray:
        """An RGB image of the current state, (height, width, 3) uint8.

        Offscreen with `mujoco.Renderer` (shadows and reflections off, no multisampling:
        fast in software GL). The GL backend must be chosen before ``mujoco`` is imported
        (`handbridge.glbackend.select_gl_backend`).

        Args:
            width, height: image size [px].
            camera: a named scene camera (see `camera_names`); None: a free camera looking
                at the hand.

        Raises:
            SimulationError: unknown camera (the valid ones are listed), a bad size.
        """
        if int(width) != width or int(height) != height or width < 1 or height < 1:
            raise SimulationError(f"image size must be positive integers; got {width}x{height}")
        width, height = int(width), int(height)
        m = self.model
        if camera is not None and camera not in self.camera_names:
            raise SimulationError(
                f"unknown camera {camera!r}; valid: {choices(self.camera_names) or 'none'} "
                "(or None for a free camera)"
            )
        renderer = cached_renderer(m, self._renderers, width, height)
        if camera is None:
            cam = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(m, cam)
            cam.lookat[:], cam.distance = self._framing()
            cam.azimuth, cam.elevation = 150.0, -25.0
            renderer.update_scene(self.data, camera=cam)
        else:
            renderer.update_scene(self.data, camera=camera)
        return renderer.render().copy()

    def _framing(self) -> tuple[np.ndarray, float]:
        """Where the free camera looks and from how far [m]: at the fingers (the geoms
        that the hand's joints move; not a forearm) and the object, all in view."""
        m, d = self.model, self.data
        if not hasattr(self, "_finger_geoms"):
            moved = np.zeros(m.nbody, dtype=bool)
            moved[m.jnt_bodyid[self._jnt_ids]] = True
            for b in range(1, m.nbody):  # parents come first
                moved[b] |= moved[m.body_parentid[b]]
            fingers = np.flatnonzero(self._robot_geom & moved[m.geom_bodyid])
            self._finger_geoms = fingers if fingers.size else np.flatnonzero(self._robot_geom)
        points = d.geom_xpos[self._finger_geoms]
        if self._object_body >= 0:
            points = np.vstack([points, d.xipos[self._object_body][None]])
        if not len(points):
            return np.zeros(3), 0.5
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = 0.5 * float(np.linalg.norm(hi - lo)) + 0.04
        fovy = math.radians(float(m.vis.global_.fovy))
        return centre, max(0.25, radius / math.sin(0.5 * fovy))

    def close(self) -> None:
        """Release the renderers (safe to call twice)."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


__all__ = ["ROBOT_PREFIX", "HandSimulation"]
