"""Scoring the two-hand tracker against the renderer's ground truth, hand by hand.

`evaluate_pair` renders one bimanual sequence (`handbridge.render.BimanualSource`),
tracks it with `handbridge.vision.bimanual.BimanualTracker` (which never sees the ground
truth) and scores each hand with the one-hand `handbridge.evaluation.HandScore` against
that hand's `GroundTruth`, plus what only two hands have:

- a **swap**: a hand reported whose palm lies nearer the OTHER hand's true wrist than its
  own and more than `SWAP_DISTANCE` from its own (its track jumped to the other hand);
- a **hidden tip**: a fingertip the other hand hides in at least one camera (the
  renderer's ``hidden_by_other_*``); **flagged** when the tracker did not report it seen,
  **wrong** when reported seen more than `WRONG_DISTANCE` from its true place and nearer
  a tip of the other hand (measured on the wrong hand).

`format_pair_table` prints the rows; ``handbridge eval --hands 2`` uses both. Units: mm,
degrees, ms in the rows.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np

from handbridge.evaluation import HandScore, format_columns, percentile
from handbridge.hand.joints import HAND_SIDES, TIP_INDICES

SWAP_DISTANCE: Final = 0.05
"""[m] a reported palm this far from its own hand's true wrist, and nearer the other
hand's, counts as a swap."""
WRONG_DISTANCE: Final = 0.02
"""[m] a hidden tip reported seen this far from its true place, and nearer the other
hand's tips, counts as measured on the wrong hand."""


class PairHandScore:
    """One hand's scores in a two-hand sequence: the one-hand `HandScore` and the swaps
    and hidden tips (see the module docstring)."""

    def __init__(self, model: Any) -> None:
        self.score = HandScore(model)
        self.swaps = 0
        self.hidden = 0
        self.hidden_flagged = 0
        self.hidden_wrong = 0

    def add(self, obs: Any, own: Any, other: Any, hidden: np.ndarray) -> None:
        """Score one frame.

        Args:
            obs: this hand's `HandObservation`.
            own: this hand's `GroundTruth`; other: the other hand's.
            hidden: (5,) bool, the tips the other hand hides in at least one camera.
        """
        self.score.add(obs, own)
        self.hidden += int(hidden.sum())
        if not obs.has_hand:
            self.hidden_flagged += int(hidden.sum())
            return
        palm = np.asarray(obs.palm_pose)[:3, 3]
        if np.isfinite(palm).all():
            d_own = float(np.linalg.norm(palm - own.wrist_pose_left[:3, 3]))
            d_other = float(np.linalg.norm(palm - other.wrist_pose_left[:3, 3]))
            self.swaps += int(d_other < d_own and d_own > SWAP_DISTANCE)
        seen = np.asarray(obs.tips_seen, dtype=bool)
        tips = np.asarray(obs.tips, dtype=float)  # (5, 3)
        err = np.linalg.norm(tips - own.tips_left, axis=1)  # (5,)
        to_other = np.linalg.norm(tips[:, None, :] - other.tips_left[None], axis=2).min(axis=1)
        self.hidden_flagged += int((hidden & ~seen).sum())
        wrong = hidden & seen & (err > WRONG_DISTANCE) & (to_other < err)
        self.hidden_wrong += int(wrong.sum())

    def metrics(self) -> dict[str, Any]:
        """`HandScore.metrics` and ``swaps``, ``tips_hidden``, ``hidden_flagged``,
        ``hidden_wrong``."""
        return {
            **self.score.metrics(),
            "swaps": self.swaps,
            "tips_hidden": self.hidden,
            "hidden_flagged": self.hidden_flagged,
            "hidden_wrong": self.hidden_wrong,
        }


def hidden_tips(truth: Any, hand: int) -> np.ndarray:
    """(5,) bool: the tips of ``hand`` the other hand hides in the left or right image
    (a `BimanualTruth`; all False where the renderer did not say)."""
    tips = list(TIP_INDICES)
    out = np.zeros(len(tips), dtype=bool)
    for name in ("hidden_by_other_left", "hidden_by_other_right"):
        value = getattr(truth, name)
        if value is not None:
            out |= np.asarray(value, dtype=bool)[hand, tips]
    return out


