"""Stiff contacts of a simulated robot hand with the table (the scene's fixed bodies).

MuJoCo mixes a contact's ``solref`` from its two geoms (equal priority: the average).
Allegro's geoms carry MuJoCo's default 20 ms, the table top 4 ms: their contact got
12 ms, so a hand pressed onto the table by its weld sank 0.8-1.2 mm into it at 2-3 N
(tuning seeds 201-206), beyond the 1 mm contact margin; the object's own contacts (its
``priority`` makes its 4 ms govern) sank 0.1-0.3 mm. Giving the table priority instead
takes its friction and condim too (Allegro's friction against it 1.0 -> 0.8), and lost
held-out lifts (35 -> 32 of 48).

So, like the hand's contacts with itself (`handbridge.sim.self_contact`), the robot's
geom pairs with the scene's fixed bodies become explicit contact pairs with a time
constant of two physics steps, the friction, condim, solimp, margin and gap MuJoCo gives
them as before, and the dynamic contacts between those bodies are excluded. Pairs already
within `SOFT_FACTOR` of that time constant (LEAP's, Shadow's 4.5 ms) and geoms of unequal
priority stay MuJoCo's: an explicit pair changes the contacts' order, and with it, in these
chaotic grasps, which runs lift (Shadow's 4.5 -> 4 ms flipped 2 of 24 tuning lifts). Units:
s, m.
"""

from __future__ import annotations

from typing import Final

import mujoco

from handbridge.retarget.pair_guard import GeomOfBody, add_explicit_pairs, named_colliding_geoms
from handbridge.sim.self_contact import as_stiff

SOFT_FACTOR: Final[float] = 1.5
"""A robot-table contact whose time constant is within this factor of the stiff one stays
MuJoCo's (its depth at a given force is within the factor squared)."""


def fixed_scene_geoms(spec: mujoco.MjSpec, prefix: str) -> list[GeomOfBody]:
    """The colliding geoms (with their bodies) of the bodies of ``spec`` that do not move:
    neither the world's own (the floor), nor a robot's (names starting with ``prefix``),
    nor mocap bodies, nor bodies with a joint or below one (the object). Unnamed ones get
    names (``handbridge_scene_geom<k>``)."""
    world = spec.worldbody
    out: list[GeomOfBody] = []
    count = 0
    for body in spec.bodies:
        if body.name == world.name or body.name.startswith(prefix) or body.mocap:
            continue
        moves, b = False, body
        while b.name != world.name:
            moves = moves or bool(b.joints) or b.mocap
            b = b.parent
        if moves:
            continue
        for g in body.geoms:
            if not g.name:
                g.name = f"handbridge_scene_geom{count}"
                count += 1
            if g.contype or g.conaffinity:
                out.append((body, g))
    return out


def stiff_table_contacts(spec: mujoco.MjSpec, prefix: str, timeconst: float) -> int:
    """Make the contacts of the robot prefixed ``prefix`` in ``spec`` with the scene's fixed
    bodies (`fixed_scene_geoms`) explicit pairs with ``solref`` (``timeconst`` [s],
    critically damped), excluding the dynamic ones between their bodies. A body pair stays
    MuJoCo's when all its geom pairs are within `SOFT_FACTOR` of ``timeconst`` already
    (`handbridge.sim.self_contact.as_stiff`) or any has unequal priorities
    (MuJoCo then takes the higher one's parameters, which explicit pairs would not).
    Returns the number of pairs added."""
    robot = named_colliding_geoms(spec, prefix)
    scene = fixed_scene_geoms(spec, prefix)
    by_bodies: dict[tuple[str, str], list[tuple[GeomOfBody, GeomOfBody]]] = {}
    for r in robot:
        for s in scene:
            by_bodies.setdefault((r[0].name, s[0].name), []).append((r, s))
    chosen: list[tuple[GeomOfBody, GeomOfBody]] = []
    for pairs in by_bodies.values():
        equal = all(r[1].priority == s[1].priority for r, s in pairs)
        if equal and not all(as_stiff(r[1], s[1], SOFT_FACTOR * timeconst, spec) for r, s in pairs):
            chosen.extend(pairs)
    return add_explicit_pairs(spec, chosen, (timeconst, 1.0))


__all__ = ["SOFT_FACTOR", "fixed_scene_geoms", "stiff_table_contacts"]
