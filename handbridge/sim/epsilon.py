"""The epsilon quality by an expanding polytope: the inner radius of a wrench set's convex
hull about the origin, without the full hull.

A 6-D hull of k contacts' 8k edge wrenches has thousands of facets, but epsilon (see
`quality`) needs only the facets near the origin. An expanding polytope (EPA, as used for
penetration depths) grows a polytope Q from a simplex of wrenches, always pushing out its
facet nearest the origin with the wrench farthest along that facet's normal, until that
facet supports the whole set. Q lies inside the hull, so its nearest facet bounds epsilon
from below; the support along the facet's normal bounds it from above; when the two meet
(within `EPA_TOLERANCE` of the wrench scale) the facet is the hull's nearest and its
offset is the exact epsilon, after tens of added wrenches and a few hundred (5 contacts)
to a few thousand (20 contacts all round a sphere) facets. `quality.wrench_space_quality`
uses it when the volume is not asked for and falls back to the full hull on numerical
trouble (`_EPA_FAILED`).

Units: those of the wrenches (unit normal force, torques over a length).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import SimulationError
from handbridge.jit import njit

EPA_TOLERANCE = 1e-11
"""Relative gap (to the largest wrench coordinate) at which the expanding polytope stops:
its lower and upper bounds on epsilon then differ by at most this times the wrench scale."""

FLAT_TOLERANCE = 1e-10
"""Relative thickness (to the largest wrench coordinate) below which a wrench set counts as
flat (not spanning 6-D): no force closure."""

_EPA_MAX_POINTS = 4095
"""Ridge keys pack five 12-bit wrench indices into an int64: larger sets use the hull."""

_EPA_OK, _EPA_FLAT, _EPA_FAILED, _EPA_BELOW = 0, 1, 2, 3
_FIBONACCI = -7046029254386353131  # 2**64 / golden ratio, as a wrapping int64


@njit
def _dot_rows(a: np.ndarray, i: int, b: np.ndarray, j: int) -> float:
    """Dot product of the rows a[i] and b[j] of two (., 6) arrays (indices, not row views:
    views cost reference counting in the hot loops)."""
    s = 0.0
    for k in range(6):
        s += a[i, k] * b[j, k]
    return s


@njit
def _grown(a: np.ndarray, size: int) -> np.ndarray:
    """A copy of ``a`` with room for ``size`` rows (the new rows uninitialised)."""
    out = np.empty((size, *a.shape[1:]), a.dtype)
    out[: len(a)] = a
    return out


@njit
def _orthogonalise(v: np.ndarray, basis: np.ndarray, n: int) -> float:
    """Remove from the 6-vector ``v``, in place, its parts along the first ``n``
    orthonormal rows of ``basis`` (Gram-Schmidt, done twice for round-off); its norm."""
    for _ in range(2):
        for j in range(n):
            d = 0.0
            for k in range(6):
                d += v[k] * basis[j, k]
            for k in range(6):
                v[k] -= d * basis[j, k]
    r = 0.0
    for k in range(6):
        r += v[k] * v[k]
    return float(np.sqrt(r))


@njit
def _plane_through(
    w: np.ndarray, fv: np.ndarray, t: int, interior: np.ndarray, fn: np.ndarray
) -> tuple[float, float]:
    """Fit facet t's hyperplane to its six wrenches ``w[fv[t]]``.

    Gram-Schmidt (twice, for orthogonality) on the edges from the first vertex; the normal
    is what is left of (vertex - interior) after removing the facet's span, so it points
    away from ``interior``. Writes the unit normal into ``fn[t]`` and returns (offset,
    smallest Gram-Schmidt residual); the residual is ~0 for a flat (rank < 5) facet.
    """
    basis = np.empty((5, 6))
    v = np.empty(6)
    i0 = fv[t, 0]
    smallest = np.inf
    for i in range(6):
        for k in range(6):
            v[k] = w[fv[t, i + 1], k] - w[i0, k] if i < 5 else w[i0, k] - interior[k]
        r = _orthogonalise(v, basis, i)
        smallest = min(smallest, r)
        if r == 0.0:
            return 0.0, 0.0
        for k in range(6):
            if i < 5:
                basis[i, k] = v[k] / r
            else:
                fn[t, k] = v[k] / r
    b = 0.0
    for i in range(6):
        b += _dot_rows(fn, t, w, fv[t, i])
    return b / 6.0, smallest


@njit
def _heap_push(hb: np.ndarray, hf: np.ndarray, n: int, b: float, f: int) -> int:
    """Push (offset b, facet f) on the binary min-heap (hb, hf) of size n; the new size."""
    i = n
    hb[i], hf[i] = b, f
    while i > 0:
        parent = (i - 1) // 2
        if hb[parent] <= hb[i]:
            break
        hb[i], hb[parent] = hb[parent], hb[i]
        hf[i], hf[parent] = hf[parent], hf[i]
        i = parent
    return n + 1


@njit
def _heap_pop(hb: np.ndarray, hf: np.ndarray, n: int) -> tuple[int, int]:
    """Remove the heap's smallest offset; returns (its facet, the new size)."""
    top = hf[0]
    n -= 1
    hb[0], hf[0] = hb[n], hf[n]
    i = 0
    while True:
        left, small = 2 * i + 1, i
        if left < n and hb[left] < hb[small]:
            small = left
        if left + 1 < n and hb[left + 1] < hb[small]:
            small = left + 1
        if small == i:
            break
        hb[i], hb[small] = hb[small], hb[i]
        hf[i], hf[small] = hf[small], hf[i]
        i = small
    return top, n


