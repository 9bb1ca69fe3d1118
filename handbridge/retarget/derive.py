"""A retargeting config derived from a robot hand's own kinematics and geometry.

For a hand that has no hand-written config (any Menagerie hand, an MJCF or URDF file),
`derive_config` reads, at the model's neutral pose:

- the fingers: every leaf body whose chain from the palm has a joint; a finger's bodies
  start at its first jointed body (the static bodies above belong to the palm);
- the palm: the deepest body every finger hangs from (joints above it, a wrist, are
  frozen at their neutral value: the targets are palm-relative);
- a fingertip site per finger: on the distal (leaf) body's geom that reaches furthest
  along the finger's last link, the centre of its rounded end (the far end moved back by
  the geom's half-width: the pad centre, where the shipped configs put their sites);
- the thumb: the finger whose direction (first joint to tip) makes the largest mean angle
  with the others' (the one that opposes them); the other fingers take index, middle,
  ring, little in their order across the palm, starting next to the thumb;
- the palm frame in the convention of the shipped configs (`HandScaling`): human +z
  (wrist to middle MCP) is the mean direction of the non-thumb fingers, made normal to
  human +y (toward the index and thumb): the line of their bases seen along the fingers,
  pointing to the thumb; x = y x z, for a right and a (mirrored) left hand alike;
- the scale: mean robot / human finger length (chain of joint anchors to the tip) over
  the non-thumb fingers, and the translation that puts the human MCP row on the robot's
  finger bases (the human model at rest, `HandModel.default`); per-finger length factors
  fitted to what each robot finger reaches (`_fit_reach`);
- the guarded collision pairs: each finger against the later fingers, non-adjacent links
  of one finger, the two distal links of every finger against the palm;
- couplings: joint equalities (``q1 = c0 + c1 q2``; URDF ``mimic`` joints become these in
  MuJoCo's import) and fixed tendons driven by one actuator over two joints of one finger
  with no actuator of their own (Shadow's J1 + J2);
- a parallel gripper (two fingers, at most two actuators): kind ``gripper`` with its two
  pad bodies.

`DerivedHand` keeps the findings (and notes on what was assumed) for `robots init`, which
writes them as a commented YAML (`handbridge.retarget.config_yaml`). Units: m, rad.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from handbridge.errors import RobotModelError, choices
from handbridge.hand.joints import BASE_INDICES, FINGERS, TIP_INDICES, Finger
from handbridge.retarget.robot import RobotHand, Side

SNAP_DEGREES = 30.0
"""[deg] derived palm axes this close to the palm body's own axes are snapped to them
(model authors align palm frames with the hand; fingers splayed at rest tilt the
estimate: the LEAP hand's by 7 deg)."""

REACH_SAMPLES = 1000
"""Random human and robot finger poses the per-finger length factor is fitted on."""

REACH_FACTORS = np.round(np.arange(0.5, 1.401, 0.025), 3)
"""Candidate per-finger length factors (`HandScaling.finger_scales`)."""

REACH_TOLERANCE = 0.002
"""[m] a per-finger factor whose median reach distance is this close to the best one's
counts as reaching as well (the one nearest the length ratio is taken)."""

HUMAN_ORDER: tuple[Finger, ...] = ("index", "middle", "ring", "little")
"""Human fingers the non-thumb robot fingers take, from the thumb side across the palm."""

_SUPPORT_DIRS = 64
"""Directions at which primitive geoms are sampled (their support points)."""


@dataclass(frozen=True)
class FingerChain:
    """One robot finger found in the model.

    Attributes:
        bodies: The finger's bodies, from its first jointed body to the leaf.
        joints: Its joints, base first.
        tip_body: The distal (leaf) body the fingertip site is added to.
        tip_pos: (3,) [m] the fingertip site in ``tip_body``'s frame.
        base: (3,) [m] the first joint's anchor, palm frame, at the neutral pose.
        tip: (3,) [m] the fingertip site, palm frame, at the neutral pose.
        length: [m] anchor-to-anchor chain length, first joint to the tip site.
        human: The human finger it takes ('' for a gripper finger).
    """

    bodies: tuple[str, ...]
    joints: tuple[str, ...]
    tip_body: str
    tip_pos: tuple[float, float, float]
    base: tuple[float, float, float]
    tip: tuple[float, float, float]
    length: float
    human: str = ""


@dataclass(frozen=True)
class DerivedHand:
    """What `derive_hand` found in a model (see the module docstring).

    Attributes:
        kind: ``hand`` or ``gripper``.
        palm: The palm body (``world`` when the fingers hang from the world).
        palm_bodies: Static bodies with geometry that make up the palm (guarded).
        fingers: The fingers, thumb first, then across the palm.
        rotation: (3, 3) columns = human hand axes in the palm frame.
        scale: Robot / human hand size.
        translation: (3,) [m] the human wrist in the palm frame.
        finger_scales: Per-finger length factors (see `HandScaling.finger_scales`).
        finger_offsets: Per-finger target shifts [m] (see `HandScaling.finger_offsets`).
        freeze: Joints above the palm with the value they are held at [rad].
        couplings: (joint, follows, ratio, offset) the IK keeps.
        pairs: Guarded body-group pairs.
        actuators: (name, what it drives) in model order.
        notes: What was assumed, for the YAML comments.
    """

    kind: str
    palm: str
    palm_bodies: tuple[str, ...]
    fingers: tuple[FingerChain, ...]
    rotation: np.ndarray
    scale: float
    translation: np.ndarray
    finger_scales: dict[str, float]
    finger_offsets: dict[str, np.ndarray]
    freeze: dict[str, float]
    couplings: tuple[tuple[str, str, float, float], ...]
    pairs: tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]
    actuators: tuple[tuple[str, str], ...]
    notes: tuple[str, ...] = field(default=())


