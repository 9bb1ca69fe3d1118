"""Stiff contacts of a simulated robot hand with itself.

With MuJoCo's default contact (``solref`` 20 ms) a robot's fingers pressed together by
their position actuators sink into each other: the Allegro thumb and index pinching on
the real keypoints went 17 mm deep although the commands kept them within 1 mm. Only
the contacts of the hand with itself are made stiffer here: its geom pairs that MuJoCo
would collide become explicit contact pairs (`handbridge.retarget.pair_guard.add_explicit_pairs`,
the builder of the pairs between two hands) with a short time constant, and the dynamic
contacts between their bodies are excluded. Contacts with the object stay MuJoCo's as
before; those with the table are made stiff the same way where they are soft
(`handbridge.sim.table_contact`).

The geom pairs MuJoCo collides within a hand follow its own filter: not within one weld
(bodies without joints move with their parent: one rigid body), not between a weld and
its parent's weld (unless the model disables ``filterparent``), not between bodies of an
``<exclude>``, and contype / conaffinity compatible.
"""

from __future__ import annotations

from typing import Final

import mujoco
import numpy as np

from handbridge.retarget.pair_guard import GeomOfBody, add_explicit_pairs, named_colliding_geoms

SELF_CONTACT_TIMECONST_STEPS: Final[float] = 2.0
"""``solref`` time constant of a hand's contacts with itself, in physics timesteps (2 is
MuJoCo's smallest stable one, as between two hands: 4 ms at the 2 ms default against
MuJoCo's 20 ms)."""


def _weld(body: mujoco.MjsBody, world: mujoco.MjsBody) -> str:
    """The name of the body that ``body`` moves with: itself when it has a joint, else
    its parent's weld (the world's for bodies fixed to it)."""
    while body.name != world.name and not body.joints:
        body = body.parent
    return str(body.name)


def _parent_weld(weld: str, spec: mujoco.MjSpec) -> str:
    body = spec.body(weld)
    if body.name == spec.worldbody.name:
        return weld
    return _weld(body.parent, spec.worldbody)


def within_hand_candidates(spec: mujoco.MjSpec, prefix: str) -> list[tuple[GeomOfBody, GeomOfBody]]:
    """The geom pairs of the robot whose bodies are prefixed ``prefix`` in ``spec`` that
    MuJoCo's dynamic collision would test against each other (the module's filter);
    unnamed geoms of the robot get names."""
    geoms = named_colliding_geoms(spec, prefix)
    world = spec.worldbody
    weld = {b.name: _weld(b, world) for b, _ in geoms}
    parent = {w: _parent_weld(w, spec) for w in set(weld.values())}
    filter_parent = not (spec.option.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    excluded = {frozenset((e.bodyname1, e.bodyname2)) for e in spec.excludes}
    out: list[tuple[GeomOfBody, GeomOfBody]] = []
    for i, (b1, g1) in enumerate(geoms):
        for b2, g2 in geoms[i + 1 :]:
            w1, w2 = weld[b1.name], weld[b2.name]
            if w1 == w2 or frozenset((b1.name, b2.name)) in excluded:
                continue
            if (
                filter_parent
                and world.name not in (w1, w2)
                and (w1 == parent[w2] or w2 == parent[w1])
            ):
                continue
            out.append(((b1, g1), (b2, g2)))
    return out


def as_stiff(g1: mujoco.MjsGeom, g2: mujoco.MjsGeom, timeconst: float, spec: mujoco.MjSpec) -> bool:
    """Whether MuJoCo's own contact of two geoms is already critically damped with a time
    constant of at most ``timeconst``: the ``solref`` of the geom of higher priority, or
    both geoms' averaged, raised to two timesteps unless the model disables ``refsafe``."""
    r1, r2 = np.asarray(g1.solref, dtype=float), np.asarray(g2.solref, dtype=float)
    if r1[0] <= 0 or r2[0] <= 0:  # direct stiffness / damping: not compared
        return False
    if g1.priority != g2.priority:
        mixed = r1 if g1.priority > g2.priority else r2
    else:
        mixed = 0.5 * (r1 + r2)
    tau = float(mixed[0])
    if not spec.option.disableflags & mujoco.mjtDisableBit.mjDSBL_REFSAFE:
        tau = max(tau, 2.0 * spec.option.timestep)
    return tau <= timeconst * (1 + 1e-9) and abs(float(mixed[1]) - 1.0) < 1e-9


def stiff_self_contacts(spec: mujoco.MjSpec, prefix: str, timeconst: float) -> int:
    """Make the contacts of the robot prefixed ``prefix`` in ``spec`` with itself explicit
    pairs with ``solref`` (``timeconst`` [s], critically damped), excluding the dynamic
    ones between their bodies; the pairs keep the geoms' own margins. Body pairs whose
    geom pairs all are as stiff already (`as_stiff`: LEAP's) stay MuJoCo's dynamic
    contacts, which cost less than explicit pairs. Returns the number of pairs added."""
    candidates = within_hand_candidates(spec, prefix)
    soft: set[tuple[str, str]] = set()
    for (b1, g1), (b2, g2) in candidates:
        if not as_stiff(g1, g2, timeconst, spec):
            soft.add((b1.name, b2.name))
    chosen = [c for c in candidates if (c[0][0].name, c[1][0].name) in soft]
    return add_explicit_pairs(spec, chosen, (timeconst, 1.0))


__all__ = [
    "SELF_CONTACT_TIMECONST_STEPS",
    "as_stiff",
    "stiff_self_contacts",
    "within_hand_candidates",
]
