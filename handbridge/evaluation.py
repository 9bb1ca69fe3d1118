"""Scoring the tracker against the renderer's ground truth (the thesis's chapter 6).

`evaluate_sequence` renders one synthetic sequence (`handbridge.render`), tracks it with
`handbridge.vision.HandTracker` (which never sees the ground truth) and returns the
chapter-6 metrics; `evaluate_skin` scores the skin segmentation; `format_table` prints
the rows. `handbridge eval` and `handbridge.vision.report` use them. This module may
import the renderer; the vision package may not.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from handbridge.hand.joints import TIP_INDICES
from handbridge.hand.stage import solve_pose


def rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle [deg] of the rotation between two (3, 3) rotations."""
    r = a.T @ b
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def percentile(a: Any, p: float, scale: float = 1.0) -> float | None:
    """The ``p`` th percentile of ``a`` times ``scale``; None for no values."""
    a = np.asarray(a, dtype=float)
    return float(np.percentile(a, p) * scale) if a.size else None


class HandScore:
    """The chapter-6 scores of one hand, accumulated frame by frame.

    `add` scores one observation of the hand against its `GroundTruth`; `metrics` gives
    the tip, palm and joint figures of `evaluate_sequence` (without ``sequence``,
    ``method``, ``frames`` and the times). One instance per hand: the two-hand
    evaluation (`handbridge.evaluation_pair`) keeps one for each.

    Args:
        model: the hand's `HandModel` (the IK that scores the joint angles).
        samples: when given, receives one (5, 3) array per frame: each measured tip's
            error [m] (left camera frame), NaN where the tip was not measured.
    """

    def __init__(self, model: Any, samples: list[np.ndarray] | None = None) -> None:
        self.model = model
        self.samples = samples
        self.reported_tips = 0
        self.sources: dict[str, int] = {}
        self.det_err: list[np.ndarray] = []
        self.tip_err: list[np.ndarray] = []
        self.pred_err: list[np.ndarray] = []  # tips reported as predictions (not seen)
        self.lost_tips = 0
        self.visible_tips = 0
        self.palm_err: list[float] = []
        self.pos_err: list[float] = []
        self.joint_err: list[np.ndarray] = []
        self.lost_frames = 0
        self.palm_unreliable = 0
        self._prev: Any = None

    def add(self, obs: Any, truth: Any) -> None:
        """Score one frame: ``obs`` a `HandObservation`, ``truth`` its `GroundTruth`."""
        from handbridge.vision.observation import MEASURED_SOURCES

        tips = list(TIP_INDICES)
        vis = truth.visible_left[tips] & truth.visible_right[tips]
        self.visible_tips += int(vis.sum())
        if self.samples is not None:
            measured = obs.has_hand & obs.tips_seen
            self.samples.append(np.where(measured[:, None], obs.tips - truth.tips_left, np.nan))
        if not obs.has_hand:
            self.lost_frames += 1
            self.lost_tips += int(vis.sum())
            return
        gt_tips = truth.tips_left
        seen = obs.tips_seen
        self.lost_tips += int((vis & ~seen).sum())
        reported = np.array([x in MEASURED_SOURCES for x in obs.tips_source])
        self.reported_tips += int((vis & reported).sum())
        for x in obs.tips_source:
            self.sources[x] = self.sources.get(x, 0) + 1
        by_det = np.array([x == "detector" for x in obs.tips_source])
        if by_det.any():
            self.det_err.append(obs.tips[by_det] - gt_tips[by_det])
        if seen.any():
            self.tip_err.append(obs.tips[seen] - gt_tips[seen])
        pred = ~seen & ~by_det & np.isfinite(obs.tips).all(axis=1)
        if pred.any():
            self.pred_err.append(obs.tips[pred] - gt_tips[pred])
        gt_pose = truth.wrist_pose_left
        if "palm_unreliable" in obs.flags or obs.palm_confidence < 0.5:
            self.palm_unreliable += 1
        elif np.isfinite(obs.palm_pose).all():
            self.palm_err.append(rotation_error_deg(obs.palm_pose[:3, :3], gt_pose[:3, :3]))
            self.pos_err.append(float(np.linalg.norm(obs.palm_pose[:3, 3] - gt_pose[:3, 3])))
        pose = solve_pose(self.model, obs, self._prev)
        self._prev = pose or self._prev
        if pose is not None and seen.all():
            self.joint_err.append(np.abs(pose.angles - truth.pose.angles))

    def metrics(self) -> dict[str, Any]:
        """The figures so far: tip errors [mm], counts, palm [deg, mm], joints [deg]."""
        q = percentile
        e = np.concatenate(self.tip_err) if self.tip_err else np.zeros((0, 3))
        d = np.linalg.norm(e, axis=1)
        dp = np.linalg.norm(np.concatenate(self.pred_err), axis=1) if self.pred_err else np.zeros(0)
        je = np.concatenate(self.joint_err) if self.joint_err else np.zeros(0)
        dd = np.linalg.norm(np.concatenate(self.det_err), axis=1) if self.det_err else np.zeros(0)
        visible = self.visible_tips
        return {
            "tip_median_mm": q(d, 50, 1e3),
            "tip_p90_mm": q(d, 90, 1e3),
            "tip_x_mm": q(np.abs(e[:, 0]), 50, 1e3),
            "tip_y_mm": q(np.abs(e[:, 1]), 50, 1e3),
            "tip_z_mm": q(np.abs(e[:, 2]), 50, 1e3),
            "tips_measured": len(d),
            "pred_median_mm": q(dp, 50, 1e3),
            "pred_p90_mm": q(dp, 90, 1e3),
            "tips_predicted": len(dp),
            "tips_lost": int(self.lost_tips),
            "tips_visible": int(visible),
            "tips_reported": int(self.reported_tips),
            "reported_pct": 100.0 * self.reported_tips / visible if visible else None,
            "det_median_mm": q(dd, 50, 1e3),
            "tips_detector": len(dd),
            "tip_sources": dict(self.sources),
            "palm_deg_median": q(self.palm_err, 50),
            "palm_pos_mm_median": q(self.pos_err, 50, 1e3),
            "palm_unreliable_frames": int(self.palm_unreliable),
            "joint_deg_median": q(np.degrees(je), 50),
            "all_five_frames": len(self.joint_err),
            "frames_lost": int(self.lost_frames),
        }