# ---------------------------------------------------------------------------- geometry
def _fibonacci_dirs(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


def _geom_points(m: mujoco.MjModel, g: int, dirs: np.ndarray) -> np.ndarray:
    """(p, 3) [m] surface points of geom ``g`` in its body's frame: mesh vertices, or the
    support points of a primitive along ``dirs`` (its convex hull, sampled)."""
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[g])
    r = rot.reshape(3, 3)
    pos = m.geom_pos[g]
    t = int(m.geom_type[g])
    size = m.geom_size[g]
    gt = mujoco.mjtGeom
    if t == int(gt.mjGEOM_MESH):
        mid = int(m.geom_dataid[g])
        adr, num = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        local = m.mesh_vert[adr : adr + num].astype(float)
    else:
        u = dirs  # support points in the geom frame
        if t == int(gt.mjGEOM_SPHERE):
            local = size[0] * u
        elif t == int(gt.mjGEOM_CAPSULE):
            local = size[0] * u + np.outer(np.sign(u[:, 2]) * size[1], [0, 0, 1])
        elif t == int(gt.mjGEOM_CYLINDER):
            rad = np.linalg.norm(u[:, :2], axis=1, keepdims=True)
            xy = size[0] * u[:, :2] / np.maximum(rad, 1e-9)
            local = np.hstack([xy, np.sign(u[:, 2:3]) * size[1]])
        elif t == int(gt.mjGEOM_BOX):
            local = np.sign(u) * size[:3]
        elif t == int(gt.mjGEOM_ELLIPSOID):
            s2 = size[:3] ** 2
            local = u * s2 / np.linalg.norm(u * size[:3], axis=1, keepdims=True)
        else:  # planes, height fields: not part of a finger
            return np.zeros((0, 3))
    return np.asarray(local @ r.T + pos)


def _body_geom_points(m: mujoco.MjModel, b: int) -> list[np.ndarray]:
    """Surface points (p, 3) [m] of each of body ``b``'s collision geoms (every geom when
    it has none), in the body frame."""
    geoms = list(range(int(m.body_geomadr[b]), int(m.body_geomadr[b] + m.body_geomnum[b])))
    if int(m.body_geomadr[b]) < 0:
        geoms = []
    coll = [g for g in geoms if m.geom_contype[g] or m.geom_conaffinity[g]]
    dirs = _fibonacci_dirs(_SUPPORT_DIRS)
    return [p for p in (_geom_points(m, g, dirs) for g in (coll or geoms)) if len(p)]


