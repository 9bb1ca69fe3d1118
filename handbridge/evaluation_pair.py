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

`format_pair_table` prints the rows and `write_pair_report` writes them as pages: one
one-hand report per hand (`handbridge.vision.report.write_report`: error densities, error
over time, DTW against ICP) and a page of both; ``handbridge eval --hands 2`` uses them.
Units: mm, degrees, ms in the rows.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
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
    and hidden tips (see the module docstring); ``samples`` as `HandScore`'s."""

    def __init__(self, model: Any, samples: list[np.ndarray] | None = None) -> None:
        self.score = HandScore(model, samples)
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
    alone: bool = False,
    samples: Sequence[list[np.ndarray]] | None = None,
) -> list[dict[str, Any]]:
    """Render, track and score one bimanual sequence; one row per hand (left, right).

    Each row holds the one-hand metrics of `handbridge.evaluation.evaluate_sequence`
    for that hand, ``hand`` (its side), the two-hand counts of `PairHandScore`, and
    ``time_ms_median``: the tracker's time for both hands per stereo pair. With
    ``alone``, also ``alone_tip_median_mm``: the same hand's median tip error when the
    same motion is rendered with that hand alone (``only_hand``) and tracked by a
    one-hand `HandTracker` of its side (same settings), and ``tip_ratio`` (two hands /
    alone).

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
    kept = (None, None) if samples is None else (samples[0], samples[1])
    scores = (PairHandScore(models[0], kept[0]), PairHandScore(models[1], kept[1]))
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
    rows = [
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
    if alone:
        from handbridge.vision import HandTracker

        for h, (side, row) in enumerate(zip(HAND_SIDES, rows, strict=True)):
            single = HandTracker(
                rig, replace(tracker_cfg, side=side), model=models[h], detector=detector
            )
            score = HandScore(models[h])
            with BimanualSource(replace(cfg, only_hand=side), rig=rig) as source:
                for frame in source:
                    score.add(single.observe(frame.without_truth()), frame.truth)
            median = score.metrics()["tip_median_mm"]
            row["alone_tip_median_mm"] = median
            two = row["tip_median_mm"]
            row["tip_ratio"] = None if median is None or two is None else two / median
    return rows


def format_pair_table(rows: list[dict[str, Any]]) -> str:
    """The two-hand evaluation rows as fixed-width text."""

    cols = [
        ("sequence", "sequence", 15),
        ("hand", "hand", 5),
        ("method", "meth", 4),
        ("tip_median_mm", "tip50", 6),
        ("tip_p90_mm", "tip90", 6),
        ("alone_tip_median_mm", "alone", 6),
        ("tip_ratio", "ratio", 5),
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


PAIR_COLUMNS: Final[tuple[tuple[str, str, str], ...]] = (
    ("sequence", "sequence", "{}"),
    ("hand", "hand", "{}"),
    ("method", "method", "{}"),
    ("frames", "frames", "{}"),
    ("tip_median_mm", "tip median [mm]", "{:.2f}"),
    ("tip_p90_mm", "tip p90 [mm]", "{:.2f}"),
    ("alone_tip_median_mm", "alone [mm]", "{:.2f}"),
    ("tip_ratio", "ratio", "{:.2f}"),
    ("tips_measured", "tips measured", "{}"),
    ("swaps", "swaps", "{}"),
    ("tips_hidden", "tips hidden", "{}"),
    ("hidden_flagged", "flagged", "{}"),
    ("hidden_wrong", "wrong hand", "{}"),
    ("frames_lost", "frames lost", "{}"),
    ("time_ms_median", "time [ms]", "{:.1f}"),
)
"""The columns of the two-hand page of `write_pair_report` (key, title, format)."""


def write_pair_report(
    out_dir: str | Path,
    rows: Sequence[Mapping[str, Any]],
    errors: Mapping[str, Mapping[tuple[str, str], np.ndarray]],
    table_text: str = "",
) -> Path:
    """The report of a two-hand evaluation: in ``out_dir``/left and ``out_dir``/right
    each hand's one-hand report (its rows and its (T, 5, 3) tip errors [m] per
    (sequence, method) in ``errors[side]``: the plots of
    `handbridge.vision.report.PLOTS` and an ``index.html``), and ``out_dir``/index.html
    with the rows of both hands (swaps, hidden tips), links to each hand's page and its
    plots. Returns the path of the two-hand page.

    Raises:
        ConfigError: matplotlib missing (names the extra), nothing evaluated.
    """
    from handbridge.vision.report import PLOTS, html_table, report_dir, write_page, write_report

    out = report_dir(out_dir, rows)
    sections = []
    for side in HAND_SIDES:
        mine = [r for r in rows if r.get("hand") == side]
        if not mine:
            continue
        text = format_pair_table([dict(r) for r in mine])
        write_report(out / side, mine, errors.get(side, {}), text)
        images = "".join(
            f'<a href="{side}/{name}"><img src="{side}/{name}" alt="{side} hand: {name}"></a>'
            for name in PLOTS
        )
        sections.append(
            f'<h2>{side} hand</h2><p><a href="{side}/index.html">the {side} hand\'s '
            f"page</a> (its table and plots, as the one-hand report)</p>{images}"
        )

    return write_page(
        out,
        "handbridge evaluation, two hands",
        "handbridge evaluation, two hands",
        "img{width:24%;margin:0.3%}",
        "Bimanual renders with exact ground truth per hand (hand 0 the user's left). Per hand:\n"
        "errors of the tips the tracker reports as measured (left camera frame); "
        "swaps: frames whose\n"
        "palm lay nearer the other hand's wrist; tips hidden: by the other hand, "
        "flagged: of those\n"
        "not reported seen, wrong hand: reported on the other hand. Units: mm, ms per stereo pair\n"
        "for both hands (medians).",
        html_table(PAIR_COLUMNS, rows) + "\n" + "".join(sections),
        table_text,
    )


__all__ = [
    "PAIR_COLUMNS",
    "SWAP_DISTANCE",
    "WRONG_DISTANCE",
    "PairHandScore",
    "evaluate_pair",
    "format_pair_table",
    "hidden_tips",
    "write_pair_report",
]
