"""Per-sequence statistics of retargeting results (for the CLI, benchmarks and reports)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from handbridge.retarget.command import FLAGS, RobotCommand


def stack_commands(commands: Sequence[RobotCommand]) -> dict[str, np.ndarray]:
    """Arrays over frames: ``q (N, n)`` [rad], ``tip_errors (N, k)`` [m], ``min_distance``,
    ``penetration`` [m], ``time`` [s], ``success``, ``held``, ``index`` (N,), and one
    boolean array per flag, ``flag_<name> (N,)``."""
    if not commands:
        return {}
    out: dict[str, np.ndarray] = {
        "q": np.array([c.q for c in commands]),
        "tip_errors": np.array([c.tip_errors for c in commands]),
        "min_distance": np.array([c.min_distance for c in commands]),
        "penetration": np.array([c.penetration for c in commands]),
        "time": np.array([c.time for c in commands]),
        "success": np.array([c.success for c in commands]),
        "held": np.array([c.held for c in commands]),
        "index": np.array([c.index for c in commands]),
    }
    for flag in FLAGS:
        out[f"flag_{flag}"] = np.array([flag in c.flags for c in commands])
    return out


def summarize(
    commands: Sequence[RobotCommand],
    limits: np.ndarray,
    penetration_tolerance: float = 0.001,
    fingers: Sequence[str] = (),
) -> dict[str, Any]:
    """JSON-able summary: medians and p95s of time [ms] and tip error [mm] (valid frames),
    per-finger tip error medians, frames outside the joint limits ``limits (n, 2)``,
    frames penetrating deeper than the tolerance, flag counts."""
    arr = stack_commands(commands)
    if not arr:
        return {"frames": 0}
    valid = ~arr["held"]
    err = arr["tip_errors"][valid] * 1e3
    t = arr["time"] * 1e3
    q = arr["q"]
    outside = np.any((q < limits[:, 0]) | (q > limits[:, 1]), axis=1)
    pen = arr["penetration"]

    def stats(x: np.ndarray) -> dict[str, float]:
        x = x[np.isfinite(x)]
        if x.size == 0:
            return {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
        return {
            "median": round(float(np.median(x)), 4),
            "p95": round(float(np.percentile(x, 95)), 4),
            "max": round(float(np.max(x)), 4),
        }

    per_finger = {}
    if err.size and fingers:
        per_finger = {f: round(float(np.median(err[:, i])), 3) for i, f in enumerate(fingers)}
    return {
        "frames": len(commands),
        "time_ms": stats(t),
        "tip_error_mm": stats(err.reshape(-1)),
        "tip_error_mm_per_finger_median": per_finger,
        "limit_violations": int(outside.sum()),
        "penetration_frames": int((pen > penetration_tolerance).sum()),
        "max_penetration_mm": round(float(pen.max() * 1e3), 4),
        "min_guarded_distance_mm": round(float(arr["min_distance"].min() * 1e3), 4),
        "success_frames": int(arr["success"].sum()),
        "flags": {f: int(arr[f"flag_{f}"].sum()) for f in FLAGS},
    }


__all__ = ["stack_commands", "summarize"]