def _tip_point(
    m: mujoco.MjModel, b: int, data: mujoco.MjData, anchors: list[np.ndarray], source: str
) -> np.ndarray:
    """(3,) [m] world fingertip of distal body ``b`` (see `tip_geometry`)."""
    return tip_geometry(m, b, data, anchors, source)[0]


def tip_geometry(
    m: mujoco.MjModel, b: int, data: mujoco.MjData, anchors: list[np.ndarray], source: str
) -> tuple[np.ndarray, float]:
    """The fingertip of distal body ``b`` at ``data``'s pose: along the finger's last link
    (the last two joint anchors ``anchors`` (world); the last anchor to the geometry for a
    one-joint finger), the geom that reaches furthest, and on it the centre of its rounded
    end: the far end moved back by the geom's half-width across the link, centred across
    it (the pad centre, as the shipped configs place their sites). Returns that point (3,)
    [m], world, and the half-width [m] (the pad radius)."""
    brot = data.xmat[b].reshape(3, 3)
    bpos = data.xpos[b]
    per_geom = [p @ brot.T + bpos for p in _body_geom_points(m, b)]
    if not per_geom:
        raise RobotModelError(
            f"robot model {source}: the distal body {m.body(b).name!r} of a finger has no "
            "geometry to place a fingertip on"
        )
    allpts = np.vstack(per_geom)
    d = _unit(anchors[-1] - anchors[-2]) if len(anchors) >= 2 else np.zeros(3)
    if float(np.linalg.norm(d)) < 0.5 or float((allpts.mean(axis=0) - anchors[-1]) @ d) < 0:
        d = _unit(allpts.mean(axis=0) - anchors[-1])
    reach = [float((p @ d).max()) for p in per_geom]
    pts = per_geom[int(np.argmax(reach))]
    far = max(reach)
    # two axes across the link
    e1 = _unit(np.cross(d, [1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0]))
    e2 = np.cross(d, e1)
    a1, a2 = pts @ e1, pts @ e2
    c1, c2 = 0.5 * (a1.max() + a1.min()), 0.5 * (a2.max() + a2.min())
    half = 0.5 * min(float(a1.max() - a1.min()), float(a2.max() - a2.min()))
    along = max(far - half, float((pts @ d).min()))
    return np.asarray(c1 * e1 + c2 * e2 + along * d), half


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else v


# ---------------------------------------------------------------------------- structure
def _leaf_chains(m: mujoco.MjModel) -> list[list[int]]:
    """Body ids from the world's child down to each leaf body, leaves whose chain has a
    joint only."""
    children: dict[int, list[int]] = {}
    for b in range(1, m.nbody):
        children.setdefault(int(m.body_parentid[b]), []).append(b)
    chains = []
    for b in range(1, m.nbody):
        if b in children:
            continue
        chain = []
        c = b
        while c > 0:
            chain.append(c)
            c = int(m.body_parentid[c])
        chain.reverse()
        if any(m.body_jntnum[x] > 0 for x in chain):
            chains.append(chain)
    return chains


def _merge_fixed_leaves(m: mujoco.MjModel, chains: list[list[int]]) -> list[list[int]]:
    """Drop the jointless leaves hanging off a jointed body that also carries a longer
    chain or another leaf (a pad, a sensor): one finger per branch of joints."""
    out: dict[tuple[int, ...], list[int]] = {}
    for chain in chains:
        last_joint = max(i for i, b in enumerate(chain) if m.body_jntnum[b] > 0)
        key = tuple(chain[: last_joint + 1])
        keep = out.get(key)
        if keep is None or len(chain) > len(keep):
            out[key] = chain
    # a chain whose jointed part is a prefix of another's jointed part is a side branch
    keys = sorted(out, key=len, reverse=True)
    final: list[list[int]] = []
    taken: list[tuple[int, ...]] = []
    for k in keys:
        if any(t[: len(k)] == k for t in taken):
            continue
        taken.append(k)
        final.append(out[k])
    return final


def _common_prefix(chains: Sequence[Sequence[int]]) -> list[int]:
    prefix: list[int] = []
    for items in zip(*chains, strict=False):
        if all(x == items[0] for x in items):
            prefix.append(items[0])
        else:
            break
    return prefix