def evaluate_pair(
    sequence: str,
    method: str,
    rig: Any,
    seed: int,
    frames: int,
    background: str = "plain",
    model_fit: str | None = "replace",
    detector: Any = None,
    hand_lengths: tuple[float, float] = (0.18, 0.18),
) -> list[dict[str, Any]]:
    """Render, track and score one bimanual sequence; one row per hand (left, right).

    Each row holds the one-hand metrics of `handbridge.evaluation.evaluate_sequence`
    for that hand, ``hand`` (its side), the two-hand counts of `PairHandScore`, and
    ``time_ms_median``: the tracker's time for both hands per stereo pair.

    Raises:
        ConfigError: an unknown bimanual sequence (naming the valid ones), bad frames or
            hand lengths.
    """
    from handbridge.hand import HandModel
    from handbridge.render.bimanual import BimanualConfig as RenderConfig
    from handbridge.render.bimanual import BimanualSource
    from handbridge.vision import TrackerConfig
    from handbridge.vision.bimanual import BimanualConfig, BimanualTracker

    cfg = RenderConfig(
        sequence=sequence,  # type: ignore[arg-type]
        frames=frames,
        background=background,  # type: ignore[arg-type]
        seed=seed,
        hand_lengths=hand_lengths,
    )
    tracker_cfg = TrackerConfig(
        method=method,  # type: ignore[arg-type]
        model_fit=model_fit is not None,
        model_fit_mode=model_fit or "replace",  # type: ignore[arg-type]
    )
    models = tuple(
        HandModel.default(side=s, hand_length=n)
        for s, n in zip(HAND_SIDES, cfg.hand_lengths, strict=True)
    )
    tracker = BimanualTracker(
        rig,
        BimanualConfig(tracker=tracker_cfg),
        models=(models[0], models[1]),
        detector=detector,
    )
    scores = (PairHandScore(models[0]), PairHandScore(models[1]))
    times: list[float] = []
    with BimanualSource(cfg, rig=rig) as source:
        for frame in source:
            truth: Any = frame.truth
            obs = tracker.observe(frame.without_truth())
            times.append(obs.timings.get("total", np.nan))
            for h in (0, 1):
                scores[h].add(
                    obs.hands[h], truth.hands[h], truth.hands[1 - h], hidden_tips(truth, h)
                )
    return [
        {
            "sequence": sequence,
            "hand": side,
            "method": method,
            "frames": len(times),
            **score.metrics(),
            "time_ms_median": percentile(times, 50, 1e3),
        }
        for side, score in zip(HAND_SIDES, scores, strict=True)
    ]


def format_pair_table(rows: list[dict[str, Any]]) -> str:
    """The two-hand evaluation rows as fixed-width text."""

    cols = [
        ("sequence", "sequence", 15),
        ("hand", "hand", 5),
        ("method", "meth", 4),
        ("tip_median_mm", "tip50", 6),
        ("tip_p90_mm", "tip90", 6),
        ("tips_measured", "nmeas", 5),
        ("tips_visible", "vis", 5),
        ("palm_deg_median", "palm°", 6),
        ("palm_pos_mm_median", "wrist", 6),
        ("joint_deg_median", "joint°", 6),
        ("swaps", "swaps", 5),
        ("tips_hidden", "hid", 4),
        ("hidden_flagged", "flag", 4),
        ("hidden_wrong", "wrong", 5),
        ("frames_lost", "flost", 5),
        ("frames", "n", 4),
        ("time_ms_median", "ms", 6),
    ]
    return format_columns(rows, cols)


__all__ = [
    "SWAP_DISTANCE",
    "WRONG_DISTANCE",
    "PairHandScore",
    "evaluate_pair",
    "format_pair_table",
    "hidden_tips",
]
