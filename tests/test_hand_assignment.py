"""Two hands' identities: stereo candidates, gated assignment, holding, sides."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.stereo.defaults import default_rig
from handbridge.vision.blobs import Blob
from handbridge.vision.hand_assignment import (
    AssignmentConfig,
    Candidate,
    HandSlot,
    assign_hands,
    crossed,
    new_hands,
    sides_by_layout,
    stereo_candidates,
)

CFG = AssignmentConfig()


def _blob(uv: np.ndarray, area: float = 6000.0) -> Blob:
    return Blob(area, (float(uv[0]), float(uv[1])), 60.0, 30.0, 0.0, (0, 0, 10, 10), 1)


def _cand(i: int, j: int, c: tuple[float, float, float], area: float = 1e4) -> Candidate:
    return Candidate(i, j, np.array(c), 1.0, area)


def test_candidates_are_the_pairs_at_a_plausible_depth() -> None:
    rig = default_rig()
    pts = np.array([[-0.1, 0.0, 0.5], [0.1, 0.0, 0.5]])  # side by side, same height
    ul, ur = rig.project(pts)
    cands = stereo_candidates([_blob(u) for u in ul], [_blob(u) for u in ur], rig, CFG)
    pairs = {(c.left, c.right) for c in cands}
    assert (0, 0) in pairs and (1, 1) in pairs
    for c in cands:  # the true pairs triangulate to the points; a cross pair, elsewhere
        if (c.left, c.right) in ((0, 0), (1, 1)):
            assert np.allclose(c.centre, pts[c.left], atol=1e-3)
        else:
            assert not np.allclose(c.centre, pts[0], atol=0.05)
            assert not np.allclose(c.centre, pts[1], atol=0.05)


def test_assignment_follows_the_predictions_and_uses_no_blob_twice() -> None:
    a, b = HandSlot("left"), HandSlot("right")
    a.start(0, np.array([0.1, 0.0, 0.5]), 0.0)
    b.start(1, np.array([-0.1, 0.0, 0.5]), 0.0)
    cands = [
        _cand(0, 0, (-0.09, 0.0, 0.5)),
        _cand(1, 1, (0.11, 0.0, 0.5)),
        _cand(0, 1, (0.0, 0.0, 0.3)),  # a cross pair sharing their blobs
    ]
    assert assign_hands((a, b), cands, 1 / 15, CFG) == (1, 0)


def test_a_held_hand_is_not_given_a_far_candidate() -> None:
    a, b = HandSlot("left"), HandSlot("right")
    a.start(0, np.array([0.1, 0.0, 0.5]), 0.0)
    b.start(1, np.array([-0.1, 0.0, 0.5]), 0.0)
    # only the right hand is found: the left is held, its slot not given to it
    cands = [_cand(0, 0, (-0.1, 0.0, 0.5))]
    assert assign_hands((a, b), cands, 1 / 15, CFG) == (-1, 0)
    # a lone candidate between both: the nearer hand takes it
    cands = [_cand(0, 0, (0.03, 0.0, 0.5))]
    assert assign_hands((a, b), cands, 1 / 15, CFG) == (0, -1)


def test_velocity_carries_a_hand_through_a_crossing() -> None:
    a, b = HandSlot("left"), HandSlot("right")
    dt = 1 / 15
    xa, xb = 0.06, -0.06
    a.start(0, np.array([xa, 0.0, 0.5]), 0.0)
    b.start(1, np.array([xb, 0.0, 0.55]), 0.0)
    for k in range(1, 12):  # they move toward each other and cross at 1.8 cm/frame
        t = k * dt
        pa, pb = (xa - 0.018 * k, 0.0, 0.5), (xb + 0.018 * k, 0.0, 0.55)
        cands = [_cand(0, 0, pb), _cand(1, 1, pa)]
        got = assign_hands((a, b), cands, t, CFG)
        assert got == (1, 0), k
        a.update(cands[1].centre, t)
        b.update(cands[0].centre, t)


def test_new_hands_pair_blobs_alike_and_share_none() -> None:
    def cand(i: int, j: int, epi: float, ratio: float, area: float = 1e4) -> Candidate:
        return Candidate(i, j, np.zeros(3), epi, area, ratio)

    true_pairs = [cand(0, 0, 2.0, 1.05), cand(1, 1, 3.0, 1.1)]
    cross = [cand(0, 1, 1.0, 1.8, 2e4), cand(1, 0, 40.0, 1.7)]  # larger, unlike in area
    cands = [*cross, *true_pairs]
    assert sorted(new_hands(cands, (), 2, 0.0)) == [2, 3]  # two hands, not the big cross
    assert new_hands(cands, (), 1, 0.0) == [2]  # the pair most like one hand
    assert new_hands(cands, (2,), 2, 0.0) == [3]  # no blob of a taken one
    assert new_hands(cands, (), 2, 1.5e4) == [0]
    assert new_hands(cands, (), 2, 1.5e4, max_ratio=1.35) == []  # one view's blob of two


def test_sides_by_layout() -> None:
    left_of_image, right_of_image = np.array([-0.1, 0, 0.5]), np.array([0.1, 0, 0.5])
    assert sides_by_layout([left_of_image, right_of_image], "facing") == [1, 0]
    assert sides_by_layout([left_of_image, right_of_image], "behind") == [0, 1]
    assert sides_by_layout([right_of_image], "facing") == [0]


def test_slot_holds_then_drops() -> None:
    s = HandSlot("left")
    assert not s.tracked
    s.start(3, np.array([0.0, 0.0, 0.5]), 1.0)
    assert s.tracked and s.gate(1.0, CFG) == pytest.approx(CFG.gate)
    assert s.gate(2.0, CFG) == pytest.approx(CFG.gate + CFG.gate_speed * CFG.hold)
    s.drop()
    assert not s.tracked


def test_bad_config_names_the_value() -> None:
    with pytest.raises(ConfigError, match="layout 'sideways' unknown; valid: 'behind', 'facing'"):
        AssignmentConfig(layout="sideways")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="depth_range"):
        AssignmentConfig(depth_range=(1.0, 0.5))


def test_a_held_hand_does_not_take_the_blob_nearer_the_other_hand() -> None:
    front, back = HandSlot("right"), HandSlot("left")
    back.start(0, np.array([0.08, 0.0, 0.62]), 0.0)  # hidden since t = 0: a wide gate
    front.start(1, np.array([0.07, 0.0, 0.48]), 0.4)
    # the front hand's blob, its centroid moved by the other hand's edge beyond the
    # front hand's own gate: neither takes it (never the hand behind)
    cands = [_cand(0, 0, (-0.045, 0.0, 0.48))]
    assert back.gate(0.47, CFG) > 0.19 > 0.115 > front.gate(0.47, CFG)
    assert assign_hands((back, front), cands, 0.47, CFG) == (-1, -1)
    # barred: the front hand's blob is not the hidden hand's, however near
    assert assign_hands((back, front), cands, 0.47, CFG, barred=({0}, set())) == (-1, -1)
    cands = [_cand(0, 0, (0.075, 0.0, 0.60))]
    assert assign_hands((back, front), cands, 0.47, CFG) == (0, -1)
    assert assign_hands((back, front), cands, 0.47, CFG, barred=({0}, set())) == (-1, -1)


def test_a_pair_behind_the_cameras_is_dropped_quietly(recwarn: pytest.WarningsRecorder) -> None:
    rig = default_rig()
    pts = np.array([[-0.1, 0.0, 0.5], [0.1, 0.0, 0.5]])
    ul, ur = rig.project(pts)
    # the left image's left blob with the right image's right one: behind the cameras
    cands = stereo_candidates([_blob(ul[0])], [_blob(ur[1])], rig, CFG)
    assert cands == [] and not [w for w in recwarn if "behind" in str(w.message)]


def test_a_hand_s_gate_grows_from_when_its_blobs_were_last_seen() -> None:
    """A hand last measured at t = 0 whose blobs were assigned to it at t = 0.4 s (its
    palm rejected on them): its gate at 0.47 s is that of 1/15 s unseen, not 0.47 s."""
    slot = HandSlot("left")
    slot.start(0, np.array([0.1, 0.0, 0.5]), 0.0)
    slot.seen = 0.4
    assert slot.gate(0.4 + 1 / 15, CFG) == pytest.approx(CFG.gate + CFG.gate_speed / 15)
    slot.drop()
    slot.start(0, np.array([0.1, 0.0, 0.5]), 1.0)
    assert slot.seen == 1.0


def test_new_hands_are_apart_and_in_the_same_order_in_both_views() -> None:
    """Two parts of one hand 9 cm apart are not two new hands; nor is a pair whose blobs
    lie in opposite orders along u in the two views (one view's blob of one hand with the
    other view's of the other hand), though it pairs best."""
    near = [_cand(0, 0, (0.0, 0.06, 0.55)), _cand(1, 1, (0.0, -0.03, 0.55))]
    assert len(new_hands(near, (), 2, 0.0, apart=CFG.start_apart)) == 1
    assert len(new_hands(near, (), 2, 0.0)) == 2
    # view 0: hand A at u 424, hand B at u 302; view 1: A at 346, B at 210
    a = Candidate(0, 0, np.array([0.15, 0.0, 0.6]), 6.0, 7000.0, 1.3, (424.0, 346.0))
    b = Candidate(1, 1, np.array([-0.03, 0.0, 0.55]), 1.0, 5000.0, 1.0, (302.0, 210.0))
    cross = Candidate(0, 2, np.array([0.05, 0.0, 0.22]), 0.5, 5400.0, 1.1, (424.0, 201.0))
    fingers = Candidate(2, 1, np.array([-0.02, 0.06, 0.54]), 0.5, 4200.0, 1.0, (302.0, 210.0))
    assert crossed(cross, fingers) and not crossed(a, b)
    picked = new_hands([a, b, cross, fingers], (), 2, 0.0, apart=CFG.start_apart)
    assert len(picked) == 2 and 2 not in picked  # the least summed cost: [2, 3]


def test_start_apart_must_not_be_negative() -> None:
    with pytest.raises(ConfigError, match="start_apart"):
        AssignmentConfig(start_apart=-0.1)