def _mean_angles(dirs: np.ndarray) -> np.ndarray:
    cos = np.clip(dirs @ dirs.T, -1, 1)
    ang = np.arccos(cos)
    n = len(dirs)
    return np.asarray(ang.sum(axis=1) / max(n - 1, 1))


def derive_hand(robot: RobotHand) -> DerivedHand:
    """Read fingers, thumb, palm frame, scale, guards and couplings from ``robot``.

    Raises:
        RobotModelError: No finger is recognisable (no leaf body below a joint), or only
            one (a single chain): the message says what was looked for and found.
    """
    m = robot.model
    data = mujoco.MjData(m)
    robot.qpos_from_q(robot.neutral(), data.qpos)
    mujoco.mj_kinematics(m, data)
    chains = _merge_fixed_leaves(m, _leaf_chains(m))
    names = robot.body_names
    if not chains:
        raise RobotModelError(
            f"robot model {robot.source}: no fingers found: looked for leaf bodies below a "
            f"hinge or slide joint; the model has {m.njnt} joints and bodies "
            f"{choices(names)}"
        )
    if len(chains) < 2:
        leaf = m.body(chains[0][-1]).name
        raise RobotModelError(
            f"robot model {robot.source}: one finger chain found (ending at {leaf!r}); a "
            "hand or gripper needs at least two chains (leaf bodies below joints) that "
            "branch from a palm"
        )
    prefix = _common_prefix(chains)
    palm_id = prefix[-1] if prefix else 0
    notes: list[str] = []
    # Fingers: from the first jointed body below the palm.
    fingers_b: list[list[int]] = []
    for chain in chains:
        rest = chain[len(prefix) :]
        first = next(i for i, b in enumerate(rest) if m.body_jntnum[b] > 0)
        fingers_b.append(rest[first:])
    freeze = {}
    for b in prefix:
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b])):
            name = m.joint(j).name
            freeze[name] = float(robot.neutral()[robot.joint_names.index(name)])
    if freeze:
        notes.append(f"joints above the palm frozen (targets are palm-relative): {sorted(freeze)}")
    finger_ids = {b for f in fingers_b for b in f}
    palm_bodies = [
        b
        for b in range(m.nbody)
        if b not in finger_ids
        and int(m.body_weldid[b]) == int(m.body_weldid[palm_id])
        and m.body_geomnum[b] > 0
    ]
    palm_rot = data.xmat[palm_id].reshape(3, 3).copy()
    palm_pos = data.xpos[palm_id].copy()

    def to_palm(p: np.ndarray) -> np.ndarray:
        return np.asarray((p - palm_pos) @ palm_rot)

    raw = []
    for fb in fingers_b:
        jids = [
            j
            for b in fb
            for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b]))
        ]
        tip_b = fb[-1]
        anchors = [data.xanchor[j].copy() for j in jids]
        tip_w = _tip_point(m, tip_b, data, anchors, robot.source)
        brot = data.xmat[tip_b].reshape(3, 3)
        bpos = data.xpos[tip_b]
        tip_local = (tip_w - bpos) @ brot
        length = float(
            sum(np.linalg.norm(a - b) for a, b in zip(anchors[1:], anchors[:-1], strict=True))
            + np.linalg.norm(tip_w - anchors[-1])
        )
        raw.append(
            (
                fb,
                jids,
                tip_b,
                tuple(float(v) for v in tip_local),
                to_palm(anchors[0]),
                to_palm(tip_w),
                length,
            )
        )
    n_act = len(robot.actuators)  # a URDF has none: two chains make a gripper then
    kind = "gripper" if 1 <= n_act <= 2 or (n_act == 0 and len(raw) == 2) else "hand"
    if kind == "gripper":  # the two deepest chains are the jaws (linkages branch more)
        deepest = sorted(range(len(raw)), key=lambda i: -len(chains[i]))[:2]
        raw = [raw[i] for i in sorted(deepest)]
    bases = np.array([r[4] for r in raw])
    tips = np.array([r[5] for r in raw])
    dirs = np.array([_unit(t - b) for b, t in zip(bases, tips, strict=True)])
    if kind == "gripper":
        order = list(range(len(raw)))
        humans = ["thumb", "index"]
        rotation = np.eye(3)
        scale, translation = 1.0, np.zeros(3)
        finger_scales: dict[str, float] = {}
        finger_offsets: dict[str, np.ndarray] = {}
        notes.append(
            f"{len(robot.actuators)} actuator(s) for {len(chains)} chains: a parallel gripper "
            "(its two deepest chains are the jaws)"
        )
    else:
        thumb = int(np.argmax(_mean_angles(dirs)))
        others = [i for i in range(len(raw)) if i != thumb]
        z0 = _unit(dirs[others].mean(axis=0))
        ob = bases[others] - bases[others].mean(axis=0)
        thumb_mid = 0.5 * (bases[thumb] + tips[thumb]) - bases[others].mean(axis=0)
        # the line of the bases, seen along the fingers
        across = np.linalg.svd(ob - np.outer(ob @ z0, z0))[2][0] if len(others) >= 2 else thumb_mid
        y = _unit(across - (across @ z0) * z0)
        if thumb_mid @ y < 0:  # +y toward the thumb
            y = -y
        z = _unit(z0 - (z0 @ y) * y)
        x = np.cross(y, z)
        rotation = np.stack([x, y, z], axis=1)
        snapped = np.round(rotation)
        off = np.degrees(np.arccos(np.clip(np.sum(snapped * rotation, axis=0), -1, 1)))
        if np.all(np.abs(snapped).sum(axis=0) == 1) and float(off.max()) <= SNAP_DEGREES:
            if float(off.max()) > 0.05:
                notes.append(
                    f"palm axes snapped to the palm body's axes (they were {off.max():.1f} deg "
                    "off: fingers splayed or tilted at the neutral pose)"
                )
            rotation = snapped
        others.sort(key=lambda i: -float(bases[i] @ y))
        if len(others) > len(HUMAN_ORDER):
            notes.append(
                f"{len(others)} non-thumb fingers: the {len(others) - 4} furthest from the "
                "thumb are not driven"
            )
            others = others[: len(HUMAN_ORDER)]
        order = [thumb, *others]
        humans = ["thumb", *HUMAN_ORDER[: len(others)]]
        scale, translation, finger_scales = _scaling(raw, order, humans, rotation, robot.side)
        fitted = _fit_reach(
            robot, palm_id, raw, order, humans, rotation, scale, translation, finger_scales
        )
        changed = {
            h: (finger_scales[h], v) for h, (v, _) in fitted.items() if v != finger_scales[h]
        }
        if changed:
            notes.append(
                "finger_scales fitted to the robot's reach (length ratio -> fitted): "
                + ", ".join(f"{h} {a} -> {b}" for h, (a, b) in changed.items())
            )
        finger_scales = {h: v for h, (v, _) in fitted.items()}
        finger_offsets = {h: s for h, (_, s) in fitted.items() if np.any(s != 0)}
        if finger_offsets:
            notes.append(
                "thumb targets taken about the robot thumb's base (it reaches them better)"
            )
    fingers = []
    for i, human in zip(order, humans, strict=True):
        fb, jids, tip_b, tip_local, base, tip, length = raw[i]
        fingers.append(
            FingerChain(
                bodies=tuple(m.body(b).name for b in fb),
                joints=tuple(m.joint(j).name for j in jids),
                tip_body=m.body(tip_b).name,
                tip_pos=tip_local,  # type: ignore[arg-type]
                base=tuple(float(v) for v in base),  # type: ignore[arg-type]
                tip=tuple(float(v) for v in tip),  # type: ignore[arg-type]
                length=length,
                human=human,
            )
        )
    palm_names = tuple(m.body(b).name for b in palm_bodies)
    pairs = _guard_pairs(fingers, palm_names)
    return DerivedHand(
        kind=kind,
        palm=m.body(palm_id).name or "world",
        palm_bodies=palm_names,
        fingers=tuple(fingers),
        rotation=rotation,
        scale=scale,
        translation=translation,
        finger_scales=finger_scales,
        finger_offsets=finger_offsets,
        freeze=freeze,
        couplings=_couplings(robot, fingers),
        pairs=pairs,
        actuators=tuple((a.name, f"{a.kind} {a.target}") for a in robot.actuators),
        notes=tuple(notes),
    )


