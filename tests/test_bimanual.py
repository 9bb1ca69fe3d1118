"""`BimanualTracker` on synthetic stereo blobs: identities through a crossing, a hand
held over a short loss, a second hand that never appears, bad input."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from handbridge.errors import ConfigError, VisionError
from handbridge.stereo import StereoFrame
from handbridge.stereo.defaults import default_rig
from handbridge.vision.bimanual import (
    BimanualConfig,
    BimanualObservation,
    BimanualTracker,
    check_hands,
)
from handbridge.vision.hand_assignment import AssignmentConfig
from handbridge.vision.observation import HandObservation

RIG = default_rig()
SKIN = ((130, 160, 220), (100, 140, 200))


def _frame(
    k: int,
    hands: list[tuple[float, float, float] | None],
    size: tuple[float, float] = (0.09, 0.05),
    angle: int = 70,
) -> StereoFrame:
    """Frame ``k`` at 15 fps with a skin ellipse (``size`` [m], major axis at ``angle``
    [deg]) at each hand's centre [m], the farther drawn first."""
    w, h = RIG.left.width, RIG.left.height
    images = []
    for view in (0, 1):
        img = np.full((h, w, 3), (60, 90, 40), np.uint8)
        shown = [(p, SKIN[i]) for i, p in enumerate(hands) if p is not None]
        for p, colour in sorted(shown, key=lambda x: -x[0][2]):
            uv = RIG.project(np.array([p]))[view][0]
            f = RIG.left.fx / p[2]
            axes = (int(0.5 * size[0] * f), int(0.5 * size[1] * f))
            cv2.ellipse(img, (int(uv[0]), int(uv[1])), axes, angle, 0, 360, colour, -1)
        images.append(img)
    t = k / 15.0
    return StereoFrame(left=images[0], right=images[1], t_left=t, t_right=t, index=k)


def _ids(tracker: BimanualTracker) -> tuple[int, int]:
    return (tracker.slots[0].track_id, tracker.slots[1].track_id)


def test_identities_kept_through_a_crossing() -> None:
    tracker = BimanualTracker(RIG)
    ids = None
    for k in range(26):
        a = (0.15 - 0.012 * k, 0.0, 0.50)  # starts at +x: the user's left (facing)
        b = (-0.15 + 0.012 * k, 0.01, 0.56)  # behind it when they cross
        obs = tracker.observe(_frame(k, [a, b]))
        assert isinstance(obs, BimanualObservation)
        assert obs.sides == ("left", "right")
        assert [h.side for h in obs.hands] == ["left", "right"]
        if k == 0:
            ids = _ids(tracker)
            assert min(ids) >= 0 and ids[0] != ids[1]
        assert _ids(tracker) == ids, k  # the same tracks throughout
        for slot, p in zip(tracker.slots, (a, b), strict=True):
            if slot.time == obs.timestamp:  # measured this frame: at its own hand (the
                # one behind by its visible part while they cross)
                assert np.linalg.norm(slot.centre - np.array(p)) < 0.05, k
    assert tracker.slots[0].centre[0] < -0.1 < 0.1 < tracker.slots[1].centre[0]


def test_a_lost_hand_is_held_then_dropped_and_never_given_to_the_other() -> None:
    cfg = BimanualConfig(assignment=AssignmentConfig(hold=0.3))
    tracker = BimanualTracker(RIG, cfg)
    a, b = (0.12, 0.0, 0.5), (-0.12, 0.0, 0.5)
    tracker.observe(_frame(0, [a, b]))
    ids = _ids(tracker)
    for k in range(1, 4):  # the left hand is gone for 3 frames (0.2 s): held
        obs = tracker.observe(_frame(k, [None, b]))
        assert "held" in obs.hands[0].flags and obs.hands[0].track_id == ids[0]
        assert _ids(tracker) == ids
    obs = tracker.observe(_frame(4, [a, b]))
    assert _ids(tracker) == ids and "held" not in obs.hands[0].flags
    for k in range(5, 12):  # gone 0.47 s > hold: dropped; the right hand keeps its own
        obs = tracker.observe(_frame(k, [None, b]))
    assert tracker.slots[0].track_id == -1 and obs.hands[0].track_id == -1
    assert tracker.slots[1].track_id == ids[1]
    obs = tracker.observe(_frame(12, [a, b]))  # back: a new track, in its own slot,
    assert "new_track" in obs.hands[0].flags  # with the identity it had before
    assert _ids(tracker) == ids and obs.hands[0].track_id == ids[0]


