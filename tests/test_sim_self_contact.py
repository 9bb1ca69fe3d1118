"""A simulated robot hand's contacts with itself are stiff explicit pairs; the rest are not."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
from conftest import require_menagerie

import handbridge.sim.simulation as simulation
from handbridge.sim import HandSimulation
from handbridge.sim.self_contact import within_hand_candidates

Pair = frozenset[int]


def load(name: str):
    require_menagerie()
    from handbridge.retarget import RobotHand

    return RobotHand.load(name, "right")


def dynamic_pairs(model: mujoco.MjModel) -> set[Pair]:
    """The geom pairs (ids) MuJoCo's dynamic collision tests, by its own filter (welds,
    parents, excludes, contype / conaffinity): in a copy with every geom a small sphere
    and a 1 m margin, each pair it tests touches. Explicit pairs left out."""
    m = copy.deepcopy(model)
    m.geom_type[:] = mujoco.mjtGeom.mjGEOM_SPHERE
    m.geom_size[:, 0] = m.geom_rbound[:] = 0.01
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_OVERRIDE
    m.opt.o_margin = 1.0
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    explicit = {frozenset(p) for p in zip(m.pair_geom1, m.pair_geom2, strict=True)}
    found = {frozenset(int(g) for g in c) for c in d.contact.geom[: d.ncon]}
    return found - explicit


def robot_geoms(m: mujoco.MjModel) -> set[int]:
    return {g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith("robot/")}


@pytest.mark.parametrize("name", ["wonik_allegro", "leap_hand"])
def test_candidates_are_the_pairs_mujoco_collides_within_the_robot(name):
    spec = load(name).spec.copy()
    cand = within_hand_candidates(spec, "")
    m = spec.compile()  # after the candidates named every geom
    mine = {frozenset(m.geom(g.name).id for _, g in pair) for pair in cand}
    ref = dynamic_pairs(m)
    assert len(ref) > 100
    # same welds, parents and excludes left out; candidates MuJoCo does not test are
    # only those contype / conaffinity rule out (which add_explicit_pairs skips)
    assert ref <= mine
    for p in mine - ref:
        a, b = sorted(p)
        assert not (
            m.geom_contype[a] & m.geom_conaffinity[b] or m.geom_contype[b] & m.geom_conaffinity[a]
        )


@pytest.mark.parametrize(("name", "converted"), [("wonik_allegro", True), ("leap_hand", False)])
def test_self_contacts_are_stiff_pairs_and_other_contacts_unchanged(name, converted, monkeypatch):
    """Allegro's self-contacts (MuJoCo's 20 ms solref) become 4 ms pairs; LEAP's geoms
    are as stiff already (solref 0.1 ms, raised to 2 steps): they stay dynamic."""
    robot = load(name)
    # The table's pairs (Allegro's) have their own tests (test_sim_table_contact.py).
    monkeypatch.setattr(simulation, "stiff_table_contacts", lambda *a: 0)
    sim = HandSimulation(robot, "cube")
    m = sim.model
    hand = robot_geoms(m)
    dynamic = dynamic_pairs(m)
    pairs = {frozenset(map(int, p)) for p in zip(m.pair_geom1, m.pair_geom2, strict=True)}
    np.testing.assert_allclose(m.pair_solref[:, 0], 2 * sim.config.timestep)
    np.testing.assert_allclose(m.pair_solref[:, 1], 1.0)

    monkeypatch.setattr(simulation, "stiff_self_contacts", lambda *a: 0)  # as before
    plain = HandSimulation(robot, "cube").model
    assert plain.npair == 0 and robot_geoms(plain) == hand
    before = dynamic_pairs(plain)
    within = {p for p in before if p <= hand}
    assert len(within) > 100
    if converted:  # each self-contact an explicit pair, no dynamic one left, no other pair
        assert pairs == within and not any(p <= hand for p in dynamic)
    else:
        assert not pairs and {p for p in dynamic if p <= hand} == within
    others = {p for p in before if not p <= hand}
    assert any(p & hand for p in others)  # the hand with the table and the cube
    assert {p for p in dynamic if not p <= hand} == others  # unchanged
    own = np.maximum(m.geom_margin[m.pair_geom1], m.geom_margin[m.pair_geom2])
    np.testing.assert_allclose(m.pair_margin, own)  # the geoms' own margins


def test_allegro_pinch_on_the_real_keypoints_stays_shallow(real_keypoints):
    """The Allegro thumb and index pinching (real keypoints, frames 600-620): with
    MuJoCo's default contact they sank 16.9 mm into each other, now about 2.4 mm."""
    require_menagerie()
    from handbridge.retarget import build_retargeter
    from handbridge.retarget.pair import pair_configs

    retargeter = build_retargeter(pair_configs("allegro", None)[1])
    sim = HandSimulation(retargeter.robot, "table")
    sim.reset()
    hand = np.zeros(sim.model.ngeom, dtype=bool)
    hand[list(robot_geoms(sim.model))] = True
    deepest = 0.0
    for i in range(600, len(real_keypoints)):
        sim.step(retargeter.retarget(real_keypoints[i], None, i))
        d = sim.data
        geoms = d.contact.geom[: d.ncon]
        within = hand[geoms[:, 0]] & hand[geoms[:, 1]]
        if within.any():
            deepest = max(deepest, float(-d.contact.dist[: d.ncon][within].min()))
    assert deepest < 4e-3
