"""Crossed neighbouring fingers of a fitted hand: tips lying across each other along
the palm's width, in the other order than their knuckles (`crossed_pairs`); the outline
fits either way (ring and little around a held cylinder), so neither tip is seen, unless
one of the two forms the outline in both views (`crossed_winners`). Units: metres.
"""

from __future__ import annotations

import numpy as np


def crossed_winners(
    kp: np.ndarray, wrist: np.ndarray, tol: float, counts: np.ndarray, shown: np.ndarray
) -> np.ndarray:
    """(5,) bool: the crossed fingers (`crossed_pairs`) whose tip the images show
    (``shown`` (5,) bool, `SilhouetteFitter.tip_evidence`) with more than twice the
    outline points ``counts`` (5,) (the fewer of the two views') of every neighbour it
    crosses."""
    win = np.zeros(5, bool)
    lose = np.zeros(5, bool)
    for i, j in crossed_pairs(kp, wrist, tol):
        for a, b in ((i, j), (j, i)):
            if shown[a] and counts[a] > 2 * counts[b]:
                win[a] = True
            else:
                lose[a] = True
    return win & ~lose


def crossed_pairs(kp: np.ndarray, wrist: np.ndarray, tol: float) -> list[tuple[int, int]]:
    """The pairs (f, f + 1) of neighbouring fingers (FINGERS order, index..little) of
    keypoints ``kp`` (21, 3) [m] whose tips lie across each other by more than ``tol``
    [m] along the palm's width (hand frame y of ``wrist`` (4, 4)): in the other order
    than their knuckles."""
    kh = (kp - wrist[:3, 3]) @ wrist[:3, :3]
    mcp = kh[[5, 9, 13, 17], 1]
    tip = kh[[8, 12, 16, 20], 1]
    out = []
    for f in range(3):
        s = np.sign(mcp[f] - mcp[f + 1])
        if s * (tip[f] - tip[f + 1]) < -tol:
            out.append((f + 1, f + 2))
    return out


def crossed_fingers(kp: np.ndarray, wrist: np.ndarray, tol: float) -> np.ndarray:
    """(5,) bool: the fingers (index..little; the thumb never) of keypoints ``kp``
    (21, 3) [m] in a pair of `crossed_pairs` (tips across each other by more than
    ``tol`` [m] along the palm's width of ``wrist`` (4, 4))."""
    out = np.zeros(5, bool)
    for i, j in crossed_pairs(kp, wrist, tol):
        out[i] = out[j] = True
    return out


__all__ = ["crossed_fingers", "crossed_pairs", "crossed_winners"]