def test_a_lone_hand_takes_its_side_of_the_cameras_middle() -> None:
    """The default rig's cameras are 12 cm apart: a hand at x = 4 cm (left camera
    frame) is on the image's left of the middle (x = 6 cm): the user's right hand."""
    tracker = BimanualTracker(RIG)
    obs = tracker.observe(_frame(0, [None, (0.04, 0.0, 0.5)]))
    assert not obs.hands[0].has_hand and _ids(tracker)[0] == -1
    assert _ids(tracker)[1] >= 0
    tracker = BimanualTracker(RIG)
    tracker.observe(_frame(0, [(0.08, 0.0, 0.5), None]))
    assert _ids(tracker)[0] >= 0 and _ids(tracker)[1] == -1


def test_two_hands_side_by_side_in_one_blob_start_no_track() -> None:
    """Two hand-sized ellipses (18 x 10 cm) end to end at one depth form one blob twice
    a hand's length in both views: no track starts on it (neither hand is put on the
    other's identity); both start once they part."""
    tracker = BimanualTracker(RIG)
    for k in range(3):
        obs = tracker.observe(_frame(k, [(0.10, 0.0, 0.5), (-0.07, 0.0, 0.5)], (0.18, 0.1), 0))
        assert not any(h.has_hand for h in obs.hands), k
        assert _ids(tracker) == (-1, -1)
    obs = tracker.observe(_frame(3, [(0.25, 0.0, 0.5), (-0.10, 0.0, 0.5)], (0.18, 0.1), 0))
    assert min(_ids(tracker)) >= 0
    assert tracker.slots[0].centre[0] > tracker.slots[1].centre[0]


def test_no_new_track_next_to_a_held_hand() -> None:
    """A blob pair within ``start_clearance`` of a held hand (a fragment of it) starts
    no track in the free slot; the held hand takes it back within its gate."""
    tracker = BimanualTracker(RIG)
    tracker.observe(_frame(0, [(0.16, 0.0, 0.5), None]))
    ids = _ids(tracker)
    assert ids[0] >= 0 and ids[1] == -1
    tracker.observe(_frame(1, [None, None]))  # lost: held
    obs = tracker.observe(_frame(2, [(0.16, 0.0, 0.35), None]))  # 15 cm nearer
    assert _ids(tracker)[1] == -1 and "new_track" not in obs.hands[1].flags


def test_two_fits_on_one_hand_report_one() -> None:
    """Both slots' palms on one hand (closer than ``min_separation``): the slot whose
    prediction is further from it is not found that frame."""
    tracker = BimanualTracker(RIG)
    tracker.observe(_frame(0, [(0.15, 0.0, 0.5), (-0.12, 0.0, 0.5)]))
    assert min(_ids(tracker)) >= 0
    palm = np.eye(4)
    palm[:3, 3] = (0.15, 0.0, 0.5)
    hand = HandObservation.no_hand(1, 0.1, "left")
    from dataclasses import replace

    on_left = replace(hand, has_hand=True, palm_pose=palm)
    measured = [(on_left, None), (replace(on_left, side="right"), None)]
    assert tracker._duplicates(measured, 0.1) == [1]  # type: ignore[arg-type]
    apart = palm.copy()
    apart[0, 3] = -0.12
    measured[1] = (replace(on_left, side="right", palm_pose=apart), None)
    assert tracker._duplicates(measured, 0.1) == []  # type: ignore[arg-type]


def test_a_second_hand_that_never_appears_is_reported() -> None:
    tracker = BimanualTracker(RIG)
    for k in range(4):
        obs = tracker.observe(_frame(k, [None, (-0.1, 0.0, 0.5)]))
        assert obs.hands[0].flags == ("no_hand",)
    summary = tracker.summary()
    assert summary["hands_never_seen"] == ["left"]
    assert summary["frames_with_hand"] == {"left": 0, "right": 4}


def test_hands_and_sides_are_checked() -> None:
    assert check_hands(2) == 2 and check_hands(1) == 1
    with pytest.raises(ConfigError, match=r"hands 3 not supported; valid: 1, 2"):
        check_hands(3)
    with pytest.raises(ConfigError, match="hands True"):
        check_hands(True)
    no = HandObservation.no_hand(0, 0.0, "right")
    with pytest.raises(VisionError, match="side 'right' in slot 'left'"):
        BimanualObservation(0, 0.0, (no, no))  # two hands of the same side
    with pytest.raises(VisionError, match="valid: 'left', 'right'"):
        BimanualObservation(0, 0.0, (HandObservation.no_hand(0, 0.0, "left"), no)).hand("up")  # type: ignore[arg-type]


