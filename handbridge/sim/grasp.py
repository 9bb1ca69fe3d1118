"""The grasp controller: the robot closes on, and squeezes, what the human grasps.

A robot hand's fingers are not the human's: mapped onto the robot, the human's fingertips
(which press a few mm into the object they hold) become targets that can lie outside the
object (the robot's palm and link lengths differ) or that the position servos cannot
reach against the object. Commanded as they are, the fingers touch the object lightly or
not at all, and it slips. `GraspController` sits between the safety filter and the
simulation and changes the finger targets while the human grasps, per finger:

- **intent** comes from the human hand only: a finger *engages* when its human flexion
  (the sum of its three flexion angles) has risen by `GraspConfig.engage` above its
  smallest value of the last `GraspConfig.window` seconds (the human is closing it) and
  *releases* when it falls `GraspConfig.release` below its largest value since (the human
  opens);
- **sensing** is what a robot hand with fingertip and phalanx tactile sensors and joint
  encoders has: which of the finger's links touch the object, where, along which normal,
  and the finger's joint positions (read from the simulation; nothing of the object's
  pose or shape is used);
- an engaged finger **without contact** keeps closing the way the human closed it (the
  direction its target moved over the window) at `GraspConfig.close_rate`, a guarded move
  that stops at contact, once `GraspConfig.grasp_fingers` fingers are engaged (one or
  two fingers flexing alone are no grasp);
- an engaged finger **in contact** squeezes: its targets become its measured joint
  positions plus the offset at which its position servos push `GraspConfig.force` into
  the object along the sensed contact normals (``dq = K^-1 J^T f``, K the servos'
  stiffness);
- a released finger's offset returns to zero at the same rate;
- the **thumb first**: while the engaged thumb is *blocked* (its target out of its reach:
  the tip `GraspConfig.blocked` short of it with a joint at a limit, or `GraspConfig.far`
  short of it) and no finger touches the object yet (`GraspConfig.palm_waits`), the
  other engaged fingers hold their last command (at most
  `GraspConfig.wait_max`), so that they do not push the object out of a hand whose
  thumb does not yet oppose them;
- the **palm reaches** for what the thumb cannot: while the fingers wait for it (a thumb
  at a joint limit), the
  floating base's target moves (`GraspController.reach_shift`, up to
  `GraspConfig.reach_max`) toward where the thumb's target lies, and the retargeter
  takes its fingertip targets relative to the moved palm (`Retargeter.palm_shift`), so
  they stay where the human's are; it holds while a grasp that has touched the object
  lasts (contacts flicker while it is held) and returns to zero once released, or once
  the wait is over with nothing touched (only the wait moves it: in the closed loop the
  tracked targets jitter out of reach all through the approach, and a shift that
  integrated them drifted the palm 1.5-3 cm off the wrist);
- the **wrist presses no harder** than `GraspConfig.press_force` on the table: once the
  hand (or the object it touches) presses harder, the floating base's target is held at
  the root's height until the human lifts the hand above it (`GraspController.base_target`,
  as a wrist force/torque sensor would stop an arm).

The result stays in charge of the retargeter's guard: clipped into the joint limits and
backed off from self-collision (`handbridge.retarget.safety.SafetyGuard.enforce`) toward
the last command sent for a finger that touches the object and toward the frame's safe
command for the others, so it never penetrates itself deeper than the guard's tolerance
and a free finger never lags behind the human's command. Units: m, rad, s, N.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from handbridge.errors import SimulationError
from handbridge.hand.joints import FINGERS, finger_joint_indices
from handbridge.sim.simulation import ROBOT_PREFIX


@dataclass(frozen=True)
class GraspConfig:
    """Settings of the `GraspController`."""

    engage: float = 0.25
    """[rad] rise of a finger's human flexion (sum of its 3 flexion angles) over its
    smallest value in `window` that engages it (well above the tracker's noise)."""
    release: float = 0.2
    """[rad] fall of the human flexion below its largest value since engaging that
    releases the finger."""
    window: float = 1.5
    """[s] how far back the smallest flexion (and the closing direction) is taken."""
    force: float = 5.0
    """[N] the squeeze of a finger in contact, split over its contacts (a 250 g object
    held by two opposed fingers at friction 1 needs 1.2 N each; at 8 N the fingers sank
    up to 1.9 mm into it, past the 1 mm contact margin, in truth runs)."""
    grasp_fingers: int = 3
    """How many fingers must be engaged before an engaged finger without contact keeps
    closing (closed loop, the tracker's noise on the reach engaged the ring, or ring and
    little finger, which closed on and knocked over the cylinder)."""
    close_rate: float = 1.5
    """[rad/s] how fast an engaged finger without contact keeps closing, and how fast a
    released finger's offset returns to zero."""
    max_offset: float = 0.8
    """[rad] the largest change of any one joint target."""
    margin: float = 1e-3
    """[m] contacts up to this distance apart count as touching."""
    palm_reach: float = 0.015
    """[m] how far the palm may move toward the object, along its volar normal, while two
    or more engaged fingers touch the object and the palm does not (a robot palm is not
    where the scaled human one is: without the palm opposing the fingers, a wrap grasp
    holds only by the thumb); 0 turns it off."""
    palm_rate: float = 0.05
    """[m/s] how fast that palm offset grows, and returns to zero once no engaged finger
    touches the object."""
    press_force: float = 8.0
    """[N] how hard the hand may press itself, or the object it touches, onto the table
    (the normal force of their contacts with the scene, summed; a 250 g object weighs
    2.5 N): beyond it the floating base's target is held no lower than the root is then,
    until the human lifts the hand above that (a wrist force limit: the soft weld pressed
    an Allegro hand onto the table with 81 N for a target 10 cm below it)."""

    reach_gain: float = 8.0
    """[1/s] how fast the floating palm moves toward where the thumb's target lies out of
    its reach, while the fingers wait for the thumb (`thumb_wait`, at most `wait_max`):
    the thumb's reach error (`Retargeter.reach_errors`) integrates into
    `GraspController.reach_shift`, and the fingertip targets move back by as much
    (`Retargeter.palm_shift`), so they stay where the human's are (Shadow's thumb, at its
    limits, fell 1-2 cm short of the human's around a ball); 0 turns it off."""
    reach_max: float = 0.03
    """[m] the largest reach shift of the palm."""
    reach_rate: float = 0.05
    """[m/s] how fast the reach shift returns to zero once the grasp is released, or the
    wait for the thumb is over with nothing touched."""
    blocked: float = 0.005
    """[m] an engaged finger whose tip is farther than this from its target while one of
    its joints is at a limit (within 1 mrad) is *blocked*: the target is out of its reach,
    not just ahead of a closing finger."""
    thumb_wait: bool = True
    """While the engaged thumb is blocked and nothing touches the object yet, the other
    engaged fingers hold their last command (at most `wait_max`): the thumb, and the palm
    with the reach shift, get into place before the fingers push the object (Shadow's
    ring and little finger rolled the ball out of the palm before its thumb arrived)."""
    wait_max: float = 0.4
    """[s] the longest the fingers wait for the thumb in one grasp."""
    far: float = 0.04
    """[m] an engaged finger whose tip is farther than this from its target is blocked
    even with no joint at a limit (0 turns it off): the fingers wait for such a thumb,
    but the palm does not reach for it (only for a thumb at a limit). LEAP's thumb,
    stopped by the IK 45-50 mm short of its target round a cube in truth runs, never
    touched it, and the fingers did not wait for it; a palm reaching 3 cm for a tracked
    thumb as far off pushed a cube out of LEAP's hand (closed loop)."""
    palm_waits: bool = True
    """The palm touching the object does not end the wait for the thumb, only a finger's
    touch does: a palm that meets the object first (LEAP's wrap of the cube) ended the
    wait before the thumb and the reach shift could act."""

    def __post_init__(self) -> None:
        for name in (
            "engage", "release", "window", "force", "close_rate", "max_offset", "press_force"
        ):  # fmt: skip
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise SimulationError(f"grasp {name} must be a finite number > 0; got {value!r}")
        units = {"margin": "m", "palm_reach": "m", "reach_gain": "1/s", "reach_max": "m",
                 "blocked": "m", "wait_max": "s", "far": "m"}  # fmt: skip
        for name, unit in units.items():
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise SimulationError(f"grasp {name} must be >= 0 [{unit}]; got {value!r}")
        if not (isinstance(self.grasp_fingers, int) and self.grasp_fingers >= 1):
            raise SimulationError(
                f"grasp grasp_fingers must be an int >= 1; got {self.grasp_fingers!r}"
            )
        for name in ("palm_rate", "reach_rate"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise SimulationError(f"grasp {name} must be > 0 [m/s]; got {value!r}")


@dataclass
class _Finger:
    """One robot finger: its command columns, joints and links in the simulation."""

    name: str
    human: int  # index in FINGERS
    cols: np.ndarray  # (k,) columns of the command's q
    dofs: np.ndarray  # (k,) dof addresses in the simulation
    qadr: np.ndarray  # (k,) qpos addresses
    stiffness: np.ndarray  # (k,) [N m/rad] the servos' stiffness per joint
    bodies: frozenset[int]
    engaged: bool = False
    peak: float = -math.inf
    offset: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    direction: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))


