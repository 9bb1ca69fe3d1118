"""Scoring a pick: did the simulated robot lift the object, how well did it hold it, how
closely did its root follow the mapped human wrist.

`PickScorer` is a pipeline sink (``consume(FrameResult)``). Per frame it reads the
simulation state (object pose, grasp epsilon), the simulation's contacts (penetration
depths, whether the robot touches anything) and the pose that drove the wrist:

- held: the robot touches the object and the object does not touch the table;
- lift: the object's height gain over its start [m]; `object_lift_m` is the largest gain
  kept for at least `hold_time` of consecutive held frames (the smallest gain in the best
  such window); `lifted` is that gain reaching `lift_threshold`;
- epsilon: median over held frames with the object at least 1 cm up;
- wrist error: robot root against the mapped wrist that drove it (position [m], angle
  [rad]), over frames where the robot touches nothing (a contact may push the soft base
  off its target, on purpose); with ground truth, also against the mapped true wrist.

Only bounded buffers: a window of the last `hold_time` of frames, and `StageTimes`-like
ring buffers for the medians. Units: m, rad, s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from handbridge.sim.base import matrix_from_pose7

LIFT_THRESHOLD = 0.05
"""[m] height gain a lift must keep (the issue's 5 cm)."""

HOLD_TIME = 1.0
"""[s] how long the gain must be kept."""

RING = 8192
"""Frames kept per metric for the medians."""


class _Ring:
    def __init__(self) -> None:
        self.data = np.full(RING, np.nan)
        self.count = 0

    def add(self, value: float) -> None:
        self.data[self.count % RING] = value
        self.count += 1

    def values(self) -> np.ndarray:
        v = self.data[: min(self.count, RING)]
        return v[np.isfinite(v)]

    def median(self) -> float:
        v = self.values()
        return float(np.median(v)) if v.size else math.nan

    def p95(self) -> float:
        v = self.values()
        return float(np.percentile(v, 95)) if v.size else math.nan


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    r = a[:3, :3].T @ b[:3, :3]
    return math.acos(max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0)))


