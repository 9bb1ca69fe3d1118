"""The robot pair: configs, bad input, the pair guard within and between hands, one hand
lost."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import require_menagerie, shared_path

from handbridge.errors import ConfigError, HandModelError, RetargetConfigError
from handbridge.resources import data_path
from handbridge.retarget.pair import (
    MIRROR,
    PairRetargeter,
    check_hands,
    check_pair_keypoints,
    facing_wrists,
    mirrored_wrists,
    pair_configs,
)
from handbridge.retarget.pair_guard import PairGuard
from handbridge.retarget.settings import SafetySettings
from handbridge.retarget.teleop_safety import pose7


@pytest.fixture(scope="module")
def allegro_pair() -> PairRetargeter:
    require_menagerie()
    return PairRetargeter(pair_configs("allegro"))


@pytest.fixture(scope="module")
def two_hands() -> np.ndarray:
    kp = np.load(shared_path("data", "human_hand_keypoints_right.npy"))
    return np.stack([kp @ MIRROR, kp], axis=1)


@pytest.mark.parametrize("bad", [0, 3, "2", True, 2.0])
def test_check_hands_names_the_valid_counts(bad: object) -> None:
    with pytest.raises(ConfigError, match=r"--hands .* valid: 1, 2"):
        check_hands(bad)
    assert check_hands(2) == 2


def test_pair_configs_sides_and_bad_pairs() -> None:
    require_menagerie()
    left, right = pair_configs("shadow", "allegro")
    assert (left.robot.side, right.robot.side) == ("left", "right")
    assert "allegro" in left.name and "shadow" in right.name
    with pytest.raises(
        RetargetConfigError, match=r"same side; robots with both sides: .*wonik_allegro"
    ):
        pair_configs("robotiq_2f85")
    right_yaml = str(data_path("robots") / "allegro_right.yaml")
    with pytest.raises(RetargetConfigError, match="two hands of the same side"):
        pair_configs("allegro", right_yaml)
    with pytest.raises(RetargetConfigError, match="unknown robot 'nohand'"):
        pair_configs("allegro", "nohand")


def test_pair_keypoints_need_a_left_and_a_right_hand(two_hands: np.ndarray) -> None:
    assert check_pair_keypoints(two_hands[:5]).shape == (5, 2, 21, 3)
    rights = np.stack([two_hands[:, 1], two_hands[:, 1]], axis=1)
    with pytest.raises(HandModelError, match="both hands look like right hands"):
        check_pair_keypoints(rights)
    with pytest.raises(HandModelError, match="hand 0 must be the left hand"):
        check_pair_keypoints(two_hands[:, ::-1])
    with pytest.raises(HandModelError, match=r"\(N, 2, 21, 3\)"):
        check_pair_keypoints(two_hands[:, 0])


def test_mirrored_wrists_mirror_the_keypoints(two_hands: np.ndarray) -> None:
    w = facing_wrists([0.2, 0.1])
    for i in range(2):
        right = two_hands[i, 1] @ w[i, 1, :3, :3].T + w[i, 1, :3, 3]
        left = two_hands[i, 0] @ w[i, 0, :3, :3].T + w[i, 0, :3, 3]
        plane = 0.06
        np.testing.assert_allclose(left[:, 0], 2 * plane - right[:, 0], atol=1e-12)
        np.testing.assert_allclose(left[:, 1:], right[:, 1:], atol=1e-12)
        assert np.linalg.det(w[i, 0, :3, :3]) == pytest.approx(1.0)
    assert mirrored_wrists(np.eye(4), 0.0).shape == (1, 2, 4, 4)


def test_guard_separates_overlapping_hands(allegro_pair: PairRetargeter) -> None:
    g = allegro_pair.guard
    q = [r.neutral for r in allegro_pair.retargeters]
    apart = np.array([[-0.15, 0, 0.6, 1, 0, 0, 0], [0.15, 0, 0.6, 1, 0, 0, 0]])
    close = np.array([[0.0, 0, 0.6, 1, 0, 0, 0], [0.01, 0, 0.6, 1, 0, 0, 0]])
    assert g.penetration(q, apart).deepest == 0.0
    assert g.penetration(q, close).between > 0.01
    out = g.enforce(q, close, q, apart)
    assert out.backoff.all() and 0.0 < out.alpha < 1.0
    # measured again by a guard of its own (another MuJoCo model of the pair)
    other = PairGuard(g.robots, g.settings)
    assert other.penetration(out.q, out.roots).deepest <= g.settings.penetration_tolerance


def test_guard_stops_a_hand_passing_through_the_other(allegro_pair: PairRetargeter) -> None:
    g = allegro_pair.guard
    q = [r.neutral for r in allegro_pair.retargeters]
    sides = np.array([[0.15, 0, 0.6, 1, 0, 0, 0], [-0.15, 0, 0.6, 1, 0, 0, 0]])
    swapped = sides * [[-1, 1, 1, 1, 1, 1, 1]]  # each root on the other's side
    assert g.penetration(q, sides).deepest == 0.0 and g.penetration(q, swapped).deepest == 0.0
    # both ends are clear; the way from one to the other goes through the other hand
    out = g.enforce(q, swapped, q, sides)
    assert out.backoff.all() and 0.0 < out.alpha < 0.5
    assert out.roots[0, 0] > out.roots[1, 0]  # still on their own sides
    tol = g.settings.penetration_tolerance
    assert PairGuard(g.robots, g.settings).penetration(out.q, out.roots).deepest <= tol
    # a way around (one hand 25 cm behind the other when they pass) is left as it is
    behind = np.zeros((2, 7))
    behind[0, 1] = 0.25
    around, start = swapped + behind, sides + behind
    free = g.enforce(q, around, q, start)
    assert not free.backoff.any() and free.alpha == 1.0
    np.testing.assert_array_equal(free.roots, around)


def test_hands_pressed_together_never_penetrate(
    allegro_pair: PairRetargeter, two_hands: np.ndarray
) -> None:
    n = 40
    gaps = np.abs(np.linspace(-0.25, 0.25, n))  # in, touching, through, out again
    wrists = facing_wrists(gaps, palms="each_other")
    cmds = allegro_pair.retarget_sequence(two_hands[200 : 200 + n], wrists)
    tol = allegro_pair.guard.settings.penetration_tolerance
    other = PairGuard(allegro_pair.guard.robots, allegro_pair.guard.settings)
    for c in cmds:
        roots = np.stack([k.base_pose for k in c.commands])
        pen = other.penetration([k.q for k in c.commands], roots)
        assert pen.deepest <= tol + 1e-12
        assert other.within_limits([k.q for k in c.commands])
    assert sum(c.pair_backoff.any() for c in cmds) >= 5  # the guard had to act
    assert any("backoff" in k.flags for c in cmds for k in c.commands)


def test_one_hand_lost_holds_only_that_hand(
    allegro_pair: PairRetargeter, two_hands: np.ndarray
) -> None:
    wrists = facing_wrists(np.full(12, 0.3))
    allegro_pair.reset(wrists[0])
    out = [allegro_pair.retarget(two_hands[i], wrists[i], None, i) for i in range(6)]
    for i in range(6, 12):
        w = wrists[i].copy()
        w[1, 0, 3] += 0.01 * (i - 5)  # the right hand moves on
        out.append(allegro_pair.retarget([None, two_hands[100 + i, 1]], [None, w[1]], None, i))
    left = [c.commands[0] for c in out[6:]]
    right = [c.commands[1] for c in out[6:]]
    assert all(c.held for c in left) and not any(c.held for c in right)
    assert all(np.array_equal(c.q, out[5].commands[0].q) for c in left)
    assert all(np.array_equal(c.base_pose, out[5].commands[0].base_pose) for c in left)
    assert not np.array_equal(right[-1].base_pose, out[5].commands[1].base_pose)


def test_guard_keeps_a_clearance_between_the_hands(allegro_pair: PairRetargeter) -> None:
    g = allegro_pair.guard
    assert g.clearance == g.settings.pair_clearance > g.settings.penetration_tolerance
    q = [r.neutral for r in allegro_pair.retargeters]
    apart = np.array([[-0.15, 0, 0.6, 1, 0, 0, 0], [0.15, 0, 0.6, 1, 0, 0, 0]])
    close = np.array([[0.0, 0, 0.6, 1, 0, 0, 0], [0.01, 0, 0.6, 1, 0, 0, 0]])
    out = g.enforce(q, close, q, apart)
    # a guard with no clearance, its margins raised to see the gap, measures it
    gap = g.clearance - g.settings.penetration_tolerance
    probe = PairGuard(g.robots, replace(g.settings, pair_clearance=0.0))
    probe.model.pair_margin[:] = 0.05  # the pairs between the hands
    probe.penetration(out.q, out.roots)
    d = probe.data
    hands = probe.geom_hand[d.contact.geom[: d.ncon]]
    between = d.contact.dist[: d.ncon][hands[:, 0] != hands[:, 1]]
    assert len(between) > 0 and between.min() >= gap - 1e-9
    assert between.min() < gap + 0.002  # backed off no further than needed (bisection)
    with pytest.raises(RetargetConfigError, match=r"pair_clearance must be >= 0, got -0.001"):
        SafetySettings(pair_clearance=-0.001)


def test_broad_phase_bounds_how_far_the_hands_close_in(allegro_pair: PairRetargeter) -> None:
    """Along a way of random joint changes, root moves and turns, no geom pair between
    the hands closes in by more than `way_rates` says (their bounding spheres' centres),
    and where `free_fraction` says the way is clear the hands keep the clearance."""
    from handbridge.retarget.pair_guard import RootPath

    g = allegro_pair.guard
    rng = np.random.default_rng(11)
    broad = g._broad
    assert broad is not None and len(broad.geom1) > 100

    def centres() -> np.ndarray:
        x = g.data.geom_xpos
        return np.linalg.norm(x[broad.geom1] - x[broad.geom2], axis=1)

    probe = PairGuard(g.robots, replace(g.settings, pair_clearance=0.0))
    probe.model.pair_margin[:] = 0.1  # sees every gap up to 10 cm
    cleared = 0
    for trial in range(18):  # joints only, roots only, both
        qs = [lo + rng.random(len(lo)) * (hi - lo) for lo, hi in zip(g.lower, g.upper, strict=True)]
        qc = [np.clip(v + rng.normal(scale=0.3, size=len(v)), g.lower[h], g.upper[h])
              for h, v in enumerate(qs)]  # fmt: skip
        rs = np.array([[-0.15, 0, 0.6, 1, 0, 0, 0], [0.15, 0, 0.6, 1, 0, 0, 0]], dtype=float)
        rs[:, :3] += rng.normal(scale=0.02, size=(2, 3))
        rc = rs.copy()
        if trial % 3:
            rc[:, :3] += rng.normal(scale=0.04, size=(2, 3))
            rc[:, 3:] += rng.normal(scale=0.2, size=(2, 4))
        if trial % 3 == 1:
            qc = qs
        path = RootPath(rs, rc)
        rates = g.way_rates(qs, qc, path)
        assert rates is not None
        g.penetration(qs, rs)
        start = centres()
        free = g.free_fraction(rates)
        for a in np.linspace(0.0, 1.0, 21):
            q = [qs[h] + a * (qc[h] - qs[h]) for h in range(2)]
            g.penetration(q, path.at(a))
            assert np.all(centres() >= start - a * rates - 1e-12)
            if a < free:  # proven clear: the probe measures the gaps
                probe.penetration(q, path.at(a))
                d = probe.data
                hands = probe.geom_hand[d.contact.geom]
                between = d.contact.dist[hands[:, 0] != hands[:, 1]]
                assert len(between) == 0 or between.min() >= g.clearance
        cleared += free > 0.2
    assert cleared >= 3  # the bound lets some of these ways go unchecked


def test_start_pose_must_keep_the_clearance(allegro_pair: PairRetargeter) -> None:
    """A start whose hands do not touch but are nearer than the clearance is refused,
    like one that penetrates: the start is the guard's first safe command."""
    g = allegro_pair.guard
    tol = g.settings.penetration_tolerance
    q = [r.neutral for r in allegro_pair.retargeters]
    for gap in np.arange(0.30, 0.0, -0.002):  # palms to each other, closing in
        wrists = facing_wrists([gap], palms="each_other")[0]
        roots7 = np.stack([pose7(allegro_pair.mappers[h].target(wrists[h])) for h in range(2)])
        if g.deepest(q, roots7) > tol:
            break
    assert g.penetration(q, roots7).deepest <= tol  # not touching: nearer than clearance
    with pytest.raises(RetargetConfigError, match=r"must keep 4.00 mm apart.*farther apart"):
        allegro_pair.reset(wrists)
    allegro_pair.reset(facing_wrists([gap + 0.01], palms="each_other")[0])  # accepted
    allegro_pair.reset()


def test_broad_phase_spares_the_steps_of_a_clear_way(
    allegro_pair: PairRetargeter, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Long ways the hands stay apart on are not checked in 1 cm steps (29 and 9 pose
    checks before), and the result is the command itself."""
    g = allegro_pair.guard
    q = [r.neutral for r in allegro_pair.retargeters]
    checks = []
    deepest = g.deepest
    monkeypatch.setattr(g, "deepest", lambda *a: checks.append(1) or deepest(*a))
    sides = np.array([[0.3, 0, 0.6, 1, 0, 0, 0], [-0.3, 0, 0.6, 1, 0, 0, 0]])
    up = sides.copy()
    up[:, 2] += 0.1  # both 10 cm up, 60 cm apart
    out = g.enforce(q, up, q, sides)
    assert len(checks) == 0 and not out.backoff.any()
    np.testing.assert_array_equal(out.roots, up)
    start = np.array([[0.15, 0.4, 0.6, 1, 0, 0, 0], [-0.15, 0, 0.6, 1, 0, 0, 0]])
    around = start * [[-1, 1, 1, 1, 1, 1, 1]]  # the left hand passes 40 cm behind
    checks.clear()
    out = g.enforce(q, around, q, start)
    assert len(checks) < 10 and not out.backoff.any()


def test_pair_mappers_are_the_one_hand_builder_with_the_mirrored_forearm_tilt() -> None:
    """The pair builds each hand's wrist mapper as one hand does (`wrist_mapper`, with the
    pair's workspace): the Shadow pair's roots get the forearm tilt, the left one the mirror
    of the right one; Allegro's none; ``forearm_clearance=False`` turns it off."""
    require_menagerie()
    from handbridge.retarget.workspace import forearm_tilt, tilt_about, wrist_mapper

    mirror_hand, mirror_root = np.diag([-1.0, 1.0, 1.0, 1.0]), np.diag([1.0, -1.0, 1.0, 1.0])
    for name in ("shadow", "allegro"):
        configs = pair_configs(name)
        pair = PairRetargeter(configs)
        plain = PairRetargeter(configs, forearm_clearance=False)
        tilts = [forearm_tilt(c, r) for c, r in zip(configs, pair.robots, strict=True)]
        for h, (c, r) in enumerate(zip(configs, pair.robots, strict=True)):
            one = wrist_mapper(pair.workspace, c, r)
            np.testing.assert_array_equal(pair.mappers[h].root_in_hand, one.root_in_hand)
            assert pair.mappers[h].workspace is pair.workspace
            angle, pivot = tilts[h]
            turned = tilt_about(angle, pivot) @ plain.mappers[h].root_in_hand
            np.testing.assert_allclose(pair.mappers[h].root_in_hand, turned, atol=1e-12)
        left, right = (m.root_in_hand for m in pair.mappers)
        np.testing.assert_allclose(left, mirror_hand @ right @ mirror_root, atol=1e-9)
        if name == "shadow":
            assert tilts[0][0] == tilts[1][0] and 0.05 < tilts[0][0] < 0.3
            np.testing.assert_allclose(tilts[0][1], mirror_hand[:3, :3] @ tilts[1][1], atol=1e-9)
            for h in range(2):
                assert not np.allclose(pair.mappers[h].root_in_hand, plain.mappers[h].root_in_hand)
        else:
            assert tilts[0][0] == tilts[1][0] == 0.0
            for h in range(2):
                np.testing.assert_array_equal(
                    pair.mappers[h].root_in_hand, plain.mappers[h].root_in_hand
                )
