"""Two-hand evaluation: per-hand scores on bimanual renders, swaps, hidden tips, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handbridge.cli import main
from handbridge.stereo import default_rig


def _tracked(sequence: str, frames: int, seed: int = 3) -> list[tuple[object, object]]:
    """(BimanualObservation, BimanualTruth) of a short bimanual render."""
    from handbridge.render import BimanualSource
    from handbridge.vision.bimanual import BimanualTracker

    rig = default_rig()
    tracker = BimanualTracker(rig)
    out = []
    with BimanualSource(sequence=sequence, frames=frames, seed=seed, rig=rig) as source:
        for frame in source:
            out.append((tracker.observe(frame.without_truth()), frame.truth))
    return out


def test_pair_scores_count_swaps_only_against_the_other_hands_truth() -> None:
    from handbridge.evaluation import HandScore
    from handbridge.evaluation_pair import PairHandScore, hidden_tips
    from handbridge.hand import HandModel

    frames = _tracked("wave_and_pinch", 4)
    right = HandModel.default(side="right")
    honest, swapped, alone = PairHandScore(right), PairHandScore(right), HandScore(right)
    for obs, truth in frames:
        own, other = truth.hands[1], truth.hands[0]  # type: ignore[attr-defined]
        hand = obs.hands[1]  # type: ignore[attr-defined]
        honest.add(hand, own, other, hidden_tips(truth, 1))
        swapped.add(hand, other, own, hidden_tips(truth, 0))
        alone.add(hand, own)
    got = honest.metrics()
    # the per-hand figures are the one-hand scorer's, unchanged
    assert {k: got[k] for k in alone.metrics()} == alone.metrics()
    assert got["tip_median_mm"] is not None and got["tip_median_mm"] < 10.0
    assert got["swaps"] == 0
    # scored against the left hand's truth, every frame with the right hand is a swap
    found = sum(bool(o.hands[1].has_hand) for o, _ in frames)  # type: ignore[attr-defined]
    assert found >= 3 and swapped.metrics()["swaps"] == found


def test_hidden_tips_come_from_the_renderers_other_hand_flags() -> None:
    from handbridge.evaluation_pair import hidden_tips
    from handbridge.render.bimanual import BimanualTruth

    hidden = np.zeros((2, 21), bool)
    hidden[1, 8] = True  # the right hand's index tip, in the left image
    other = np.zeros((2, 21), bool)
    other[1, 20] = True  # its little tip, in the right image
    truth = BimanualTruth(0, (None, None), hidden_by_other_left=hidden, hidden_by_other_right=other)  # type: ignore[arg-type]
    assert hidden_tips(truth, 1).tolist() == [False, True, False, False, True]
    assert not hidden_tips(truth, 0).any()
    assert not hidden_tips(BimanualTruth(0, (None, None)), 1).any()  # type: ignore[arg-type]


def test_eval_two_hands_prints_per_hand_rows(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["eval", "--hands", "2", "--sequences", "crossing", "--method", "dtw"]
    # 8 frames: the crossing render starts with the hands crossed, and a hand is
    # reported once its side test has put it in its slot
    assert main([*argv, "--frames", "8", "--detector", "none", "--json", "--alone"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["sequences"]
    assert out["hands"] == 2 and [r["hand"] for r in rows] == ["left", "right"]
    for r in rows:
        assert r["sequence"] == "crossing" and r["frames"] == 8
        assert r["tip_median_mm"] is not None and r["tip_p90_mm"] >= r["tip_median_mm"]
        assert r["hidden_flagged"] + r["hidden_wrong"] <= r["tips_hidden"]
        assert isinstance(r["swaps"], int) and "joint_deg_median" in r
        # the same hand rendered alone (--alone), tracked by a one-hand tracker
        assert r["alone_tip_median_mm"] is not None and r["alone_tip_median_mm"] < 10.0
        assert r["tip_ratio"] == pytest.approx(r["tip_median_mm"] / r["alone_tip_median_mm"])
    assert main([*argv, "--frames", "2", "--detector", "none"]) == 0
    text = capsys.readouterr().out
    assert "swaps" in text and "crossing  left" in text and "crossing right" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--hands", "3"], "--hands 3 not supported; valid: 1, 2"),
        (["--hands", "2", "--sequences", "waving"], "unknown bimanual sequence 'waving'"),
        (["--hands", "2", "--sequences", "crossing", "--frames", "0"], "--frames must be >= 1"),
        (["--alone", "--sequences", "waving"], "--alone compares each of two hands"),
    ],
)
def test_eval_two_hands_bad_input(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval", *argv, "--detector", "none"]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