@dataclass(frozen=True)
class PickSummary:
    """What `PickScorer.summary` reports (see the module docstring)."""

    lifted: bool
    """The object kept >= 5 cm above its start for >= 1 s while held."""
    object_lift_m: float
    """[m] the largest height gain kept for `HOLD_TIME` while held."""
    grasp_epsilon_median: float
    """Median grasp epsilon while held up (NaN if never)."""
    grasp_epsilon_min: float
    """Smallest epsilon over those frames (NaN if never)."""
    wrist_error_mm: float
    """[mm] median root position error against the mapped driving wrist, out of contact."""
    wrist_error_deg: float
    """[deg] median root angle error, same frames."""
    wrist_error_p95_mm: float
    """[mm] p95 of the position error."""
    wrist_truth_error_mm: float
    """[mm] median root error against the mapped true wrist (NaN without ground truth)."""
    wrist_truth_error_deg: float
    """[deg] the same in angle."""
    max_penetration_mm: dict[str, float]
    """[mm] deepest penetration seen: robot-object, robot-scene (table), object-scene."""
    frames: int
    """Frames scored."""
    held_frames: int
    """Frames with the object held."""

    def as_dict(self) -> dict[str, Any]:
        """A JSON-able dict."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class PickScorer:
    """Scores a pick run (a sink; see the module docstring).

    Args:
        simulation: the `HandSimulation` (floating base, with an object).
        mapper: the `WristMapper` that turns a wrist pose (left camera) into a root target.
        hold_time: [s] how long a lift must be kept.
        lift_threshold: [m] the height gain that counts as lifted.
    """

    def __init__(
        self,
        simulation: Any,
        mapper: Any,
        hold_time: float = HOLD_TIME,
        lift_threshold: float = LIFT_THRESHOLD,
    ) -> None:
        self.simulation = simulation
        self.mapper = mapper
        self.hold_time = float(hold_time)
        self.lift_threshold = float(lift_threshold)
        self._z0: float | None = None
        self._window: deque[tuple[float, float]] = deque()
        self._held_since: float | None = None
        self._best = 0.0
        self._eps = _Ring()
        self._wrist_p = _Ring()
        self._wrist_r = _Ring()
        self._truth_p = _Ring()
        self._truth_r = _Ring()
        self._pen = {"robot_object": 0.0, "robot_scene": 0.0, "object_scene": 0.0}
        self.frames = 0
        self.held_frames = 0

    def consume(self, result: Any) -> None:
        """Score one frame (results without a simulation state are skipped)."""
        state = result.state
        if state is None or state.object_pose.size == 0:
            return
        self.frames += 1
        t = float(state.time)
        pen = self.simulation.penetrations()
        for key in self._pen:
            self._pen[key] = max(self._pen[key], pen[key])
        z = float(state.object_pose[2])
        if self._z0 is None:
            self._z0 = z
        gain = z - self._z0
        held = state.num_contacts > 0 and not self._touches_scene()
        if held:
            self.held_frames += 1
            if self._held_since is None:
                self._held_since = t
                self._window.clear()
            self._window.append((t, gain))
            while len(self._window) > 1 and self._window[1][0] <= t - self.hold_time + 1e-9:
                self._window.popleft()
            if t - self._held_since >= self.hold_time - 1e-9:
                self._best = max(self._best, min(g for _, g in self._window))
            if gain > 0.01:
                self._eps.add(float(state.grasp_epsilon))
        else:
            self._held_since = None
            self._window.clear()
        root = state.base_pose
        if root.size and pen["robot_touching"] == 0.0:
            got = matrix_from_pose7(root)
            pose = result.pose
            if pose is not None:
                want = self.mapper.target(pose.wrist_pose)
                self._wrist_p.add(float(np.linalg.norm(got[:3, 3] - want[:3, 3])))
                self._wrist_r.add(_angle(got, want))
            truth = getattr(result.frame, "truth", None)
            if truth is not None:
                want = self.mapper.target(truth.wrist_pose_left)
                self._truth_p.add(float(np.linalg.norm(got[:3, 3] - want[:3, 3])))
                self._truth_r.add(_angle(got, want))

    def _touches_scene(self) -> bool:
        """Whether the object touches the table or floor (within 1 mm)."""
        sim = self.simulation
        d = sim.data
        n = d.ncon
        if n == 0:
            return False
        geom = d.contact.geom[:n]
        obj = sim.object_geoms[geom]
        robot = sim.robot_geoms[geom]
        scene = obj.any(axis=1) & ~robot.any(axis=1) & ~obj.all(axis=1)
        return bool(np.any(scene & (d.contact.dist[:n] <= 1e-3)))

    def close(self) -> None:
        """Nothing to release."""

    def summary(self) -> PickSummary:
        """The scores so far."""
        eps = self._eps.values()
        deg = 180.0 / math.pi
        return PickSummary(
            lifted=self._best >= self.lift_threshold,
            object_lift_m=self._best,
            grasp_epsilon_median=self._eps.median(),
            grasp_epsilon_min=float(eps.min()) if eps.size else math.nan,
            wrist_error_mm=self._wrist_p.median() * 1e3,
            wrist_error_deg=self._wrist_r.median() * deg,
            wrist_error_p95_mm=self._wrist_p.p95() * 1e3,
            wrist_truth_error_mm=self._truth_p.median() * 1e3,
            wrist_truth_error_deg=self._truth_r.median() * deg,
            max_penetration_mm={k: v * 1e3 for k, v in self._pen.items()},
            frames=self.frames,
            held_frames=self.held_frames,
        )


__all__ = ["HOLD_TIME", "LIFT_THRESHOLD", "PickScorer", "PickSummary"]
