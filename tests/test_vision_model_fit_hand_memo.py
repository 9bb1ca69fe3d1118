"""The memo of the last judged hand: the same answers as building its capsules afresh,
its capsules built once for the questions asked of one fit."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.vision.model_fit import evidence
from handbridge.vision.model_fit import hand_memo as memo_module
from handbridge.vision.model_fit.geometry import capsules_at, project_capsules
from tests.test_vision_model_fit import _draw, _thumb_far_off


def test_memo_answers_as_fresh_capsules_and_builds_them_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    model, fitter, truth, views, start = _thumb_far_off()
    other = _draw(fitter, start)  # other silhouettes, same size
    hands = [model.forward(truth), model.forward(start)]
    built = []
    real = memo_module.capsules_at

    def counted(geometry, keypoints):  # type: ignore[no-untyped-def]
        built.append(1)
        return real(geometry, keypoints)

    monkeypatch.setattr(memo_module, "capsules_at", counted)
    for kp in (hands[0], hands[1], hands[0]):
        for sil in (views, other, views):
            fresh = project_capsules(capsules_at(fitter.geometry, kp), fitter._cameras)
            want = evidence.part_residuals(fresh, sil)
            n = len(built)
            got = fitter.part_residuals(kp, sil)
            assert np.array_equal(got[0], want[0], equal_nan=True)
            assert np.array_equal(got[1], want[1])
            # a caller's change to an answer does not reach the next one
            got[1][:] = -1
            assert np.array_equal(fitter.part_residuals(kp, sil)[1], want[1])
            counts = fitter.tip_outline_counts(kp, sil)
            assert np.array_equal(
                counts, evidence.tip_outline_counts(fresh, sil, fitter.config.support_px)
            )
            fitter.outlined_fingers(kp, sil)
            fitter.tip_evidence(kp, sil, np.zeros((0, 3)))
            # one hand's capsules are built at most once for all these questions
            assert len(built) - n <= 1
    # a new hand (or the first) builds them; the same hand on other silhouettes not
    assert len(built) == 3
