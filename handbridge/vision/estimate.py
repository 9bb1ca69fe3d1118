"""The 3D hand estimate of a frame: the palm pose from the named tips and the palm's
contour (`PalmSolver`), the tips and palm filtered in 3D (`HandFilter`), and the frozen
per-frame result they produce (`HandEstimate`), which the model fit may then refine.

Units: metres (left camera frame), seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from handbridge.errors import HandbridgeError
from handbridge.hand import JOINT_NAMES, TIP_INDICES, HandModel
from handbridge.vision.filters import PointFilter, frame_from_points, frame_points
from handbridge.vision.palm import CoarseFrame, PalmEstimate, estimate_palm, knuckle_direction
from handbridge.vision.tracker_config import TrackerConfig


@dataclass(frozen=True)
class HandEstimate:
    """One frame's hand in 3D (before the views' 2D data join it in a
    `HandObservation`).

    Attributes:
        tips: (5, 3) [m] fingertips, FINGERS order (filtered, predicted or fitted).
        seen: (5,) bool measured (or fitted) this frame.
        confidence: (5,) in [0, 1] per tip.
        palm_pose: (4, 4) hand_to_left-camera (NaN: no palm).
        palm_confidence: in [0, 1].
        flags: names from `FLAGS`, in the order they were raised (may repeat).
    """

    tips: np.ndarray
    seen: np.ndarray
    confidence: np.ndarray
    palm_pose: np.ndarray
    palm_confidence: float
    flags: tuple[str, ...]

    def flagged(self, name: str) -> HandEstimate:
        """This estimate with ``name`` raised (appended)."""
        return replace(self, flags=(*self.flags, name))

    def unflagged(self, name: str) -> HandEstimate:
        """This estimate with the first ``name`` cleared (unchanged when not raised)."""
        if name not in self.flags:
            return self
        i = self.flags.index(name)
        return replace(self, flags=self.flags[:i] + self.flags[i + 1 :])


class PalmSolver:
    """The palm pose of a frame from its named tips and the palm's 3D rim.

    Args:
        model: the tracked hand's model.
        config: the tracker's settings (``palm``, ``palm_refine``).
    """

    def __init__(self, model: HandModel, config: TrackerConfig) -> None:
        self.model = model
        self.config = config
        kp = model.forward(model.neutral_pose())  # hand frame (identity wrist)
        self._base_hand = np.asarray(model.base_positions, dtype=np.float64)  # (5, 3)
        self._reach = np.linalg.norm(kp[list(TIP_INDICES)] - self._base_hand, axis=1)
        self._flex_idx = np.array(
            [
                JOINT_NAMES.index(f"{f}_{j}")
                for f in ("index", "middle", "ring", "little")
                for j in ("mcp_flex", "pip")
            ]
        )
        self._tip_line = knuckle_direction(kp[list(TIP_INDICES)], np.ones(5, bool))

    def solve(
        self, tips: np.ndarray, known: np.ndarray, rim: np.ndarray, previous: np.ndarray | None
    ) -> PalmEstimate:
        """The palm from ``tips`` (5, 3) [m] (``known`` (5,) bool), the palm rim (N, 3)
        [m] and the last palm pose ``previous``; with ``palm_refine`` and flexed fingers
        again with the tip-line tilt of its own IK pose."""
        cfg = self.config
        hand_length = self.model.hand_length
        palm = estimate_palm(tips, known, rim, hand_length, previous, cfg.palm, self._tip_line)
        if palm.valid and cfg.palm_refine and known[1:].all():
            # the tip line's tilt depends on the flexion: re-estimate it from the IK of
            # this first palm pose, then the palm again
            palm = self._refine(palm, tips, known, rim, previous)
        return palm

    def from_coarse(self, coarse: CoarseFrame) -> PalmEstimate:
        """A palm from the coarse hand frame (confidence 0.2: unreliable)."""
        pose = np.eye(4)
        pose[:3, :3] = coarse.rotation
        pose[:3, 3] = coarse.centre - coarse.rotation @ (
            np.asarray(self.config.palm.contour_centroid) * self.model.hand_length
        )
        return PalmEstimate(pose, 0.2, True)

    def _refine(
        self,
        palm: PalmEstimate,
        tips: np.ndarray,
        known: np.ndarray,
        rim: np.ndarray,
        previous: np.ndarray | None,
    ) -> PalmEstimate:
        """The palm again, with the tip-line tilt of its own IK pose (flexed fingers)."""
        cfg = self.config
        try:
            ik = self.model.inverse(tips, palm.pose)
        except HandbridgeError:
            return palm
        if float(np.mean(ik.angles[self._flex_idx])) < cfg.palm_refine_flexion:
            return palm  # an open hand: the neutral tip line holds
        kp = self.model.forward_hand(ik.angles)
        line = knuckle_direction(kp[list(TIP_INDICES)], np.ones(5, bool))
        again = estimate_palm(tips, known, rim, self.model.hand_length, previous, cfg.palm, line)
        return again if again.valid else palm

    def reachable(self, tips: np.ndarray, palm_pose: np.ndarray) -> np.ndarray:
        """(5,) bool: each tip within its finger's reach of its base (plausibility)."""
        base = palm_pose[:3, :3] @ self._base_hand.T + palm_pose[:3, 3:4]  # (3, 5)
        d = np.linalg.norm(tips - base.T, axis=1)
        return np.nan_to_num(d, nan=np.inf) <= 1.35 * self._reach  # gross errors only


