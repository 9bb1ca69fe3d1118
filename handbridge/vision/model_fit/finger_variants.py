"""The finger search's variants: per finger a grid of free-angle values set into a fit,
and which of them the fit takes.

`SilhouetteFitter._finger_search` builds the batch (`variant_batch`: the fit's vector
once, then each finger's grid values with the other fingers as fitted), evaluates its
costs (`variant_costs.py`) and refines the winners combined (`take_winners`). Angles are
the fit's free angles [rad]; costs are the fit's robust cost (sums of squared residuals).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Grid = list[tuple[np.ndarray, np.ndarray]]
"""Per finger (thumb first): the fit vector's columns it varies and its (G, C) values."""


def finger_grid(lo: np.ndarray, hi: np.ndarray) -> Grid:
    """The variants of each finger within the free angles' limits ``lo``, ``hi`` (15,)
    [rad]: the thumb's three free angles on 5 values each, a finger's two flexions on 3
    each, spread over the middle 80 % of their range."""
    out = []
    for f in range(5):
        cols = np.array([1, 2]) if f else np.array([0, 1, 2])
        a_lo, a_hi = lo[3 * f + cols], hi[3 * f + cols]
        axes = [
            np.linspace(a + 0.1 * (b - a), b - 0.1 * (b - a), 3 if f else 5)
            for a, b in zip(a_lo, a_hi, strict=True)
        ]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(cols))
        out.append((6 + 3 * f + cols, grid))
    return out


def grid_fingers(grid: Grid) -> np.ndarray:
    """(1 + sum G,) which finger each row of the batch varies (-1: the fit itself)."""
    return np.concatenate([np.full(1, -1)] + [np.full(len(g), f) for f, (_, g) in enumerate(grid)])


def variant_batch(x: np.ndarray, grid: Grid, fingers: np.ndarray) -> np.ndarray:
    """(1 + sum G, P) the fit vector ``x`` (P,), then each finger's grid values set in it."""
    xb = np.repeat(x[None], len(fingers), axis=0)
    k = 1
    for cols, values in grid:
        xb[k : k + len(values), cols] = values
        k += len(values)
    return xb


def take_winners(
    x: np.ndarray,
    xb: np.ndarray,
    cost: np.ndarray,
    grid: Grid,
    margin: float,
    outlines: Callable[[np.ndarray], np.ndarray],
) -> np.ndarray | None:
    """The fit vector ``x`` with each finger's cheapest variant of the batch ``xb`` (costs
    ``cost``, row 0 the fit's own) that beats the fit, or None where none does.

    ``outlines(v)`` is the (5, 2) bool of which fingers of the vector ``v`` contour points
    of each view lie nearest. A thumb no contour point of one view belongs to (hidden by
    a held object) moves only to a value that puts it on the outline of both: else the
    inside terms pick it, and they favour hiding it on the palm, off a grasped object. A
    finger no contour point of either view belongs to moves only for a gain over
    ``margin`` of the cost (else the gain is noise).
    """
    x_new = x.copy()
    k = 1
    changed = False
    count: np.ndarray | None = None
    for f, (cols, values) in enumerate(grid):
        j = int(np.argmin(cost[k : k + len(values)]))
        win = bool(cost[k + j] < cost[0])
        small = bool(cost[k + j] >= cost[0] * (1.0 - margin))
        if win and (f == 0 or small):
            count = outlines(x) if count is None else count
            if small and not count[f].any():
                win = False
            elif f == 0 and not count[0].all():
                win = bool(outlines(xb[k + j])[0].all())
        if win:
            x_new[cols] = values[j]
            changed = True
        k += len(values)
    return x_new if changed else None


__all__ = ["Grid", "finger_grid", "grid_fingers", "take_winners", "variant_batch"]