def _human_rest(side: Side) -> np.ndarray:
    """(21, 3) [m] the human model at rest, in the hand frame of ``side`` (a left hand is
    the right one mirrored, x -> -x: the keypoints a left robot is given)."""
    from handbridge.hand.model import HandModel

    return np.asarray(HandModel.default(side=side).forward_hand(np.zeros(20)))


def _scaling(
    raw: list[Any], order: list[int], humans: list[str], rotation: np.ndarray, side: Side
) -> tuple[float, np.ndarray, dict[str, float]]:
    kp = _human_rest(side)
    human_len = {}
    for f in humans:
        i = FINGERS.index(f)
        idx = [BASE_INDICES[i], *range(BASE_INDICES[i] + 1, TIP_INDICES[i] + 1)]
        human_len[f] = float(np.linalg.norm(np.diff(kp[idx], axis=0), axis=1).sum())
    robot_len = {h: float(raw[i][6]) for i, h in zip(order, humans, strict=True)}
    rest = [h for h in humans if h != "thumb"]
    scale = float(np.mean([robot_len[h] / human_len[h] for h in rest]))
    finger_scales = {h: round(robot_len[h] / (scale * human_len[h]), 3) for h in humans}
    robot_bases = np.array([raw[i][4] for i, h in zip(order, humans, strict=True) if h in rest])
    human_bases = np.array([kp[BASE_INDICES[FINGERS.index(h)]] for h in rest])
    translation = robot_bases.mean(axis=0) - rotation @ (scale * human_bases.mean(axis=0))
    return scale, translation, finger_scales