class HandFilter:
    """Constant-velocity Kalman filters of the five tips and of the palm frame (three
    points), and the last palm pose they gave (the next palm estimate's prior).

    Args:
        config: the tracker's settings (``filters``, ``filter_tips``, ``hand_length``).
    """

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        self.tips = PointFilter(5, config.filters)
        self.palm = PointFilter(3, config.filters)
        self.palm_prev: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the tracks of tips and palm."""
        self.tips.reset()
        self.palm.reset()
        self.palm_prev = None

    def predict(self, t: float) -> None:
        """Predict both filters to ``t`` [s] (a frame without a measurement)."""
        self.tips.predict(t)
        self.palm.predict(t)

    def update(
        self,
        tips: np.ndarray,
        seen: np.ndarray,
        palm: PalmEstimate,
        t: float,
        flags: tuple[str, ...],
    ) -> HandEstimate:
        """The filtered estimate of a frame's measured ``tips`` (5, 3) [m] (``seen``)
        and ``palm`` at ``t`` [s] (the tip filter was predicted to ``t`` by the
        identification); ``flags`` so far, "predicted" and "palm_unreliable" raised
        here as they apply."""
        cfg = self.config
        conf = np.where(seen, 1.0, 0.0)
        if cfg.filter_tips:
            accepted = self.tips.update(tips, seen)
            out = self.tips.x.copy()
            conf = np.where(accepted, 1.0, np.where(self.tips.initialised, 0.3, 0.0))
            seen = accepted
        else:
            out = tips.copy()
        if not seen.all():
            flags = (*flags, "predicted")
        length = 0.5 * cfg.hand_length
        self.palm.predict(t)
        if palm.valid and palm.confidence < 0.5 and self.palm.initialised.all():
            # a coarse palm does not overwrite a filtered measured one: predict instead
            palm = PalmEstimate(palm.pose, 0.0, False)
        if palm.valid:
            pts = frame_points(palm.pose, length)
            if cfg.filter_tips:
                acc = self.palm.update(pts, np.ones(3, bool))
                if acc.all():
                    pose = frame_from_points(self.palm.x)
                else:
                    pose = palm.pose
                    self.palm.reset()
                    self.palm.time = t
                    self.palm.update(pts, np.ones(3, bool))
            else:
                pose = palm.pose
            self.palm_prev = pose
            return HandEstimate(out, seen, conf, pose, float(palm.confidence), flags)
        if "palm_unreliable" not in flags:
            flags = (*flags, "palm_unreliable")
        if self.palm.initialised.all():
            pose = frame_from_points(self.palm.x)
            self.palm_prev = pose
            return HandEstimate(out, seen, conf, pose, 0.0, flags)
        return HandEstimate(out, seen, conf, np.full((4, 4), np.nan), 0.0, flags)


__all__ = ["HandEstimate", "HandFilter", "PalmSolver"]
