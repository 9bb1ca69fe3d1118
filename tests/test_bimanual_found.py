"""Hands found by `BimanualTracker`: a hand whose identity was kept since its last
accepted fit is reported without one, and on a render of one hand partly in front of
the other (occlusion seed 23, which no benchmark or other test uses) both hands are
found, never swapped."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_bimanual import RIG, _frame

from handbridge.hand import HandModel
from handbridge.render import BimanualConfig as RenderConfig
from handbridge.render import BimanualSource
from handbridge.vision.bimanual import BimanualConfig, BimanualTracker
from handbridge.vision.observation import HandObservation


def _fitted_first(tracker: BimanualTracker, frames: int) -> None:
    """Both hands' palms at their slots' centres, taken as accepted model fits on the
    first ``frames`` frames measured, then never."""
    for s, tr in enumerate(tracker.trackers):
        measure = tr.measure
        count = [0]

        def palm_at_slot(
            *args: object, _m: object = measure, _s: int = s, _n: list[int] = count, **kw: object
        ) -> HandObservation:
            o = _m(*args, **kw)  # type: ignore[operator]
            palm = np.eye(4)
            palm[:3, 3] = tracker.slots[_s].centre
            flags = tuple(f for f in o.flags if f != "model_fitted")
            _n[0] += 1
            fit = ("model_fitted",) if _n[0] <= frames else ("predicted",)
            return replace(o, has_hand=True, palm_pose=palm, flags=(*flags, *fit))

        tr.measure = palm_at_slot  # type: ignore[method-assign]


@pytest.mark.parametrize(("path", "reported"), [((), 9), ((0.09, 0.02, 0.08), 2)])
def test_a_hand_kept_apart_since_its_fit_is_reported_without_one(
    path: tuple[float, ...], reported: int
) -> None:
    """Both hands fitted on their first 3 frames, then never: 0.27 m apart all along,
    hand 0 is still reported (its identity kept since its fit); passing within
    ``unconfirmed_apart`` of hand 1 on frame 5 (0.14 m, ``path``: its x [m] from frame
    4) it is not reported from then on, back apart or not (it may have changed hands)."""
    tracker = BimanualTracker(RIG, BimanualConfig(side_frames=0))
    _fitted_first(tracker, 3)
    found = []
    for k in range(12):
        x = path[k - 4] if 4 <= k < 4 + len(path) else 0.15 if k < 4 else 0.14
        obs = tracker.observe(_frame(k, [(x, 0.0, 0.5), (-0.12, 0.0, 0.5)]))
        assert obs.hands[0].track_id == tracker.slots[0].track_id >= 0, k
        found.append(k >= 3 and obs.hands[0].has_hand)
    assert sum(found) == reported, found
    assert found[3] and found[4]


def test_occlusion_render_both_hands_found_never_swapped() -> None:
    """Occlusion seed 23 (0.18 m hands, clutter, 60 frames): a lone hand's region held
    the second hand, unfound yet, and adapted the skin model to it as not skin; the
    hands' blobs then vanished (0 frames found of 60 each before the skin was kept from
    adapting while a hand is not measured alone)."""
    lengths = (0.18, 0.18)
    models = (HandModel.default("left", lengths[0]), HandModel.default("right", lengths[1]))
    tracker = BimanualTracker(RIG, models=models)
    cfg = RenderConfig(
        sequence="occlusion", frames=60, seed=23, hand_lengths=lengths, background="clutter"
    )
    found, swaps = [0, 0], [0, 0]
    with BimanualSource(cfg) as src:
        for fr in src:
            truth = fr.truth
            obs = tracker.observe(fr.without_truth())
            for h in (0, 1):
                o = obs.hands[h]
                if not o.has_hand:
                    continue
                found[h] += 1
                w = np.asarray(o.palm_pose)[:3, 3]
                d = [np.linalg.norm(w - truth.hands[k].wrist_pose_left[:3, 3]) for k in (0, 1)]
                swaps[h] += int(d[1 - h] < d[h] and d[h] > 0.05)
    assert swaps == [0, 0]
    assert min(found) >= 15, found