def _views_frame(k: int, spots: list[tuple[tuple[float, float, float], ...]]) -> StereoFrame:
    """Frame ``k``: per view, a skin ellipse of 9 x 5 cm drawn at each spot's point in
    that view (``spots``: one point per view), sized by the left view's point depth."""
    w, h = RIG.left.width, RIG.left.height
    images = []
    for view in (0, 1):
        img = np.full((h, w, 3), (60, 90, 40), np.uint8)
        for i, spot in enumerate(spots):
            p = spot[view]
            uv = RIG.project(np.array([p]))[view][0]
            f = RIG.left.fx / spot[0][2]
            axes = (int(0.045 * f), int(0.025 * f))
            cv2.ellipse(img, (int(uv[0]), int(uv[1])), axes, 70, 0, 360, SKIN[i], -1)
        images.append(img)
    t = k / 15.0
    return StereoFrame(left=images[0], right=images[1], t_left=t, t_right=t, index=k)


def test_no_track_starts_on_a_pair_too_small_for_its_depth() -> None:
    """A phantom: blobs of a hand's size at 0.5 m whose disparity puts them at 0.25 m
    (one view's blob of one hand paired with the other view's of the other hand) are
    4.5 cm long there, half the smallest hand: no track starts on them; the same blobs
    where their disparity agrees with their size start one."""
    tracker = BimanualTracker(RIG)
    near = (0.03, 0.0, 0.25)
    far = (0.06, 0.0, 0.5)  # both project near the image's middle
    for k in range(3):
        obs = tracker.observe(_views_frame(k, [(far, near)]))
        assert _ids(tracker) == (-1, -1), k
        assert not any(hand.has_hand for hand in obs.hands)
    tracker.observe(_views_frame(3, [(far, far)]))
    assert max(_ids(tracker)) >= 0


def test_start_size_must_not_be_negative() -> None:
    with pytest.raises(ConfigError, match="start_size must be >= 0"):
        AssignmentConfig(start_size=-0.01)


def test_missing_image_predicts_both_hands() -> None:
    tracker = BimanualTracker(RIG)
    tracker.observe(_frame(0, [(0.1, 0.0, 0.5), (-0.1, 0.0, 0.5)]))
    f = _frame(1, [(0.1, 0.0, 0.5), (-0.1, 0.0, 0.5)])
    obs = tracker.observe(
        StereoFrame(left=f.left, right=None, t_left=f.t_left, t_right=f.t_right, index=1)
    )
    assert all("missing_frame" in h.flags for h in obs.hands)
    assert [h.track_id for h in obs.hands] == list(_ids(tracker))


def test_two_right_hands_are_flagged_not_swapped() -> None:
    """Two hands of the same side (a render of two right hands): both tracked in their
    slots, the side test's conflict flagged (no hand moved to the other's slot)."""
    from handbridge.render import BimanualConfig as RenderConfig
    from handbridge.render import BimanualSource

    tracker = BimanualTracker(RIG)
    flags: list[tuple[str, ...]] = []
    cfg = RenderConfig(sequence="wave_and_pinch", frames=8, seed=4, sides=("right", "right"))
    with BimanualSource(cfg) as src:
        for fr in src:
            obs = tracker.observe(fr.without_truth())
            flags.append(tuple(f for h in obs.hands for f in h.flags))
            ids = _ids(tracker)
    assert tracker.conflict and any("side_conflict" in f for f in flags[-3:])
    assert min(ids) >= 0 and ids[0] != ids[1]


def test_a_palm_the_fit_did_not_confirm_is_not_reported() -> None:
    """A hand measured without an accepted model fit (its palm the contour's estimate or
    a prediction) is reported not found, held with its identity; its blobs still move
    its slot."""
    from dataclasses import replace

    tracker = BimanualTracker(RIG)
    measure = tracker.trackers[0].measure

    def unconfirmed(*args: object, **kwargs: object) -> HandObservation:
        o = measure(*args, **kwargs)  # type: ignore[arg-type]
        palm = np.eye(4)
        palm[:3, 3] = tracker.slots[0].centre
        flags = tuple(f for f in o.flags if f not in ("model_fitted", "palm_unreliable"))
        return replace(o, has_hand=True, palm_pose=palm, flags=(*flags, "predicted"))

    tracker.trackers[0].measure = unconfirmed  # type: ignore[method-assign]
    checked = 0
    for k in range(6):
        a = (0.15 - 0.01 * k, 0.0, 0.5)
        obs = tracker.observe(_frame(k, [a, (-0.12, 0.0, 0.5)]))
        if tracker.slots[0].tracked and not tracker.sides.running[0]:
            assert not obs.hands[0].has_hand and "held" in obs.hands[0].flags, k
            assert obs.hands[0].track_id == tracker.slots[0].track_id >= 0
            checked += 1
    assert checked >= 2
    assert abs(tracker.slots[0].centre[0] - 0.10) < 0.02  # followed by its blobs
    assert tracker.summary()["frames_with_hand"]["left"] == 0