def evaluate_sequence(
    sequence: str,
    with_object: bool,
    method: str,
    rig: Any,
    seed: int,
    frames: int,
    background: str = "plain",
    effects: Any = None,
    model_fit: str | None = "replace",
    detector: Any = None,
    samples: list[np.ndarray] | None = None,
) -> dict[str, Any]:
    """Render, track and score one sequence; a dict of the chapter-6 metrics.

    ``model_fit`` ("fill", "palm" or "replace", the default) is the tracker's silhouette
    model fit mode; None turns the fit off. ``detector``: a keypoint detector fused with
    the tracker (`handbridge.vision.detector.make_detector`), or None. ``samples``, when
    given, receives one (5, 3) array per frame: each measured tip's error [m] (left
    camera frame), NaN where the tip was not measured (the plots of
    `handbridge.vision.report`).
    """
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.vision import HandTracker, TrackerConfig

    kw: dict[str, Any] = {}
    if effects is not None:
        kw["effects"] = effects
    cfg = SyntheticConfig(
        sequence=sequence,
        frames=frames,
        with_object=with_object,
        background=background,  # type: ignore[arg-type]
        seed=seed,
        **kw,
    )
    tracker = HandTracker(
        rig,
        TrackerConfig(
            method=method,  # type: ignore[arg-type]
            side=cfg.side,
            hand_length=cfg.hand_length,
            model_fit=model_fit is not None,
            model_fit_mode=model_fit or "replace",  # type: ignore[arg-type]
        ),
        detector=detector,
    )
    score = HandScore(tracker.model, samples)
    times: list[float] = []
    stages: dict[str, list[float]] = {}
    with SyntheticSource(cfg, rig=rig) as src:
        for fr in src:
            obs = tracker.observe(fr.without_truth())
            times.append(obs.timings.get("total", np.nan))
            for k, v in obs.timings.items():
                stages.setdefault(k, []).append(v)
            score.add(obs, fr.truth)
    return {
        "sequence": sequence + ("+object" if with_object else ""),
        "method": method,
        "frames": len(times),
        **score.metrics(),
        "time_ms_median": percentile(times, 50, 1e3),
        "stages_ms_median": {k: float(np.median(v) * 1e3) for k, v in stages.items()},
    }


