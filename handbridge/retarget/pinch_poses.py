"""Exact synthetic pinches made with the human hand model, for tests and benchmarks.

`pinch_posture` finds joint angles of `HandModel.default` (inside its limits) that put the
thumb tip and one finger's tip ``gap`` apart (12 mm: the pads touching) with the other
fingers relaxed; `pinch_approach` interpolates the angles from the open hand to it, so
the tips close smoothly from ~10 cm to the pinch and stay there. Units: m, rad.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from handbridge.hand.joints import FINGERS, JOINT_NAMES, TIP_INDICES
from handbridge.hand.model import HandModel

PAD_GAP = 0.012
"""[m] human tip keypoint distance with the pads touching."""


def pinch_posture(finger: str, gap: float = PAD_GAP, model: HandModel | None = None) -> np.ndarray:
    """(20,) [rad] hand angles with the thumb and ``finger`` tips ``gap`` [m] apart."""
    hand = model or HandModel.default()
    tip = TIP_INDICES[FINGERS.index(finger)]
    names = [n for n in JOINT_NAMES if n.startswith(("thumb_", f"{finger}_"))]
    idx = [JOINT_NAMES.index(n) for n in names]
    bounds = [hand.joint_limits(n) for n in names]
    start = np.array([0.5 * (lo + hi) for lo, hi in bounds])

    def cost(x: np.ndarray) -> float:
        a = np.zeros(20)
        a[idx] = x
        kp = hand.forward_hand(a)
        d = float(np.linalg.norm(kp[4] - kp[tip]))
        return (d - gap) ** 2 + 1e-4 * float(np.sum((x - start) ** 2))

    res = minimize(cost, start, bounds=bounds, method="L-BFGS-B")
    angles = np.zeros(20)
    angles[idx] = res.x
    return angles


def pinch_approach(
    finger: str, frames: int = 30, hold: int = 10, model: HandModel | None = None
) -> np.ndarray:
    """(frames + hold, 21, 3) [m] hand-frame keypoints closing from the open hand to the
    pinch of thumb and ``finger`` (smoothstep in joint angles), then held."""
    hand = model or HandModel.default()
    target = pinch_posture(finger, model=hand)
    s = np.linspace(0.0, 1.0, frames)
    s = s * s * (3 - 2 * s)
    angles = np.vstack([np.outer(s, target), np.repeat(target[None], hold, axis=0)])
    return np.array([hand.forward_hand(a) for a in angles])


__all__ = ["PAD_GAP", "pinch_approach", "pinch_posture"]