def _unconfirmed_left_fitted_right(tracker: BimanualTracker) -> None:
    """Hand 0's palm never confirmed by a model fit (a palm measured at its slot's
    centre, not one held from before: no ``palm_unreliable``); hand 1's every palm
    taken as an accepted fit."""
    from dataclasses import replace

    measure0, measure1 = tracker.trackers[0].measure, tracker.trackers[1].measure

    def unconfirmed(*args: object, **kwargs: object) -> HandObservation:
        o = measure0(*args, **kwargs)  # type: ignore[arg-type]
        palm = np.eye(4)
        palm[:3, 3] = tracker.slots[0].centre
        flags = tuple(f for f in o.flags if f not in ("model_fitted", "palm_unreliable"))
        return replace(o, has_hand=True, palm_pose=palm, flags=(*flags, "predicted"))

    def fitted(*args: object, **kwargs: object) -> HandObservation:
        o = measure1(*args, **kwargs)  # type: ignore[arg-type]
        palm = np.eye(4)
        palm[:3, 3] = tracker.slots[1].centre
        return replace(o, has_hand=True, palm_pose=palm, flags=(*o.flags, "model_fitted"))

    tracker.trackers[0].measure = unconfirmed  # type: ignore[method-assign]
    tracker.trackers[1].measure = fitted  # type: ignore[method-assign]


@pytest.mark.parametrize(("right_x", "reported"), [(-0.12, True), (0.02, False)])
def test_an_unconfirmed_palm_apart_from_a_fitted_hand_is_reported(
    right_x: float, reported: bool
) -> None:
    """A palm without an accepted fit is reported when the other hand's fit was
    accepted and the palms lie ``unconfirmed_apart`` apart (0.27 m here); 0.13 m apart
    it may lie on the other hand: held, not reported."""
    tracker = BimanualTracker(RIG, BimanualConfig(side_frames=0))
    _unconfirmed_left_fitted_right(tracker)
    seen = 0
    for k in range(6):
        obs = tracker.observe(_frame(k, [(0.15, 0.0, 0.5), (right_x, 0.0, 0.5)]))
        assert obs.hands[1].has_hand, k
        if tracker.slots[0].tracked:
            assert obs.hands[0].has_hand == reported, k
            assert reported or "held" in obs.hands[0].flags
            seen += 1
    assert seen >= 5
    assert tracker.summary()["frames_with_hand"]["left"] == (seen if reported else 0)


@pytest.mark.parametrize("retest", [8, 0])
def test_hands_never_fitted_have_their_sides_tested_again(retest: int) -> None:
    """Two hands measured on their blobs without one accepted model fit (each model
    may be of the other hand's side): after ``side_retest`` such frames both side tests
    run again on the same tracks, the next time after twice as many; with
    ``side_retest`` 0 they never do."""
    from dataclasses import replace

    tracker = BimanualTracker(RIG, BimanualConfig(side_retest=retest))
    for tr in tracker.trackers:
        measure = tr.measure

        def unfitted(*args: object, _m: Any = measure, **kwargs: object) -> HandObservation:
            o = _m(*args, **kwargs)
            return replace(o, flags=tuple(f for f in o.flags if f != "model_fitted"))

        tr.measure = unfitted  # type: ignore[method-assign]
    running: list[bool] = []
    ids = set()
    for k in range(24):
        tracker.observe(_frame(k, [(0.15, 0.0, 0.5), (-0.12, 0.0, 0.5)]))
        running.append(all(tracker.sides.running))
        ids.add(_ids(tracker))
    assert len(ids) == 1 and min(next(iter(ids))) >= 0  # the same two tracks throughout
    restarts = [k for k in range(1, 24) if running[k] and not running[k - 1]]
    assert running[0]  # the first tests, as the tracks start
    # the tracks start on frame 0: their 8th frame without a fit is frame 7, the
    # count starts over, and its 16th is frame 23 (every 8th, 15 and 23, before)
    assert restarts == ([7, 23] if retest else []), running