def _fit_reach(
    robot: RobotHand,
    palm_id: int,
    raw: list[Any],
    order: list[int],
    humans: list[str],
    rotation: np.ndarray,
    scale: float,
    translation: np.ndarray,
    length_ratios: dict[str, float],
) -> dict[str, tuple[float, np.ndarray]]:
    """Per finger, the length factor (`HandScaling.finger_scales`) whose targets the robot
    finger reaches best: over `REACH_SAMPLES` random human poses (the human model, within
    its limits) and as many random poses of the robot finger (within its limits, the
    model's joint equalities kept), the median distance from a target to the nearest
    robot tip sample is found for each factor of `REACH_FACTORS`; of those within
    `REACH_TOLERANCE` of the least, the one nearest the length ratio. The thumb also tries
    its targets shifted so that the human CMC maps on the robot thumb's base (kept when
    that reaches better by more than `REACH_TOLERANCE`: a thumb across the palm, the
    DEX-EE's). Returns finger -> (factor, (3,) [m] shift). A length ratio is right for
    a finger whose base sits where the human's maps to; a thumb mounted lower in the palm
    (the Allegro's) reaches a shorter one."""
    from scipy.spatial import cKDTree

    from handbridge.hand.model import HandModel

    rng = np.random.default_rng(0)
    # The human hand of the robot's side: a left robot is fitted on left-hand poses (the
    # right-hand ones curl its fingers toward the back of its palm).
    hand = HandModel.default(side=robot.side)
    kp = np.array([hand.forward_hand(a) for a in hand.random_angles(rng, REACH_SAMPLES)])
    m = robot.model
    data = mujoco.MjData(m)
    q0 = robot.neutral()
    lookup = {n: i for i, n in enumerate(robot.joint_names)}
    couplings = [c for c in robot.couplings if c.kind == "equality" and len(c.joints) == 2]
    out: dict[str, tuple[float, np.ndarray]] = {}
    for i, human in zip(order, humans, strict=True):
        _, jids, tip_b, tip_local, _, _, _ = raw[i]
        idx = [lookup[m.joint(j).name] for j in jids]
        lo = np.where(np.isfinite(robot.limits[idx, 0]), robot.limits[idx, 0], -np.pi)
        hi = np.where(np.isfinite(robot.limits[idx, 1]), robot.limits[idx, 1], np.pi)
        pts = np.empty((REACH_SAMPLES, 3))
        for s in range(REACH_SAMPLES):
            q = q0.copy()
            q[idx] = rng.uniform(lo, hi)
            for c in couplings:
                a, b = lookup.get(c.joints[0]), lookup.get(c.joints[1])
                if a is not None and b is not None and a in idx:
                    q[a] = np.clip(c.coefs[0] + c.coefs[1] * q[b], *robot.limits[a])
            robot.qpos_from_q(q, data.qpos)
            mujoco.mj_kinematics(m, data)
            w = data.xpos[tip_b] + data.xmat[tip_b].reshape(3, 3) @ np.asarray(tip_local)
            pts[s] = (w - data.xpos[palm_id]) @ data.xmat[palm_id].reshape(3, 3)
        tree = cKDTree(pts)
        f = FINGERS.index(human)
        tip_h, base_h = kp[:, TIP_INDICES[f]], kp[:, BASE_INDICES[f]]
        shifts = [np.zeros(3)]
        if human == "thumb":  # also try the thumb's targets about the robot thumb's base
            rest = _human_rest(robot.side)[BASE_INDICES[0]]
            shifts.append(np.asarray(raw[i][4]) - ((scale * rest) @ rotation.T + translation))
        best: tuple[float, float, np.ndarray] | None = None
        for shift in shifts:
            costs = []
            for factor in REACH_FACTORS:
                p = base_h + factor * (tip_h - base_h)
                targets = (scale * p) @ rotation.T + translation + shift
                costs.append(float(np.median(tree.query(targets)[0])))
            cost = np.array(costs)
            # the factor nearest the length ratio that reaches about as well as the best
            ok = np.flatnonzero(cost <= cost.min() + REACH_TOLERANCE)
            ratio = length_ratios[human]
            pick = ok[np.argmin(np.abs(REACH_FACTORS[ok] - ratio))]
            if best is None or float(cost[pick]) < best[1] - REACH_TOLERANCE:
                best = (float(REACH_FACTORS[pick]), float(cost[pick]), shift)
        assert best is not None
        out[human] = (best[0], best[2])
    return out