def _with(base: np.ndarray, q: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``base`` with the columns ``cols`` taken from ``q``."""
    out = base.copy()
    out[cols] = q[cols]
    return out


def _ancestors(model: mujoco.MjModel, body: int) -> list[int]:
    out = []
    while body > 0:
        out.append(body)
        body = int(model.body_parentid[body])
    return out


class GraspController:
    """The grasp controller of one simulated robot hand (see the module docstring).

    Args:
        simulation: the `HandSimulation` (its model, data and contacts are the sensors).
        config: the robot's `RetargetConfig` (fingers and their tip sites).
        joint_names: the command's joint order.
        guard: the retargeter's `SafetyGuard` (``enforce(q, q_safe)``), or None to clip
            into the simulation's joint limits only.
        settings: a `GraspConfig`.
        retargeter: the `Retargeter` whose commands these are (its ``reach_errors`` and
            ``palm_shift``), or None: no reach shift, and the fingers never wait for the
            thumb.

    Raises:
        SimulationError: the simulation has no object, or a tip site is not in it.
    """

    def __init__(
        self,
        simulation: Any,
        config: Any,
        joint_names: tuple[str, ...],
        guard: Any = None,
        settings: GraspConfig | None = None,
        retargeter: Any = None,
    ) -> None:
        self.simulation = simulation
        self.retargeter = retargeter
        self.settings = settings or GraspConfig()
        self.guard = guard
        self.joint_names = tuple(joint_names)
        m = simulation.model
        if not np.any(simulation.object_geoms):
            raise SimulationError(
                f"the grasp controller needs an object; scene {simulation.scene!r} has none"
            )
        jid = {n: m.joint(ROBOT_PREFIX + n).id for n in self.joint_names}
        # Joint stiffness of the position servos: ctrl = A q, force = kp (ctrl - length).
        act_map = simulation._act_map  # (nact, njoints in simulation order)
        sim_col = {n: i for i, n in enumerate(simulation.joint_names)}
        kp = m.actuator_gainprm[simulation._act_ids, 0]
        stiff_all = (kp[:, None] * act_map**2).sum(axis=0)
        lim = np.array([simulation.limits[sim_col[n]] for n in self.joint_names])
        self._lo, self._hi = lim[:, 0], lim[:, 1]
        chains: list[tuple[str, list[int], set[int]]] = []
        for finger, site in zip(config.fingers, config.tip_sites, strict=True):
            try:
                sid = m.site(ROBOT_PREFIX + site).id
            except KeyError:
                raise SimulationError(f"tip site {site!r} is not in the simulation") from None
            chain = set(_ancestors(m, int(m.site_bodyid[sid])))
            cols = [i for i, n in enumerate(self.joint_names) if int(m.jnt_bodyid[jid[n]]) in chain]
            chains.append((finger, cols, chain))
        counts: dict[int, int] = {}
        for _, cols, _ in chains:
            for c in cols:
                counts[c] = counts.get(c, 0) + 1
        self.fingers: list[_Finger] = []
        for finger, cols, chain in chains:
            own = np.array([c for c in cols if counts[c] == 1], dtype=int)  # not the wrist
            if own.size == 0:
                continue
            first = min(int(m.jnt_bodyid[jid[self.joint_names[c]]]) for c in own)
            names = [self.joint_names[c] for c in own]
            stiff = np.array([stiff_all[sim_col[n]] for n in names])
            self.fingers.append(
                _Finger(
                    name=finger,
                    human=FINGERS.index(finger),
                    cols=own,
                    dofs=np.array([m.jnt_dofadr[jid[n]] for n in names], dtype=int),
                    qadr=np.array([m.jnt_qposadr[jid[n]] for n in names], dtype=int),
                    stiffness=np.maximum(stiff, 1e-3),
                    bodies=frozenset(b for b in chain if b >= first),
                    offset=np.zeros(own.size),
                    direction=np.zeros(own.size),
                )
            )
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._t: float | None = None
        self._jac = np.zeros((3, m.nv))
        self._force = np.zeros(6)
        palm = ROBOT_PREFIX + config.palm_body if config.palm_body else None
        robot_bodies = [b for b in range(m.nbody) if m.body(b).name.startswith(ROBOT_PREFIX)]
        self._palm = m.body(palm).id if palm else min(robot_bodies)
        # The human palm's volar normal (hand +x, right; -x, left) in the robot palm frame.
        sign = -1.0 if getattr(config.robot, "side", "right") == "left" else 1.0
        self._volar = np.asarray(config.scaling.matrix, dtype=float) @ np.array([sign, 0, 0])
        fingers = frozenset().union(*(f.bodies for f in self.fingers))
        self._palm_bodies = frozenset(robot_bodies) - fingers
        self.palm_offset = 0.0
        """[m] how far the palm is moved toward the object now (see `GraspConfig`)."""
        self.reach_shift = np.zeros(3)
        """(3,) [m] how far the palm is moved, in its own frame, toward the fingertip
        targets its fingers cannot reach (see `GraspConfig.reach_gain`)."""
        self._waited = 0.0  # [s] how long the fingers have waited for the thumb
        self._thumb_limit = False  # whether the thumb is blocked at a joint limit now
        self._touched = False  # whether this grasp has touched the object
        order = list(config.fingers)
        self._reach_rows = np.array([order.index(f.name) for f in self.fingers], dtype=int)
        self.press_floor: float | None = None
        """[m] the world height the base's target is held at or above: the root's height
        when the hand pressed on the table harder than `GraspConfig.press_force`, kept
        until the target rises above it; None: free."""
        self._sent: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the history; every finger released, no offsets."""
        self._history.clear()
        self._t = None
        for f in self.fingers:
            f.engaged, f.peak = False, -math.inf
            f.offset[:] = 0.0
        self.palm_offset = 0.0
        self.reach_shift = np.zeros(3)
        self._waited = 0.0
        self._thumb_limit = False
        self._touched = False
        if self.retargeter is not None:
            self.retargeter.palm_shift = np.zeros(3)
        self.press_floor = None
        self._sent = None

    @property
    def engaged(self) -> tuple[str, ...]:
        """The fingers engaged now."""
        return tuple(f.name for f in self.fingers if f.engaged)

    def _flexion(self, angles: np.ndarray) -> np.ndarray:
        return np.array([float(np.sum(angles[list(finger_joint_indices(FINGERS[f.human]))[1:]]))
                         for f in self.fingers])  # fmt: skip

    def _contacts(self) -> dict[int, list[tuple[np.ndarray, np.ndarray, int]]]:
        """Per finger (index in `fingers`; -1 for the palm and the other links of no
        finger): the (point, inward normal, robot body) of its contacts with the object."""
        sim = self.simulation
        c = sim.contacts()
        out: dict[int, list[tuple[np.ndarray, np.ndarray, int]]] = {}
        if len(c["distances"]) == 0:
            return out
        bodies = sim.model.geom_bodyid[c["robot_geoms"]]
        for k in np.flatnonzero(c["distances"] <= self.settings.margin):
            if int(bodies[k]) in self._palm_bodies:
                out.setdefault(-1, []).append((c["positions"][k], c["normals"][k], int(bodies[k])))
                continue
            for i, f in enumerate(self.fingers):
                if int(bodies[k]) in f.bodies:
                    out.setdefault(i, []).append(
                        (c["positions"][k], c["normals"][k], int(bodies[k]))
                    )
                    break
        return out

    def _grasping(self) -> bool:
        """Whether the engaged fingers make a grasp: at least `GraspConfig.grasp_fingers`
        of them (all, on a hand with fewer). A lone finger that flexes, or one or two that
        the tracker's noise engages during the reach, do not keep closing on their own."""
        engaged = sum(f.engaged for f in self.fingers)
        return engaged >= min(self.settings.grasp_fingers, len(self.fingers))

    def _squeeze(
        self, f: _Finger, contacts: list[tuple[np.ndarray, np.ndarray, int]]
    ) -> np.ndarray:
        """(k,) [rad] the target offset from the measured joints at which the finger's
        servos press `force` into the object along the contacts' inward normals."""
        sim = self.simulation
        m, d = sim.model, sim.data
        tau = np.zeros(f.dofs.size)
        share = self.settings.force / len(contacts)
        for point, normal, body in contacts:
            mujoco.mj_jac(m, d, self._jac, None, point, body)
            tau += self._jac[:, f.dofs].T @ (share * normal)
        return np.asarray(tau / f.stiffness)

    def adjust(self, command: Any, angles: np.ndarray | None, t: float) -> Any:
        """The command with the grasp's finger targets (``command`` itself while no finger
        is engaged or offset).

        Args:
            command: the safe `RobotCommand` of this frame (or None).
            angles: (20,) [rad] the human joint angles of this frame, or None (lost).
            t: [s] the frame's timestamp.
        """
        if command is None or tuple(command.joint_names) != self.joint_names:
            return command
        cfg = self.settings
        dt = 0.0 if self._t is None else max(0.0, t - self._t)
        self._t = t
        q_cmd = np.asarray(command.q, dtype=float)
        if angles is not None and not command.held:
            flex = self._flexion(np.asarray(angles, dtype=float))
            self._history.append((t, flex, q_cmd.copy()))
            while self._history and self._history[0][0] < t - cfg.window:
                self._history.popleft()
            flexes = np.array([h[1] for h in self._history])  # (n, fingers)
            low = np.argmin(flexes, axis=0)
            for i, f in enumerate(self.fingers):
                if not f.engaged and flex[i] - flexes[low[i], i] >= cfg.engage:
                    f.engaged, f.peak = True, flex[i]
                    step = q_cmd[f.cols] - self._history[low[i]][2][f.cols]
                    norm = float(np.linalg.norm(step))
                    f.direction = step / norm if norm > 1e-9 else np.zeros(f.cols.size)
                elif f.engaged:
                    f.peak = max(f.peak, flex[i])
                    if flex[i] < f.peak - cfg.release:
                        f.engaged = False
        touching = self._contacts()
        holding = sum(1 for i, f in enumerate(self.fingers) if f.engaged and i in touching)
        if holding >= 2 and -1 not in touching:
            self.palm_offset = min(cfg.palm_reach, self.palm_offset + cfg.palm_rate * dt)
        elif holding == 0:  # released, or nothing left to hold
            self.palm_offset = max(0.0, self.palm_offset - cfg.palm_rate * dt)
        grasping = self._grasping()
        blocked = self._blocked(q_cmd)
        wait = self._thumb_waits(grasping, touching, blocked, dt)
        self._touched = grasping and (self._touched or bool(touching))
        self._reach(grasping, wait, dt)
        q = q_cmd.copy()
        d = self.simulation.data
        sent = self._sent
        for i, f in enumerate(self.fingers):
            if wait and sent is not None and f.engaged and f.name != "thumb":
                f.offset = sent[f.cols] - q_cmd[f.cols]  # (nothing touches while waiting)
            elif f.engaged and i in touching:
                measured = d.qpos[f.qadr]
                f.offset = measured + self._squeeze(f, touching[i]) - q_cmd[f.cols]
            elif f.engaged and grasping:
                f.offset = f.offset + cfg.close_rate * dt * f.direction
            else:
                norm = float(np.linalg.norm(f.offset))
                if norm > 0:
                    f.offset = f.offset * max(0.0, norm - cfg.close_rate * dt) / norm
            f.offset = np.clip(f.offset, -cfg.max_offset, cfg.max_offset)
            q[f.cols] = q_cmd[f.cols] + f.offset
        if np.array_equal(q, q_cmd):
            self._sent = q_cmd
            return command
        q = np.clip(q, self._lo, self._hi)
        if self.guard is not None:
            # Back off (the guard's own back-off: the joints of the penetrating fingers
            # only; an unsafe anchor is made safe first) toward the last command sent
            # for the fingers that touch the object (a held grip does not loosen), and
            # toward this frame's command for the others: a free finger backed off once
            # would otherwise stay there while the human closes on (LEAP and Allegro
            # cube: the thumb froze short of the human's and never touched).
            last = self._sent if self._sent is not None and self._sent.shape == q.shape else q_cmd
            last = last.copy()
            for i, f in enumerate(self.fingers):
                if i not in touching:
                    last[f.cols] = q_cmd[f.cols]
            q = self.guard.enforce(q, last).q
        self._sent = q
        flags = tuple(dict.fromkeys((*command.flags, "grasp")))
        return dataclasses.replace(command, q=q, flags=flags)

    def _blocked(self, q_cmd: np.ndarray) -> list[bool]:
        """Per finger: whether it is `GraspConfig.blocked` at the command ``q_cmd``."""
        if self.retargeter is None:
            return [False] * len(self.fingers)
        errors = np.linalg.norm(np.asarray(self.retargeter.reach_errors), axis=1)
        out = []
        for row, f in zip(self._reach_rows, self.fingers, strict=True):
            q = q_cmd[f.cols]
            limit = np.any((q <= self._lo[f.cols] + 1e-3) | (q >= self._hi[f.cols] - 1e-3))
            far = self.settings.far > 0 and errors[row] > self.settings.far
            out.append(bool(f.engaged and (limit or far) and errors[row] > self.settings.blocked))
            if f.name == "thumb":
                self._thumb_limit = bool(
                    f.engaged and limit and errors[row] > self.settings.blocked
                )
        return out

    def _reach(self, grasping: bool, wait: bool, dt: float) -> None:
        """Update `reach_shift` (and the retargeter's ``palm_shift``) for this frame: it
        grows toward the thumb's target while the fingers ``wait`` for the thumb, holds
        while a grasp that has touched the object lasts (contacts flicker while it is
        held) and returns to zero at `GraspConfig.reach_rate` once released or once the
        wait is over with nothing touched (see `GraspConfig.reach_gain`)."""
        cfg, rt = self.settings, self.retargeter
        if rt is None or cfg.reach_gain <= 0:
            return
        shift = self.reach_shift
        if wait and self._thumb_limit:  # (a thumb only `far` from its target: no reach)
            thumb = [row for row, f in zip(self._reach_rows, self.fingers, strict=True)
                     if f.name == "thumb"]  # fmt: skip
            shift = shift + cfg.reach_gain * dt * np.asarray(rt.reach_errors)[thumb[0]]
        elif not self._touched:  # released, or the wait over with nothing touched
            norm = float(np.linalg.norm(shift))
            if norm > 0:
                shift = shift * max(0.0, norm - cfg.reach_rate * dt) / norm
        norm = float(np.linalg.norm(shift))
        if norm > cfg.reach_max:
            shift = shift * cfg.reach_max / norm
        self.reach_shift = shift
        rt.palm_shift = shift.copy()

    def _thumb_waits(self, grasping: bool, touching: dict, blocked: list[bool], dt: float) -> bool:
        """Whether the other fingers wait for the thumb this frame (see
        `GraspConfig.thumb_wait`); counts the time waited."""
        cfg = self.settings
        if cfg.palm_waits:
            touching = {k: v for k, v in touching.items() if k >= 0}
        wait = False
        if cfg.thumb_wait and self._sent is not None and grasping:
            thumb = [b for f, b in zip(self.fingers, blocked, strict=True) if f.name == "thumb"]
            wait = bool(thumb and thumb[0]) and not touching and self._waited < cfg.wait_max
        if touching and grasping:
            self._waited = cfg.wait_max  # touched: no more waiting in this grasp
        if wait:
            self._waited += dt
        elif not grasping:
            self._waited = 0.0
        return wait

    def base_target(self, root_to_world: np.ndarray) -> np.ndarray:
        """(4, 4) the floating base's target ``root_to_world`` (4, 4) moved by
        `palm_offset` [m] along the palm's volar normal (now, in the world): the palm
        closes on the object the fingers hold, as a hand pulls it into the palm; and held
        no lower than a floor while the hand presses on the table (see `press_floor`)."""
        out = np.array(root_to_world, dtype=float)
        if self.palm_offset > 0.0:
            rot = self.simulation.data.xmat[self._palm].reshape(3, 3)
            out[:3, 3] += self.palm_offset * (rot @ self._volar)
        if np.any(self.reach_shift):
            rot = self.simulation.data.xmat[self._palm].reshape(3, 3)
            out[:3, 3] += rot @ self.reach_shift
        if self.press_floor is not None and out[2, 3] >= self.press_floor:
            self.press_floor = None  # the human lifts the hand above it
        if self.scene_force() > self.settings.press_force:
            z = float(self.simulation.base_pose()[2])
            self.press_floor = z if self.press_floor is None else max(self.press_floor, z)
        if self.press_floor is not None:
            out[2, 3] = max(out[2, 3], self.press_floor)
        return out

    def scene_force(self) -> float:
        """[N] the normal force with which the robot, and the object it touches, press on
        the rest of the scene (table, floor) now, summed over their contacts (what a
        wrist force/torque sensor reads beyond the hand's weight, which gravity
        compensation holds, and the object's, once lifted)."""
        sim = self.simulation
        m, d = sim.model, sim.data
        n = d.ncon
        if n == 0:
            return 0.0
        geom = d.contact.geom[:n]
        robot, obj = sim.robot_geoms[geom], sim.object_geoms[geom]  # (n, 2)
        held = np.any((robot[:, 0] & obj[:, 1]) | (obj[:, 0] & robot[:, 1]))
        mine = robot | obj if held else robot
        total = 0.0
        for k in np.flatnonzero(mine.any(axis=1) & ~(robot | obj).all(axis=1)):
            mujoco.mj_contactForce(m, d, int(k), self._force)
            total += float(self._force[0])
        return total


__all__ = ["GraspConfig", "GraspController"]