def evaluate_skin(rig: Any, seed: int, frames: int, skin: Any = None) -> list[dict[str, Any]]:
    """Skin precision/recall on plain, cluttered and illumination-drift renders, of the
    shipped skin model (or ``skin``, a `SkinModel`).

    The tracker runs on each sequence (so its skin model adapts); after each frame its
    current (adapted) model segments the whole left image, scored against the mask.
    ``drift (no adaptation)`` runs the same drift sequence with adaptation off.
    """
    from handbridge.render.effects import SensorEffects
    from handbridge.render.source import SyntheticConfig, SyntheticSource
    from handbridge.vision import HandTracker, TrackerConfig
    from handbridge.vision.skin import precision_recall

    drift = SensorEffects(drift=0.25, white_balance_drift=0.12, drift_period=frames / 15.0 * 2)
    cases = (
        ("plain", "plain", SensorEffects(), True),
        ("clutter", "clutter", SensorEffects(), True),
        ("distractor", "distractor", SensorEffects(), True),
        ("drift + adaptation", "clutter", drift, True),
        ("drift, no adaptation", "clutter", drift, False),
    )
    rows = []
    for k, (name, bg, eff, adapt) in enumerate(cases):
        tones = ("light", "medium", "dark")
        pr = []
        for j, tone in enumerate(tones):
            cfg = SyntheticConfig(
                sequence="waving",
                frames=frames,
                background=bg,  # type: ignore[arg-type]
                effects=eff,
                skin_tone=tone,
                seed=seed + 100 * min(k, 3) + j,  # both drift cases see the same frames
            )
            tracker = HandTracker(rig, TrackerConfig(adapt=adapt), skin=skin)
            with SyntheticSource(cfg, rig=rig) as src:
                for fr in src:
                    tracker.observe(fr.without_truth())
                    seg = tracker.skin[0].segment(fr.left)
                    truth: Any = fr.truth
                    pr.append(precision_recall(seg, np.asarray(truth.mask_left)))
        a = np.array(pr)
        rows.append(
            {
                "condition": name,
                "precision": float(a[:, 0].mean()),
                "recall": float(a[:, 1].mean()),
                "frames": len(a),
                "precision_min": float(a[:, 0].min()),
                "recall_min": float(a[:, 1].min()),
            }
        )
    return rows


def format_cell(v: Any, nd: int = 1) -> str:
    """A table cell: ``-`` for None, floats with ``nd`` decimals."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The evaluation table as fixed-width text."""
    cols = [
        ("sequence", "sequence", 20),
        ("method", "meth", 5),
        ("tip_median_mm", "tip50", 6),
        ("tip_p90_mm", "tip90", 6),
        ("tip_x_mm", "x", 5),
        ("tip_y_mm", "y", 5),
        ("tip_z_mm", "z", 5),
        ("tips_lost", "lost", 5),
        ("tips_visible", "vis", 5),
        ("pred_median_mm", "pred50", 6),
        ("tips_predicted", "npred", 5),
        ("reported_pct", "rep%", 5),
        ("det_median_mm", "det50", 6),
        ("tips_detector", "ndet", 5),
        ("palm_deg_median", "palm°", 6),
        ("palm_pos_mm_median", "wrist", 6),
        ("palm_unreliable_frames", "p?", 3),
        ("joint_deg_median", "joint°", 6),
        ("all_five_frames", "5seen", 5),
        ("frames_lost", "flost", 5),
        ("frames", "n", 4),
        ("time_ms_median", "ms", 6),
    ]
    return format_columns(rows, cols)


def format_columns(rows: list[dict[str, Any]], cols: list[tuple[str, str, int]]) -> str:
    """``rows`` as fixed-width text: ``cols`` are (row key, heading, width); a heading
    line, a rule, one line per row."""
    head = " ".join(f"{h:>{w}}" for _, h, w in cols)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(" ".join(f"{format_cell(r.get(k)):>{w}}" for k, _, w in cols))
    return "\n".join(lines)


__all__ = [
    "HandScore",
    "evaluate_sequence",
    "evaluate_skin",
    "format_cell",
    "format_columns",
    "format_table",
    "percentile",
    "rotation_error_deg",
]