@njit
def _inner_radius(
    w: np.ndarray, gap: float, flat: float, below: float
) -> tuple[float, float, int, int, int]:
    """Epsilon of conv(w), the inner radius about the origin, by an expanding polytope.

    Keeps a polytope Q spanned by some of the wrenches, so Q lies inside P = conv(w), as
    simplicial facets (vertices ascending, a neighbour across each ridge, an outward unit
    normal n and offset b: n . x <= b inside). Q's facet F of least offset bounds P's inner
    radius from below (support functions: h_Q <= h_P, and min h_Q over unit directions is
    that least offset); P's support h_P(n_F) bounds it from above. When they meet within
    ``gap``, F is P's facet nearest the origin; otherwise the support wrench is added to Q
    (beneath-beyond: the facets it sees, a connected region found breadth first, are
    replaced by cones from their horizon ridges) and F is sought again. A new facet's plane
    is the one through the wrench in the pencil of its ridge's two old planes (30 flops
    instead of a fit); F's plane is refitted to its vertices before it certifies anything.
    A negative radius means the origin is outside P.

    Args:
        w: (m, 6) wrenches, m <= 4095 (contiguous float64).
        gap: the stopping gap between the bounds (units of w).
        flat: thickness below which the set or a facet counts as flat (units of w).
        below: stop as soon as the upper bound is at or below this (-inf: never).

    Returns:
        (lower, upper, status, wrenches added, facets of Q): status `_EPA_OK`, `_EPA_FLAT`
        (w spans less than 6-D), `_EPA_BELOW` (epsilon <= upper <= below; lower not
        known) or `_EPA_FAILED` (numerical trouble: use the full hull).
    """
    m = w.shape[0]
    # Initial simplex: greedily the wrench farthest from the affine hull of those chosen.
    chosen = np.empty(7, np.int64)
    mean = np.zeros(6)
    for i in range(m):
        for k in range(6):
            mean[k] += w[i, k] / m
    far = -1.0
    for i in range(m):
        d = 0.0
        for k in range(6):
            d += (w[i, k] - mean[k]) ** 2
        if d > far:
            chosen[0], far = i, d
    basis = np.zeros((6, 6))
    v = np.empty(6)
    for step in range(6):
        best, far = -1, -1.0
        for i in range(m + 1):
            p = best if i == m else i  # the last pass recomputes the winner's residual
            for k in range(6):
                v[k] = w[p, k] - w[chosen[0], k]
            r = _orthogonalise(v, basis, step)
            if i < m and r > far:
                best, far = i, r
        if far <= flat:
            return 0.0, 0.0, _EPA_FLAT, 0, 0
        for k in range(6):
            basis[step, k] = v[k] / far
        chosen[step + 1] = best
    interior = np.zeros(6)  # stays strictly inside Q as Q grows
    for i in range(7):
        for k in range(6):
            interior[k] += w[chosen[i], k] / 7.0
    srt = np.sort(chosen)

    cap = 256
    fv = np.empty((cap, 6), np.int64)  # facet vertices, ascending
    nb = np.empty((cap, 6), np.int64)  # nb[f, j]: the facet across the ridge without fv[f, j]
    fn = np.empty((cap, 6))  # (cap, 6) unit outward normals
    fb = np.empty(cap)  # offsets
    alive = np.zeros(cap, np.bool_)
    refit = np.zeros(cap, np.bool_)  # plane fitted to the facet's own vertices
    seen = np.full(cap, -1, np.int64)  # the round that last tested the facet's visibility
    sees = np.zeros(cap, np.bool_)  # ... and what it found
    hb = np.empty(2 * cap)  # heap of (offset, facet), dead facets skipped when popped
    hf = np.empty(2 * cap, np.int64)
    nh = 0
    for a in range(7):
        c = 0
        for i in range(7):
            if i != a:
                fv[a, c] = srt[i]
                nb[a, c] = i  # facets a and i share the ridge without srt[a] and srt[i]
                c += 1
        b, res = _plane_through(w, fv, a, interior, fn)
        if res <= flat:
            return 0.0, 0.0, _EPA_FAILED, 0, 0
        fb[a], alive[a], refit[a] = b, True, True
        nh = _heap_push(hb, hf, nh, b, a)
    nf, nalive = 7, 7
    queue = np.empty(256, np.int64)
    hor = np.empty((256, 3), np.int64)  # horizon ridges: (seen facet, its index, unseen facet)
    keys = np.empty(1280, np.int64)
    owner = np.empty(1280, np.int64)
    size, shift = 1024, 54  # 2 ** (64 - shift) slots
    table = np.full(size, -1, np.int64)  # hash table pairing new facets across new ridges
    slot_owner = np.empty(size, np.int64)
    used = np.empty(size, np.int64)
    added, rounds = 0, 0
    upper = np.inf
    while added <= m and rounds <= 4 * m + 64:
        rounds += 1
        f_min = -1
        while nh > 0:
            f, nh = _heap_pop(hb, hf, nh)
            if alive[f]:
                f_min = f
                break
        if f_min < 0:
            return 0.0, 0.0, _EPA_FAILED, added, nalive
        s, h = -1, -np.inf
        for i in range(m):
            d = _dot_rows(w, i, fn, f_min)
            if d > h:
                s, h = i, d
        upper = min(upper, h)  # any unit direction's support bounds epsilon from above
        if upper <= below:
            return upper, upper, _EPA_BELOW, added, nalive
        if h - fb[f_min] <= 1e3 * gap and not refit[f_min]:
            # A pencil plane is derived from its neighbours' (cheap, but rounding
            # accumulates): refit it to its own vertices before it certifies anything.
            b, res = _plane_through(w, fv, f_min, interior, fn)
            if res <= flat:
                return 0.0, 0.0, _EPA_FAILED, added, nalive
            fb[f_min], refit[f_min] = b, True
            if nh + 1 > len(hb):
                hb, hf = _grown(hb, 2 * len(hb)), _grown(hf, 2 * len(hf))
            nh = _heap_push(hb, hf, nh, b, f_min)
            continue
        if h - fb[f_min] <= gap:
            return fb[f_min], h, _EPA_OK, added, nalive
        added += 1
        # The facets w[s] sees: the connected region around F, breadth first (the queue
        # keeps them all for retiring), and the horizon ridges on its border.
        seen[f_min], sees[f_min] = rounds, True
        queue[0] = f_min
        head, tail, nhor = 0, 1, 0
        while head < tail:
            f = queue[head]
            head += 1
            for j in range(6):
                g = nb[f, j]
                if seen[g] != rounds:
                    seen[g] = rounds
                    sees[g] = _dot_rows(w, s, fn, g) - fb[g] > gap
                    if sees[g]:
                        if tail >= len(queue):
                            queue = _grown(queue, 2 * len(queue))
                        queue[tail] = g
                        tail += 1
                if not sees[g]:
                    if nhor >= len(hor):
                        hor = _grown(hor, 2 * len(hor))
                    hor[nhor, 0], hor[nhor, 1], hor[nhor, 2] = f, j, g
                    nhor += 1
        if nf + nhor > cap:
            new = 2 * cap
            while nf + nhor > new:
                new *= 2
            fv, nb, fn, fb = _grown(fv, new), _grown(nb, new), _grown(fn, new), _grown(fb, new)
            alive, refit, sees = _grown(alive, new), _grown(refit, new), _grown(sees, new)
            seen = _grown(seen, new)
            cap = new
        if nh + nhor + 1 > len(hb):
            hb, hf = _grown(hb, 2 * (nh + nhor + 1)), _grown(hf, 2 * (nh + nhor + 1))
        if 5 * nhor > len(keys):
            keys, owner = np.empty(10 * nhor, np.int64), np.empty(10 * nhor, np.int64)
        while size < 4 * 5 * nhor:
            size, shift = 2 * size, shift - 1
            table = np.full(size, -1, np.int64)
            slot_owner, used = np.empty(size, np.int64), np.empty(size, np.int64)
        # One new facet per horizon ridge: the ridge plus w[s].
        nkeys = 0
        for r in range(nhor):
            f, j, g = hor[r, 0], hor[r, 1], hor[r, 2]
            t = nf + r
            c = 0
            placed = False
            for i in range(6):
                if i == j:
                    continue
                u = fv[f, i]
                if not placed and s < u:
                    fv[t, c] = s
                    c += 1
                    placed = True
                fv[t, c] = u
                c += 1
            if not placed:
                fv[t, 5] = s
            # Its plane: through the ridge (f's plane, which sees w[s], and g's, which does
            # not) and through w[s]; non-negative weights keep it facing outward.
            dv = _dot_rows(w, s, fn, f) - fb[f]
            dg = min(0.0, _dot_rows(w, s, fn, g) - fb[g])
            nrm = 0.0
            for k in range(6):
                fn[t, k] = -dg * fn[f, k] + dv * fn[g, k]
                nrm += fn[t, k] * fn[t, k]
            nrm = np.sqrt(nrm)
            if nrm > 1e-6 * (dv - dg):
                for k in range(6):
                    fn[t, k] /= nrm
                fb[t] = (-dg * fb[f] + dv * fb[g]) / nrm
                refit[t] = False
            else:  # the two planes nearly opposite: fit this one to its vertices
                fb[t], res = _plane_through(w, fv, t, interior, fn)
                if res <= flat:
                    return 0.0, 0.0, _EPA_FAILED, added, nalive
                refit[t] = True
            alive[t], seen[t] = True, -1
            for i in range(6):
                if fv[t, i] == s:
                    nb[t, i] = g
                if nb[g, i] == f:
                    nb[g, i] = t
            for i in range(6):
                if fv[t, i] == s:
                    continue
                key = 0
                for i2 in range(6):
                    if i2 != i:
                        key = (key << 12) | fv[t, i2]
                keys[nkeys], owner[nkeys] = key, 6 * t + i
                nkeys += 1
            if upper <= 0.0 or fb[t] <= upper + gap:
                # A facet beyond a positive upper bound can never be the nearest: while
                # the origin is inside P the nearest is below it, and once it is known to
                # be outside (upper <= 0) the nearest has a negative offset.
                nh = _heap_push(hb, hf, nh, fb[t], t)
        # Pair the new facets across their ridges through w[s]: each key occurs twice.
        unpaired, nused = 0, 0
        for q in range(nkeys):
            key = keys[q]
            slot = ((key * _FIBONACCI) >> shift) & (size - 1)  # the product's top bits
            while table[slot] != -1 and table[slot] != key:
                slot = (slot + 1) & (size - 1)
            if table[slot] == -1:
                table[slot], slot_owner[slot] = key, owner[q]
                used[nused] = slot
                nused += 1
                unpaired += 1
            elif slot_owner[slot] < 0:
                unpaired = -m  # a third facet on one ridge
                break
            else:
                ta, ia = slot_owner[slot] // 6, slot_owner[slot] % 6
                tb, ib = owner[q] // 6, owner[q] % 6
                nb[ta, ia], nb[tb, ib] = tb, ta
                slot_owner[slot] = -1
                unpaired -= 1
        for q in range(nused):
            table[used[q]] = -1
        if unpaired != 0:
            return 0.0, 0.0, _EPA_FAILED, added, nalive
        for q in range(tail):
            alive[queue[q]] = False
        nalive += nhor - tail
        nf += nhor
    return 0.0, 0.0, _EPA_FAILED, added, nalive