def _guard_pairs(
    fingers: Sequence[FingerChain], palm: tuple[str, ...]
) -> tuple[tuple[tuple[str, ...], tuple[str, ...]], ...]:
    out: list[tuple[tuple[str, ...], tuple[str, ...]]] = []
    for i, f in enumerate(fingers):
        later = tuple(b for g in fingers[i + 1 :] for b in g.bodies)
        if later:
            out.append((f.bodies, later))
    for f in fingers:
        for k in range(len(f.bodies) - 2):
            out.append(((f.bodies[k],), f.bodies[k + 2 :]))
    if palm:
        distal = tuple(b for f in fingers for b in f.bodies[-2:])
        out.append((distal, palm))
    return tuple(out)


def _couplings(
    robot: RobotHand, fingers: Sequence[FingerChain]
) -> tuple[tuple[str, str, float, float], ...]:
    finger_of = {j: i for i, f in enumerate(fingers) for j in f.joints}
    actuated = {a.target for a in robot.actuators if a.kind == "joint"}
    tendon_act = {a.target for a in robot.actuators if a.kind == "tendon"}
    out: list[tuple[str, str, float, float]] = []
    coupled: set[str] = set()
    for c in robot.couplings:
        if c.kind == "equality" and len(c.joints) == 2:
            a, b = c.joints
            if any(abs(v) > 1e-12 for v in c.coefs[2:]):
                continue  # a polynomial coupling: not expressible as ratio + offset
            if finger_of.get(a) is None or finger_of.get(a) != finger_of.get(b):
                continue
            if a in coupled or b in coupled:
                continue
            out.append((a, b, float(c.coefs[1]), float(c.coefs[0])))
            coupled.add(a)
        elif c.kind == "tendon" and c.name in tendon_act and len(c.joints) == 2:
            a, b = c.joints
            if a in actuated or b in actuated or a in coupled or b in coupled:
                continue
            if finger_of.get(a) is None or finger_of.get(a) != finger_of.get(b):
                continue
            out.append((a, b, 1.0, 0.0))  # the tendon drives the sum: split it evenly
            coupled.add(a)
    followed = {b for _, b, _, _ in out}
    return tuple(c for c in out if c[0] not in followed)


__all__ = [
    "SNAP_DEGREES",
    "DerivedHand",
    "FingerChain",
    "derive_hand",
    "tip_geometry",
]
