"""A robot hand model: MuJoCo Menagerie entry or any MJCF / URDF file, ready to retarget.

`RobotHand` wraps one compiled `mujoco.MjModel` plus the `mujoco.MjSpec` it came from, and
exposes what retargeting and simulation need by name: the actuated joints and their limits
[rad or m], the actuators and what they drive, the coupled joints (fixed tendons and joint
equalities), and sites. Fingertip sites that the model lacks are added from a config with
`RobotHand.with_sites` (the Allegro tip bodies, for one, sit at the last joint, not at the
tip). Joints are always addressed by name: qpos and actuator orders differ between models
(the Menagerie left Allegro hand, for one).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RobotModelError, choices
from handbridge.hand.joints import Side

logger = logging.getLogger(__name__)

MENAGERIE_HANDS: dict[str, tuple[str, ...]] = {
    "wonik_allegro": ("right", "left"),
    "shadow_hand": ("right", "left"),
    "leap_hand": ("right", "left"),
    "robotiq_2f85": ("right",),
    "shadow_dexee": ("right",),
    "tetheria_aero_hand_open": ("right", "left"),
}
"""Menagerie robots this module knows how to load, with the sides they come in."""

_GRIPPER_ENTRIES: dict[str, str] = {"robotiq_2f85": "2f85", "shadow_dexee": "shadow_dexee"}
"""Single-sided models whose Menagerie entry is not ``<side>_hand``."""

_MISSING_FILE = re.compile(r"[Ee]rror opening file '([^']+)'|resource not found[^']*'([^']+)'")


@dataclass(frozen=True)
class SiteSpec:
    """A site to add to a body of the model (a fingertip, most often).

    Attributes:
        name: Name of the new site; must not exist in the model yet.
        body: Name of the body the site is rigidly attached to.
        pos: (3,) [m] position of the site in that body's frame.
    """

    name: str
    body: str
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        pos = tuple(float(v) for v in self.pos)
        if len(pos) != 3 or not all(np.isfinite(pos)):
            raise RobotModelError(f"site {self.name!r}: pos must be 3 finite numbers, got {pos}")
        object.__setattr__(self, "pos", pos)


@dataclass(frozen=True)
class Coupling:
    """Joints the model couples: a fixed tendon or a joint equality.

    Attributes:
        kind: ``"tendon"``: a fixed tendon, length = sum(coefs * q[joints]) [rad];
            ``"equality"``: a joint equality, q[joints[0]] = polynomial(coefs)(q[joints[1]]).
        name: Name of the tendon or equality in the model ('' if unnamed).
        joints: Names of the coupled joints.
        coefs: Tendon coefficients, or the equality's polynomial coefficients (c0..c4).
    """

    kind: Literal["tendon", "equality"]
    name: str
    joints: tuple[str, ...]
    coefs: tuple[float, ...]


@dataclass(frozen=True)
class ActuatorInfo:
    """One actuator and what it drives.

    Attributes:
        name: Actuator name.
        kind: ``"joint"`` (drives one joint) or ``"tendon"`` (drives a fixed tendon).
        target: Name of the joint or tendon.
        ctrlrange: (lo, hi) control range, or None when unlimited.
    """

    name: str
    kind: Literal["joint", "tendon"]
    target: str
    ctrlrange: tuple[float, float] | None


def _compile(spec: mujoco.MjSpec, source: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        raise RobotModelError(_explain_compile_error(source, exc)) from None


def _explain_compile_error(source: str, exc: Exception) -> str:
    msg = str(exc).strip().replace("\n", " ")
    match = _MISSING_FILE.search(msg)
    if match:
        missing = match.group(1) or match.group(2)
        return (
            f"robot model {source} does not compile: a file it references is missing: "
            f"{missing!r} (MuJoCo: {msg})"
        )
    return f"robot model {source} does not compile: {msg}"


def menagerie_hands() -> dict[str, tuple[str, ...]]:
    """Menagerie hands and grippers with their sides: every ``end_effector`` of the
    installed `mujoco_menagerie` registry (no download), else `MENAGERIE_HANDS`."""
    try:
        import mujoco_menagerie as mm

        robots = mm.robots("end_effector")
    except Exception:  # an older registry without categories
        return dict(MENAGERIE_HANDS)
    out: dict[str, tuple[str, ...]] = {}
    for r in robots:
        entries = set(r.entry_names)
        sides = tuple(s for s in ("right", "left") if f"{s}_hand" in entries)
        out[r.name] = sides or ("right",)
    return out


def _menagerie_entry(name: str, side: str) -> str:
    if name in _GRIPPER_ENTRIES:
        return _GRIPPER_ENTRIES[name]
    try:
        import mujoco_menagerie as mm

        robot = mm.get(name)
        if f"{side}_hand" not in set(robot.entry_names):
            return str(robot.default_model)
    except Exception:  # the registry says nothing better
        pass
    return f"{side}_hand"


def _quat_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=float), float(angle))
    return quat


class RobotHand:
    """A compiled robot hand model with its joints, limits, actuators, couplings and sites.

    Build one with `RobotHand.load` (MuJoCo Menagerie) or `RobotHand.from_file` (MJCF or
    URDF); add sites with `with_sites`; weld joints with `frozen`. Instances are not
    mutated after construction; every modifier returns a new `RobotHand`.

    Attributes:
        name: Robot name (Menagerie name or file stem).
        side: ``"right"`` or ``"left"``.
        source: Where the model came from, for messages.
        spec: The `mujoco.MjSpec` the model was compiled from (do not mutate it).
        model: The compiled `mujoco.MjModel`.
    """

    def __init__(self, spec: mujoco.MjSpec, *, name: str, side: Side, source: str) -> None:
        self.spec = spec
        self.name = name
        self.side: Side = side
        self.source = source
        self.model = _compile(spec, source)
        m = self.model
        jtypes = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        self._joint_ids = np.array([j for j in range(m.njnt) if int(m.jnt_type[j]) in jtypes], int)
        if m.njnt != len(self._joint_ids):
            kinds = {
                int(mujoco.mjtJoint.mjJNT_FREE): "free",
                int(mujoco.mjtJoint.mjJNT_BALL): "ball",
            }
            bad = [
                f"{m.joint(j).name or f'#{j}'} ({kinds[int(m.jnt_type[j])]})"
                for j in range(m.njnt)
                if int(m.jnt_type[j]) in kinds
            ]
            raise RobotModelError(
                f"robot model {source} has free or ball joints: {', '.join(bad)}; a robot "
                "hand needs a fixed base with hinge and slide joints only (weld a floating "
                "base, split a ball joint into hinges)"
            )
        self.joint_names: tuple[str, ...] = tuple(m.joint(j).name for j in self._joint_ids)
        self.qpos_adr = m.jnt_qposadr[self._joint_ids].copy()
        limited = m.jnt_limited[self._joint_ids].astype(bool)
        rng = m.jnt_range[self._joint_ids].copy()
        rng[~limited] = (-np.inf, np.inf)
        self.limits: np.ndarray = rng
        self.limits.setflags(write=False)
        self.actuators: tuple[ActuatorInfo, ...] = self._read_actuators()
        self.couplings: tuple[Coupling, ...] = self._read_couplings()
        self.notes: tuple[str, ...] = ()
        """How the model was obtained where it differs from its file (a substituted mesh)."""

    # ----------------------------------------------------------------- construction
    @classmethod
    def load(cls, name: str, side: Side = "right", sites: Iterable[SiteSpec] = ()) -> RobotHand:
        """Load a hand from MuJoCo Menagerie through `mujoco_menagerie`.

        Args:
            name: Menagerie robot name, one of `MENAGERIE_HANDS` (e.g. ``"wonik_allegro"``).
            side: ``"right"`` or ``"left"``; single-sided grippers accept ``"right"`` only.
            sites: Extra sites to add (fingertips).

        Raises:
            RobotModelError: Unknown name (the message lists the known hands), a side the
                model does not come in, or a model that does not compile (missing mesh...).
        """
        import mujoco_menagerie as mm

        hands = menagerie_hands()
        if name not in hands:
            raise RobotModelError(
                f"unknown robot hand {name!r}; known Menagerie hands: {choices(hands)}"
            )
        if side not in hands[name]:
            raise RobotModelError(
                f"robot {name!r} has no side {side!r}; it comes in {choices(hands[name])}"
            )
        entry = _menagerie_entry(name, side)
        source = f"{name}/{entry} (Menagerie)"
        try:
            robot = mm.get(name)
            xml = robot.xml(entry)
        except mm.MenagerieError as exc:
            hint = "" if os.environ.get("MENAGERIE_ROOT") else " (MENAGERIE_ROOT is not set)"
            raise RobotModelError(f"cannot fetch {source}: {exc}{hint}") from None
        try:
            spec = mujoco.MjSpec.from_file(str(xml))
        except ValueError as exc:
            raise RobotModelError(_explain_compile_error(source, exc)) from None
        notes: tuple[str, ...] = ()
        try:
            spec.copy().compile()
        except ValueError as exc:
            spec, notes = _mirror_missing_meshes(spec, Path(xml).parent, source, exc)
        hand = cls(spec, name=name, side=side, source=source)
        hand.notes = notes
        return hand.with_sites(sites) if sites else hand

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike[str],
        side: Side = "right",
        sites: Iterable[SiteSpec] = (),
        name: str | None = None,
    ) -> RobotHand:
        """Load a hand from an MJCF (``.xml``) or URDF (``.urdf``) file.

        URDF files are checked with yourdfpy first (clear errors for malformed files and
        missing meshes) and compiled by MuJoCo's own URDF import, which keeps collision
        geometry. Links attached by fixed joints are merged into their parent body by
        MuJoCo, so fingertip links of a URDF become `SiteSpec`s (see `urdf_fixed_links`).

        Raises:
            RobotModelError: Missing file, unknown extension, malformed file, missing mesh.
        """
        p = Path(path)
        source = str(p)
        if not p.is_file():
            raise RobotModelError(f"robot model file not found: {source}")
        suffix = p.suffix.lower()
        if suffix not in (".xml", ".mjcf", ".urdf"):
            raise RobotModelError(
                f"robot model {source}: unknown file type {suffix!r}; valid: "
                f"{choices(['.xml', '.mjcf', '.urdf'])}"
            )
        if suffix == ".urdf":
            _check_urdf(p)
        try:
            spec = mujoco.MjSpec.from_file(str(p))
        except ValueError as exc:
            raise RobotModelError(_explain_compile_error(source, exc)) from None
        if suffix == ".urdf":
            # URDF inertias are often slightly non-physical; MuJoCo refuses them unless asked
            # to balance them (kinematics and collisions are unaffected).
            spec.compiler.balanceinertia = True
        hand = cls(spec, name=name or p.stem, side=side, source=source)
        return hand.with_sites(sites) if sites else hand

    def with_sites(self, sites: Iterable[SiteSpec]) -> RobotHand:
        """A copy of this hand with extra sites (fingertips) added through `mujoco.MjSpec`.

        Raises:
            RobotModelError: A body that does not exist (lists the bodies), or a site name
                that is already taken.
        """
        spec = self.spec.copy()
        bodies = {b.name for b in spec.bodies}
        existing = {s.name for s in spec.sites}
        for site in sites:
            if site.body not in bodies:
                raise RobotModelError(
                    f"site {site.name!r}: no body {site.body!r} in {self.source}; "
                    f"bodies: {choices(bodies - {'world', ''})}"
                )
            if site.name in existing:
                raise RobotModelError(f"site {site.name!r} already exists in {self.source}")
            spec.body(site.body).add_site(name=site.name, pos=list(site.pos), size=[0.004, 0, 0])
            existing.add(site.name)
        hand = RobotHand(spec, name=self.name, side=self.side, source=self.source)
        hand.notes = self.notes
        return hand

    def frozen(self, values: Mapping[str, float]) -> RobotHand:
        """A kinematic copy with the named joints welded at the given values [rad or m].

        The retargeter uses it for joints it must not move (the Shadow wrist): the joint
        disappears from the model and its child body keeps the pose it had at that value.
        Actuators on a frozen joint are dropped; a frozen joint in a tendon is an error.
        """
        if not values:
            return self
        self.check_joint_names(values, what="frozen joint")
        spec = self.spec.copy()
        for tendon in spec.tendons:
            for jname in values:
                if jname in _tendon_joint_names(self.model, tendon.name):
                    raise RobotModelError(
                        f"cannot freeze joint {jname!r}: tendon {tendon.name!r} uses it"
                    )
        for act in list(spec.actuators):
            if act.trntype == mujoco.mjtTrn.mjTRN_JOINT and act.target in values:
                spec.delete(act)
        for jname, value in values.items():
            joint = spec.joint(jname)
            body = joint.parent
            jid = self.model.joint(jname).id
            axis = self.model.jnt_axis[jid].copy()
            anchor = self.model.jnt_pos[jid].copy()
            v = float(value) - float(self.model.qpos0[self.model.jnt_qposadr[jid]])
            if v != 0.0:
                # The body's pose is read from the compiled model (orientation already
                # resolved from euler/axisangle), so the spec gets an explicit quat.
                bid = self.model.jnt_bodyid[jid]
                bquat = self.model.body_quat[bid].copy()
                bmat = np.empty(9)
                mujoco.mju_quat2Mat(bmat, bquat)
                brot = bmat.reshape(3, 3)
                if int(self.model.jnt_type[jid]) == int(mujoco.mjtJoint.mjJNT_HINGE):
                    jq = _quat_axis_angle(axis, v)
                    jmat = np.empty(9)
                    mujoco.mju_quat2Mat(jmat, jq)
                    shift = anchor - jmat.reshape(3, 3) @ anchor
                    newq = np.empty(4)
                    mujoco.mju_mulQuat(newq, bquat, jq)
                    body.pos = self.model.body_pos[bid] + brot @ shift
                    body.alt.type = mujoco.mjtOrientation.mjORIENTATION_QUAT
                    body.quat = newq
                else:
                    body.pos = self.model.body_pos[bid] + brot @ (axis * v)
            spec.delete(joint)
        # A welded body must stay a body (its name is looked up); MuJoCo would merge it
        # into its parent when static bodies are fused (the default for URDF).
        spec.compiler.fusestatic = False
        return RobotHand(spec, name=self.name, side=self.side, source=f"{self.source} (frozen)")

    def finger_bodies(self, sites: Sequence[str]) -> list[tuple[str, ...]]:
        """For each site (a fingertip), the bodies of its finger: its body and the
        ancestors not shared with any other site's chain (the palm and above are shared)."""
        m = self.model
        chains = []
        for s in sites:
            b = int(m.site_bodyid[self.site_id(s)])
            chain = []
            while b > 0:
                chain.append(b)
                b = int(m.body_parentid[b])
            chains.append(chain)
        out = []
        for i, chain in enumerate(chains):
            others = {b for j, c in enumerate(chains) if j != i for b in c}
            out.append(tuple(m.body(b).name for b in chain if b not in others))
        return out

    def exclude_resting_contacts(self, q: ArrayLike | None = None) -> tuple[RobotHand, int]:
        """A copy that excludes from collision every body pair already in contact at pose
        ``q`` (n,) [rad] (default: neutral), and how many pairs it excluded.

        URDF collision meshes of neighbouring links often overlap at rest (MuJoCo only
        filters parent and child); like an SRDF's disabled collisions, this keeps such
        model artefacts out of the penetration checks.
        """
        data = mujoco.MjData(self.model)
        self.qpos_from_q(self.neutral() if q is None else q, data.qpos)
        mujoco.mj_forward(self.model, data)
        m = self.model
        pairs = {
            tuple(sorted((int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2]))))
            for c in (data.contact[i] for i in range(data.ncon))
        }
        if not pairs:
            return self, 0
        spec = self.spec.copy()
        for b1, b2 in sorted(pairs):
            spec.add_exclude(bodyname1=m.body(b1).name, bodyname2=m.body(b2).name)
        hand = RobotHand(spec, name=self.name, side=self.side, source=self.source)
        return hand, len(pairs)

    # ----------------------------------------------------------------- reading the model
    def _read_actuators(self) -> tuple[ActuatorInfo, ...]:
        m = self.model
        out = []
        for a in range(m.nu):
            trn = int(m.actuator_trntype[a])
            tid = int(m.actuator_trnid[a, 0])
            if trn == int(mujoco.mjtTrn.mjTRN_JOINT):
                kind: Literal["joint", "tendon"] = "joint"
                target = m.joint(tid).name
            elif trn == int(mujoco.mjtTrn.mjTRN_TENDON):
                kind = "tendon"
                target = m.tendon(tid).name
            else:
                logger.warning("actuator %s: transmission %s not handled", m.actuator(a).name, trn)
                continue
            lim = bool(m.actuator_ctrllimited[a])
            cr = (float(m.actuator_ctrlrange[a, 0]), float(m.actuator_ctrlrange[a, 1]))
            out.append(ActuatorInfo(m.actuator(a).name, kind, target, cr if lim else None))
        return tuple(out)

    def _read_couplings(self) -> tuple[Coupling, ...]:
        m = self.model
        out = []
        for t in range(m.ntendon):
            names = _tendon_joint_names(m, m.tendon(t).name)
            if not names:
                continue
            adr, num = m.tendon_adr[t], m.tendon_num[t]
            coefs = tuple(float(c) for c in m.wrap_prm[adr : adr + num])
            out.append(Coupling("tendon", m.tendon(t).name, names, coefs))
        for e in range(m.neq):
            if int(m.eq_type[e]) == int(mujoco.mjtEq.mjEQ_JOINT):
                j1, j2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
                joints = (m.joint(j1).name,) + ((m.joint(j2).name,) if j2 >= 0 else ())
                coefs = tuple(float(c) for c in m.eq_data[e, :5])
                out.append(Coupling("equality", m.equality(e).name, joints, coefs))
        return tuple(out)

    @property
    def site_names(self) -> tuple[str, ...]:
        """Every site of the model."""
        return tuple(self.model.site(i).name for i in range(self.model.nsite))

    @property
    def body_names(self) -> tuple[str, ...]:
        """Every body of the model except the world."""
        return tuple(self.model.body(i).name for i in range(1, self.model.nbody))

    @property
    def geom_names(self) -> tuple[str, ...]:
        """Every named geom of the model."""
        return tuple(n for n in (self.model.geom(i).name for i in range(self.model.ngeom)) if n)

    @property
    def actuator_names(self) -> tuple[str, ...]:
        """Actuators in model (ctrl) order."""
        return tuple(a.name for a in self.actuators)

    @property
    def n_joints(self) -> int:
        """Number of hinge/slide joints."""
        return len(self.joint_names)

    def neutral(self) -> np.ndarray:
        """(n,) [rad] the neutral pose: qpos0 clipped into the limits (mid-range if unset)."""
        q = self.model.qpos0[self.qpos_adr].copy()
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        return np.clip(q, lo, hi)

    def random_q(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        """(n,) [rad] a uniform random pose inside the limits shrunk by ``margin`` each side."""
        lo = np.where(np.isfinite(self.limits[:, 0]), self.limits[:, 0], -np.pi) + margin
        hi = np.where(np.isfinite(self.limits[:, 1]), self.limits[:, 1], np.pi) - margin
        return rng.uniform(lo, np.maximum(lo, hi))

    def joint_indices(self, names: Sequence[str]) -> np.ndarray:
        """Indices into `joint_names` of the given joints (raises listing valid names)."""
        self.check_joint_names(names)
        lookup = {n: i for i, n in enumerate(self.joint_names)}
        return np.array([lookup[n] for n in names], dtype=int)

    def check_joint_names(self, names: Iterable[str], what: str = "joint") -> None:
        """Raise `RobotModelError` naming the first unknown joint and listing the valid ones."""
        known = set(self.joint_names)
        for n in names:
            if n not in known:
                raise RobotModelError(
                    f"{what} {n!r} does not exist in {self.source}; joints: {choices(known)}"
                )

    def site_id(self, name: str) -> int:
        """Id of a site (raises listing the sites that exist)."""
        return self._object_id(mujoco.mjtObj.mjOBJ_SITE, name, "site", "sites", self.site_names)

    def body_id(self, name: str) -> int:
        """Id of a body (raises listing the bodies that exist)."""
        return self._object_id(mujoco.mjtObj.mjOBJ_BODY, name, "body", "bodies", self.body_names)

    def _object_id(
        self, kind: mujoco.mjtObj, name: str, what: str, listing: str, known: Sequence[str]
    ) -> int:
        """Id of the model object ``name`` of type ``kind`` (raises listing ``known``)."""
        oid = mujoco.mj_name2id(self.model, kind, name)
        if oid < 0:
            raise RobotModelError(
                f"{what} {name!r} does not exist in {self.source}; {listing}: {choices(known)}"
            )
        return int(oid)

    # ----------------------------------------------------------------- kinematics
    def qpos_from_q(self, q: ArrayLike, qpos: np.ndarray | None = None) -> np.ndarray:
        """(nq,) full qpos with the joints of ``q`` (n,) [rad] in `joint_names` order."""
        out = self.model.qpos0.copy() if qpos is None else qpos
        out[self.qpos_adr] = np.asarray(q, dtype=float)
        return out

    def site_positions(
        self, q: ArrayLike, sites: Sequence[str], frame_body: str | None = None
    ) -> np.ndarray:
        """(k, 3) [m] positions of ``sites`` at pose ``q`` (n,), in the world frame or in the
        frame of body ``frame_body``."""
        data = mujoco.MjData(self.model)
        self.qpos_from_q(q, data.qpos)
        mujoco.mj_kinematics(self.model, data)
        ids = [self.site_id(s) for s in sites]
        pos = data.site_xpos[ids].copy()
        if frame_body is None:
            return pos
        b = self.body_id(frame_body)
        rot = data.xmat[b].reshape(3, 3)
        return (pos - data.xpos[b]) @ rot

    def ctrl_from_q(self, q: ArrayLike) -> np.ndarray:
        """(nu,) actuator controls that hold the joints at ``q`` (n,) [rad] in `joint_names`
        order: the joint value for joint actuators, the tendon length for tendon
        actuators, converted through affine gain/bias (the Robotiq 0..255 range), clipped
        to each actuator's control range."""
        q = np.asarray(q, dtype=float)
        m = self.model
        qpos = self.qpos_from_q(q)
        ctrl = np.zeros(m.nu)
        for a, info in enumerate(self.actuators):
            if info.kind == "joint":
                length = qpos[m.jnt_qposadr[m.joint(info.target).id]]
            else:
                tid = m.tendon(info.target).id
                adr, num = m.tendon_adr[tid], m.tendon_num[tid]
                jids = m.wrap_objid[adr : adr + num]
                length = float(m.wrap_prm[adr : adr + num] @ qpos[m.jnt_qposadr[jids]])
            gain = m.actuator_gainprm[a, 0]
            b0, b1 = m.actuator_biasprm[a, 0], m.actuator_biasprm[a, 1]
            affine = int(m.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
            c = -(b0 + b1 * length) / gain if affine and gain != 0 and b1 != 0 else length
            if info.ctrlrange is not None:
                c = float(np.clip(c, *info.ctrlrange))
            ctrl[a] = c
        return ctrl

    def collision_pairs(self) -> np.ndarray:
        """(P, 2) geom id pairs that may collide by MuJoCo's own rules: contype/conaffinity,
        not welded together, not parent and child (unless the model disables that filter,
        or one of them is welded to the world), not excluded."""
        m = self.model
        geoms = np.flatnonzero((m.geom_contype != 0) | (m.geom_conaffinity != 0))
        excluded = {int(s) for s in m.exclude_signature[: m.nexclude]}
        filter_parent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
        pairs = []
        for i, g1 in enumerate(geoms):
            for g2 in geoms[i + 1 :]:
                b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
                w1, w2 = int(m.body_weldid[b1]), int(m.body_weldid[b2])
                if w1 == w2:
                    continue
                if not (
                    m.geom_contype[g1] & m.geom_conaffinity[g2]
                    or m.geom_contype[g2] & m.geom_conaffinity[g1]
                ):
                    continue
                # MuJoCo's parent filter spares the world: a body welded to it (a fixed
                # palm) still collides with its children.
                if (
                    filter_parent
                    and w1 != 0
                    and w2 != 0
                    and (
                        w1 == int(m.body_weldid[m.body_parentid[w2]])
                        or w2 == int(m.body_weldid[m.body_parentid[w1]])
                    )
                ):
                    continue
                lo, hi = min(b1, b2), max(b1, b2)
                if (lo << 16) + hi in excluded:
                    continue
                pairs.append((int(g1), int(g2)))
        return np.array(pairs, dtype=int).reshape(-1, 2)

    def __repr__(self) -> str:
        return (
            f"RobotHand({self.name!r}, side={self.side!r}, joints={self.n_joints}, "
            f"actuators={len(self.actuators)}, sites={self.model.nsite})"
        )


def _mirror_missing_meshes(
    spec: mujoco.MjSpec, folder: Path, source: str, exc: Exception
) -> tuple[mujoco.MjSpec, tuple[str, ...]]:
    """A left model whose visual-only mesh ``*left*`` is missing (the Menagerie LEAP left
    palm) gets the right model's mesh, mirrored: the mirror axis is the one whose mesh
    box overlaps the body's collision geometry most. Anything else missing is an error
    naming the file (the original compile error)."""
    meshdir = folder / (spec.meshdir or "")
    missing = [m for m in spec.meshes if m.file and not (meshdir / m.file).is_file()]
    swaps = [(m, m.file.replace("left", "right")) for m in missing if "left" in m.file]
    if (
        not missing
        or len(swaps) != len(missing)
        or not all((meshdir / r).is_file() for _, r in swaps)
    ):
        raise RobotModelError(_explain_compile_error(source, exc)) from None
    best: tuple[float, mujoco.MjSpec, list[float]] | None = None
    for axis in range(3):
        scale = [1.0, 1.0, 1.0]
        scale[axis] = -1.0
        trial = spec.copy()
        names = {m.name for m, _ in swaps}
        for mesh in trial.meshes:
            if mesh.name in names:
                mesh.scale = [a * b for a, b in zip(mesh.scale, scale, strict=True)]
                mesh.file = mesh.file.replace("left", "right")
        try:
            model = trial.copy().compile()
        except ValueError:
            continue
        fit = _mesh_overlap(model, names)
        if best is None or fit > best[0]:
            best = (fit, trial, scale)
    if best is None:
        raise RobotModelError(_explain_compile_error(source, exc)) from None
    files = ", ".join(f"{m.file!r}" for m, _ in swaps)
    note = (
        f"{source}: mesh {files} is missing from the model folder; built with the right "
        f"model's mesh mirrored (scale {best[2]}, the axis that best fits the collision "
        f"geometry: box overlap {best[0]:.2f}); collision geometry and kinematics are the "
        "left model's own"
    )
    logger.info(note)
    return best[1], (note,)


def _mesh_overlap(model: mujoco.MjModel, meshes: set[str]) -> float:
    """Mean overlap (intersection over union of world boxes) of the geoms using
    ``meshes`` with their body's collision geoms, at qpos0."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    scores = []
    for g in range(model.ngeom):
        mid = int(model.geom_dataid[g])
        if int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_MESH) or mid < 0:
            continue
        if model.mesh(mid).name not in meshes:
            continue
        adr, num = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        pts = model.mesh_vert[adr : adr + num] @ data.geom_xmat[g].reshape(3, 3).T
        pts = pts + data.geom_xpos[g]
        body = int(model.geom_bodyid[g])
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for c in range(model.ngeom):
            if int(model.geom_bodyid[c]) != body or c == g or not model.geom_contype[c]:
                continue
            rot = data.geom_xmat[c].reshape(3, 3)
            centre = data.geom_xpos[c] + rot @ model.geom_aabb[c, :3]
            ext = np.abs(rot) @ model.geom_aabb[c, 3:]
            lo = np.minimum(lo, centre - ext)
            hi = np.maximum(hi, centre + ext)
        if not np.all(np.isfinite(lo)):
            continue
        ilo, ihi = np.maximum(lo, pts.min(0)), np.minimum(hi, pts.max(0))
        inter = float(np.prod(np.clip(ihi - ilo, 0, None)))
        union = float(np.prod(hi - lo) + np.prod(pts.max(0) - pts.min(0))) - inter
        scores.append(inter / union if union > 0 else 0.0)
    return float(np.mean(scores)) if scores else 0.0


def _tendon_joint_names(model: mujoco.MjModel, tendon: str) -> tuple[str, ...]:
    tid = model.tendon(tendon).id
    adr, num = model.tendon_adr[tid], model.tendon_num[tid]
    out = []
    for w in range(adr, adr + num):
        if int(model.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT):
            out.append(model.joint(int(model.wrap_objid[w])).name)
    return tuple(out)


def _check_urdf(path: Path) -> None:
    """Parse a URDF with yourdfpy and make sure every mesh it references exists."""
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(
            str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
        )
    except Exception as exc:  # yourdfpy raises assorted lxml / value errors
        raise RobotModelError(f"robot model {path}: malformed URDF: {exc}") from None
    missing = []
    for link in urdf.robot.links:
        for elem in list(link.visuals) + list(link.collisions):
            mesh = elem.geometry.mesh if elem.geometry is not None else None
            if mesh is None:
                continue
            fname = mesh.filename.removeprefix("package://").removeprefix("file://")
            if not (path.parent / fname).is_file() and not Path(fname).is_file():
                missing.append(mesh.filename)
    if missing:
        package = any(m.startswith("package://") for m in missing)
        hint = (
            " (package:// paths are looked up relative to the URDF's folder: copy the "
            "package's meshes there or rewrite the paths)"
            if package
            else ""
        )
        raise RobotModelError(
            f"robot model {path}: {len(missing)} mesh file(s) it references are missing, "
            f"looked for under {path.parent}: {choices(sorted(set(missing))[:8])}{hint}"
        )


@dataclass(frozen=True)
class FixedLink:
    """A URDF link attached to a movable link by fixed joints only.

    Attributes:
        name: The fixed link (e.g. a fingertip link ``thumb_tip``).
        parent: The nearest ancestor link that MuJoCo keeps as a body.
        pos: (3,) [m] origin of the fixed link in the parent's frame.
    """

    name: str
    parent: str
    pos: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))


def urdf_fixed_links(path: str | os.PathLike[str]) -> dict[str, FixedLink]:
    """Links of a URDF that hang on fixed joints, with their offset from the body MuJoCo
    merges them into; turn them into `SiteSpec`s to keep e.g. fingertip links as sites."""
    import yourdfpy

    urdf = yourdfpy.URDF.load(
        str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
    )
    by_child = {j.child: j for j in urdf.robot.joints}
    out: dict[str, FixedLink] = {}
    for link in urdf.robot.links:
        transform = np.eye(4)
        name = link.name
        joint = by_child.get(name)
        if joint is None or joint.type != "fixed":
            continue
        while joint is not None and joint.type == "fixed":
            origin = joint.origin if joint.origin is not None else np.eye(4)
            transform = origin @ transform
            name = joint.parent
            joint = by_child.get(name)
        pos = transform[:3, 3]
        out[link.name] = FixedLink(link.name, name, (float(pos[0]), float(pos[1]), float(pos[2])))
    return out


__all__ = [
    "MENAGERIE_HANDS",
    "ActuatorInfo",
    "Coupling",
    "FixedLink",
    "RobotHand",
    "SiteSpec",
    "menagerie_hands",
    "urdf_fixed_links",
]