class EpsilonSearch(NamedTuple):
    """What the expanding polytope found (see `epsilon_search`).

    Attributes:
        epsilon: the inner radius of the wrench set's hull about the origin (its lower
            bound); negative when the origin is outside, 0 for a flat set.
        upper: the upper bound it met (epsilon <= upper <= epsilon + gap).
        points: wrenches added to the initial simplex.
        facets: facets of the final polytope.
        status: ``"ok"``, ``"flat"`` (the set spans less than 6-D) or ``"failed"``
            (numerical trouble; `wrench_space_quality` then uses the full hull).
    """

    epsilon: float
    upper: float
    points: int
    facets: int
    status: Literal["ok", "flat", "failed"]


_STATUS: tuple[Literal["ok", "flat", "failed"], ...] = ("ok", "flat", "failed")


def _as_wrenches(wrenches: ArrayLike) -> np.ndarray:
    w = np.ascontiguousarray(wrenches, dtype=float)
    if w.ndim != 2 or w.shape[1] != 6:
        raise SimulationError(f"wrenches must be (m, 6); got shape {w.shape}")
    return w


def epsilon_search(wrenches: ArrayLike) -> EpsilonSearch:
    """Epsilon of a wrench set's convex hull by the expanding polytope, with diagnostics.

    Args:
        wrenches: (m, 6) primitive wrenches, 7 <= m <= 4095, finite.

    Returns:
        The bounds, the work done and whether it succeeded.
    """
    w = _as_wrenches(wrenches)
    if not (7 <= len(w) <= _EPA_MAX_POINTS) or not np.all(np.isfinite(w)):
        raise SimulationError(
            f"epsilon_search needs 7..{_EPA_MAX_POINTS} finite wrenches; got {len(w)}"
        )
    scale = float(np.max(np.abs(w)))
    if scale == 0.0:
        return EpsilonSearch(0.0, 0.0, 0, 0, "flat")
    lower, upper, status, points, facets = _inner_radius(
        w, EPA_TOLERANCE * scale, FLAT_TOLERANCE * scale, -np.inf
    )
    return EpsilonSearch(float(lower), float(upper), int(points), int(facets), _STATUS[status])


__all__ = ["EPA_TOLERANCE", "FLAT_TOLERANCE", "EpsilonSearch", "epsilon_search"]
