"""Stereo contour matching: dynamic time warping on epipolar distance, and affine ICP.

Both methods take the two hand contours (closed, positively oriented, see `contours`) and
the rig's fundamental matrix F (x_R^T F x_L = 0) and return point correspondences, each
refined to sub-pixel by intersecting the left point's epipolar line with the right
contour's polyline next to its matched point.

``dtw`` (thesis 4.4 / 5.4): the starting pair is a left point whose epipolar line crosses
the right contour exactly twice, far apart, with the two crossings told apart by the
contour's tangent direction; from it the two sequences are warped (steps (1,1), (1,0),
(0,1), equal weights) minimising the summed epipolar distance, inside a band around the
proportional diagonal. A point matched to several is given the middle one. The recurrence
is solved row by row with a vectorised prefix minimum: with S the running sum of a row's
costs, D[i, j] = S[j] + min_{k <= j} (min(D[i-1, k-1], D[i-1, k]) - S[k-1]).

``icp`` (Argyros & Lourakis, the thesis's baseline): the two contours' ellipses (moments)
are aligned (translation, rotation, scale), then an affine transform is refined by
iterated closest points, rejecting the worst 10 % of pairs; each left point is matched to
its closest right point under the final transform.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from handbridge.errors import ConfigError, VisionError
from handbridge.jit import njit
from handbridge.methods import MATCH_METHODS as METHODS
from handbridge.methods import MatchMethod as Method
from handbridge.vision.contours import resample_count_closed


@dataclass(frozen=True)
class MatchConfig:
    """Settings of the stereo contour matcher."""

    method: Method = "dtw"
    """Matching method: "dtw" (epipolar dynamic time warping) or "icp" (affine ICP baseline)."""
    band: float = 0.06
    """DTW band half-width as a fraction of the longer contour (>= min_band)."""
    min_band: int = 10
    """Least DTW band half-width [samples]."""
    cost_cap: float = 20.0
    """Epipolar distances are clipped at this [px] in the DTW cost."""
    start_candidates: int = 48
    """Left points tried as DTW starting point."""
    icp_iterations: int = 30
    """Most ICP iterations."""
    icp_keep: float = 0.9
    """Fraction of the closest pairs used in each ICP step."""
    max_residual: float = 1.0
    """Matches whose refined epipolar distance exceeds this [px] are marked invalid."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"matching method {self.method!r} unknown; valid: 'dtw', 'icp'")
        if not 0.0 < self.band <= 1.0 or self.min_band < 1:
            raise ConfigError(
                f"DTW band must be in (0, 1] and min_band >= 1, got {self.band}, {self.min_band}"
            )
        if self.cost_cap <= 0 or self.max_residual <= 0:
            raise ConfigError("cost_cap and max_residual must be > 0 [px]")
        if self.start_candidates < 1 or self.icp_iterations < 1 or not 0 < self.icp_keep <= 1:
            raise ConfigError("start_candidates, icp_iterations >= 1 and icp_keep in (0, 1] needed")


class ContourMatch(NamedTuple):
    """Correspondences between a left and a right contour.

    Attributes:
        left_index: (K,) indices into the left contour (increasing along the contour
            from the starting point).
        right_index: (K,) index of the right contour sample each was matched to.
        left: (K, 2) [px] left points.
        right: (K, 2) [px] right points, refined onto the left point's epipolar line.
        residual: (K,) [px] epipolar distance of the refined right point.
        valid: (K,) bool, residual below `max_residual`.
    """

    left_index: np.ndarray
    right_index: np.ndarray
    left: np.ndarray
    right: np.ndarray
    residual: np.ndarray
    valid: np.ndarray

    @classmethod
    def empty(cls) -> ContourMatch:
        """No correspondences."""
        z = np.zeros((0, 2))
        return cls(np.zeros(0, int), np.zeros(0, int), z, z, np.zeros(0), np.zeros(0, bool))


def epipolar_lines(fundamental: ArrayLike, left: ArrayLike) -> np.ndarray:
    """(N, 3) right-image epipolar lines of left points, scaled so a^2 + b^2 = 1."""
    f = np.asarray(fundamental, dtype=np.float64)
    p = np.asarray(left, dtype=np.float64)
    lines = p @ f[:, :2].T + f[:, 2]
    return lines / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-300)[:, None]


def signed_distances(lines: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(N, M) [px] signed distance of every right point to every line."""
    return lines[:, :2] @ right.T + lines[:, 2:3]


def _extreme_start(left: np.ndarray, right: np.ndarray, lines: np.ndarray) -> tuple[int, int]:
    """Fallback start: the two contours' extreme points across the epipolar lines.

    The epipolar line through a contour's extreme point (in the direction normal to the
    lines) is tangent to both contours, so the extremes correspond.
    """
    nrm = lines[:, :2].mean(axis=0)
    nrm /= max(float(np.linalg.norm(nrm)), 1e-12)
    return int(np.argmin(left @ nrm)), int(np.argmin(right @ nrm))


def select_start(
    left: np.ndarray,
    right: np.ndarray,
    lines: np.ndarray,
    candidates: int,
    min_separation: float = 15.0,
) -> tuple[int, int]:
    """The thesis's starting pair (i, j) (the extreme points when no line qualifies).

    Tries ``candidates`` left points spread along the contour; keeps those whose
    epipolar line crosses the right contour exactly twice with crossings at least a
    ``min_separation`` px apart, and picks the one whose two crossings differ most in
    tangent direction relative to the left tangent; j is the crossing whose tangent
    agrees with the left tangent (of the two samples around it, the closer to the line).

    Args:
        left: (N, 2) [px] left contour; right: (M, 2) [px] right contour.
        lines: (N, 3) right epipolar lines of the left points (a^2 + b^2 = 1).
        candidates: left points tried.
        min_separation: [px] least distance between the two crossings.
    """
    lp = np.ascontiguousarray(left, dtype=np.float64)
    rp = np.ascontiguousarray(right, dtype=np.float64)
    ln = np.ascontiguousarray(lines, dtype=np.float64)
    i, j, found = _start_kernel(lp, rp, ln, _candidate_rows(len(lp), candidates), min_separation)
    if not found:
        return _extreme_start(lp, rp, ln)
    return int(i), int(j)


@functools.lru_cache(maxsize=16)
def _candidate_rows(n: int, candidates: int) -> np.ndarray:
    """(C,) left indices spread evenly along an N-point contour (read-only, cached)."""
    rows = np.unique(np.linspace(0, n - 1, min(candidates, n)).astype(np.int64))
    rows.setflags(write=False)
    return rows


@njit
def _band_cost(
    lines: np.ndarray, right: np.ndarray, i0: int, j0: int, half: int, cap: float
) -> np.ndarray:
    """(N, 2 half + 1) skewed DTW band of epipolar distances, rotated to the start pair.

    Cell (i, k) is left point (i0 + i) mod N against right point (j0 + i + k - half)
    mod N: ``|a u + b v + c|`` clipped at ``cap`` [px]. Cells whose column falls off the
    matrix corners (the upper-left and lower-right triangles) hold ``_BIG``.
    """
    n = len(right)
    w = 2 * half + 1
    cost = np.empty((n, w))
    for i in range(n):
        li = (i + i0) % n
        a, b, c = lines[li, 0], lines[li, 1], lines[li, 2]
        j = (j0 + i - half) % n  # column k = 0; then one step per k, wrapped
        for k in range(w):
            v = abs(a * right[j, 0] + b * right[j, 1] + c)
            cost[i, k] = v if v < cap else cap
            j = j + 1 if j + 1 < n else 0
    for i in range(half):
        for k in range(half - i):
            cost[i, k] = _BIG
    for ii in range(half):
        for kk in range(max(half - 1 - ii, 0), half):
            cost[n - half + ii, half + 1 + kk] = _BIG
    return cost


@njit
def _middle_points_kernel(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one pairs from a non-decreasing path (see `middle_points`)."""
    p = len(rows)
    r = np.empty(p, np.int64)
    c = np.empty(p, np.int64)
    m = 0
    start = 0
    for q in range(1, p + 1):  # each run of equal rows -> the middle of its columns
        if q == p or rows[q] != rows[start]:
            r[m] = rows[start]
            c[m] = cols[(start + q - 1) // 2]
            m += 1
            start = q
    out_r = np.empty(m, np.int64)
    out_c = np.empty(m, np.int64)
    k = 0
    start = 0
    for q in range(1, m + 1):  # each run of rows sharing a column -> its middle row
        if q == m or c[q] != c[start]:
            mid = (start + q - 1) // 2
            out_r[k] = r[mid]
            out_c[k] = c[mid]
            k += 1
            start = q
    return out_r[:k], out_c[:k]


@njit
def _sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@njit
def _refine_kernel(
    lines: np.ndarray, right: np.ndarray, j: np.ndarray, reach: int
) -> tuple[np.ndarray, np.ndarray]:
    """Right samples moved onto their epipolar lines (see `refine_on_epipolar`)."""
    m = len(right)
    k_count = len(j)
    out = np.empty((k_count, 2))
    res = np.empty(k_count)
    nseg = 2 * reach
    for q in range(k_count):
        a, b, c = lines[q, 0], lines[q, 1], lines[q, 2]
        best_seg = -1
        best_rank = np.inf
        for s in range(nseg):
            p0 = (j[q] - reach + s) % m
            p1 = (j[q] - reach + s + 1) % m
            d0 = (right[p0, 0] * a + right[p0, 1] * b) + c
            d1 = (right[p1, 0] * a + right[p1, 1] * b) + c
            if d0 == 0 or _sign(d0) != _sign(d1):
                rank = abs(s - (reach - 0.5))
                if rank < best_rank:
                    best_rank = rank
                    best_seg = s
        if best_seg < 0:
            p0 = j[q] % m
            x, y = right[p0, 0], right[p0, 1]
        else:
            p0 = (j[q] - reach + best_seg) % m
            p1 = (j[q] - reach + best_seg + 1) % m
            d0 = (right[p0, 0] * a + right[p0, 1] * b) + c
            d1 = (right[p1, 0] * a + right[p1, 1] * b) + c
            den = d0 - d1
            t = d0 / (den if den != 0 else 1.0)
            t = min(max(t, 0.0), 1.0)
            x = right[p0, 0] + t * (right[p1, 0] - right[p0, 0])
            y = right[p0, 1] + t * (right[p1, 1] - right[p0, 1])
        out[q, 0], out[q, 1] = x, y
        res[q] = abs((x * a + y * b) + c)
    return out, res


@njit
def _start_kernel(
    left: np.ndarray, right: np.ndarray, lines: np.ndarray, rows: np.ndarray, min_sep: float
) -> tuple[int, int, int]:
    """The thesis start pair (see `select_start`): (i, j, found); found 0 = no line
    qualified (the caller falls back to the extreme points)."""
    m = len(right)
    n = len(left)
    d = np.empty(m)
    best = -1.0
    bi, bj = -1, -1
    for r in rows:
        a, b, c = lines[r, 0], lines[r, 1], lines[r, 2]
        for j in range(m):
            d[j] = (a * right[j, 0] + b * right[j, 1]) + c
        count = 0
        j1, j2 = -1, -1
        above = d[0] >= 0
        for j in range(m):
            nxt = d[j + 1] >= 0 if j + 1 < m else d[0] >= 0
            if above != nxt:  # crossing between j and j+1
                count += 1
                if j1 < 0:
                    j1 = j
                j2 = j
            above = nxt
        if count != 2:
            continue
        dx = right[j1, 0] - right[j2, 0]
        dy = right[j1, 1] - right[j2, 1]
        if not np.sqrt(dx * dx + dy * dy) >= min_sep:
            continue
        tl = _tangent(left, r, n)
        t1 = _tangent(right, j1, m)
        t2 = _tangent(right, j2, m)
        c1 = tl[0] * t1[0] + tl[1] * t1[1]
        c2 = tl[0] * t2[0] + tl[1] * t2[1]
        score = abs(c1 - c2)
        if bi < 0 or score > best:
            best = score
            bi = r
            jj = j1 if c1 > c2 else j2
            # the crossing lies between jj and jj+1: take the closer of the two
            bj = jj if abs(d[jj]) <= abs(d[(jj + 1) % m]) else (jj + 1) % m
    if bi < 0:
        return 0, 0, 0
    return bi, bj, 1


@njit
def _tangent(p: np.ndarray, i: int, n: int) -> tuple[float, float]:
    """Unit central-difference tangent p[i+2] - p[i-2] of a closed polyline."""
    tx = p[(i + 2) % n, 0] - p[(i - 2) % n, 0]
    ty = p[(i + 2) % n, 1] - p[(i - 2) % n, 1]
    nrm = max(np.sqrt(tx * tx + ty * ty), 1e-12)
    return tx / nrm, ty / nrm


_BIG = 1.0e6  # cost of a band cell outside the matrix (finite, so sums stay exact)


def dtw_band(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """DTW in a diagonal band from (0, 0) to (N-1, N-1), steps (1,1), (1,0), (0,1).

    The band is stored skewed: ``cost[i, k]`` is cell (i, j = i + k - h) with
    h = (W - 1) / 2, so the diagonal step keeps k, the vertical step (i-1, j) comes from
    k + 1 of the previous row and the horizontal one from k - 1 of the same row. Cells
    with j outside 0..N-1 must hold a large cost (see ``_BIG``).

    The accumulated cost is computed from both ends (the reversed problem is the same
    DTW on ``cost[::-1, ::-1]``) and the two halves meet in the middle row at the cell
    where forward plus backward cost is least. Compiled (`_dtw_band_kernel`).

    Args:
        cost: (N, W) node costs, W odd.
    Returns:
        path rows i and columns j (P,), both non-decreasing, (0, 0) to (N-1, N-1).
    Raises:
        VisionError: when the cost matrix is corrupt (the backtrack leaves the band).
    """
    c = np.ascontiguousarray(cost, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] % 2 != 1 or len(c) == 0:
        raise VisionError(f"DTW band cost must be (N, W) with N >= 1 and W odd, got {c.shape}")
    rows, cols, status = _dtw_band_kernel(c)
    _check_status(status)
    return rows, cols


def _check_status(status: int) -> None:
    if status == 1:
        raise VisionError("DTW backtrack reached row 0 left of the start (corrupt costs)")
    if status == 2:
        raise VisionError("DTW backtrack left the band (corrupt cost matrix)")


@njit
def _accumulate_band(cost: np.ndarray, rows: int, fill: float, acc: np.ndarray) -> None:
    """Accumulated DTW cost of the first ``rows`` rows of a skewed band, in place.

    ``acc`` (>= rows, W + 1): column W stays +inf (no vertical step there); the cells of
    row 0 left of the start hold ``fill``. Row by row with S the running sum of the
    row's costs, D[i, k] = S[k] + min_{q <= k} (min(D[i-1, q], D[i-1, q+1]) - S[q-1]),
    evaluated in exactly the order of the former vectorised numpy recurrence (running
    sum, then ``S - cost``, minimum, running minimum, add), so the sums are bit-equal.

    Args:
        cost: (N, W) skewed band costs, W odd.
        rows: rows to accumulate (<= N).
        fill: accumulated cost of the unreachable first-row cells.
        acc: (>= rows, W + 1) output.
    """
    w = cost.shape[1]
    h = (w - 1) // 2
    s = np.empty(w)
    for k in range(w + 1):
        acc[0, k] = np.inf
    for k in range(h):
        acc[0, k] = fill
    run = 0.0
    for k in range(h, w):
        run = cost[0, k] if k == h else run + cost[0, k]
        acc[0, k] = run
    for i in range(1, rows):
        run = 0.0
        for k in range(w):
            run = cost[i, k] if k == 0 else run + cost[i, k]
            s[k] = run
        low = np.inf
        for k in range(w):
            a = acc[i - 1, k]
            b = acc[i - 1, k + 1]
            v = (a if a <= b else b) - (s[k] - cost[i, k])
            if k == 0 or v < low:
                low = v
            acc[i, k] = low + s[k]
        acc[i, w] = np.inf


@njit
def _walk_back(
    acc: np.ndarray, last: int, h: int, k_end: int, out_r: np.ndarray, out_k: np.ndarray
) -> int:
    """Best path from (last, k_end) back to (0, h) through ``acc`` (skewed band).

    Writes rows and band columns from the end to the start into ``out_r`` / ``out_k``;
    returns the number of cells, or -1 (row 0 left of the start) / -2 (left the band)
    for corrupt costs. Ties prefer the diagonal step, then the vertical one.
    """
    w = acc.shape[1] - 1
    i, k = last, k_end
    out_r[0], out_k[0] = i, k
    p = 1
    while i > 0 or k != h:
        if i > 0:
            diag = acc[i - 1, k]
            up = acc[i - 1, k + 1]
            left = acc[i, k - 1] if k > 0 else np.inf
            best = diag if diag <= up else up
            c = 1 if up < diag else 0
            if left < best:
                c = 2
        else:
            c = 2 if k > h else 3
        if c == 0:
            i -= 1
        elif c == 1:
            i -= 1
            k += 1
        elif c == 2:
            k -= 1
        else:
            return -1
        if k < 0 or k >= w or p >= len(out_r):
            return -2
        out_r[p], out_k[p] = i, k
        p += 1
    return p


@njit
def _dtw_band_kernel(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Two-sided banded DTW (see `dtw_band`): (rows, cols, status 0 / 1 / 2)."""
    n, w = cost.shape
    h = (w - 1) // 2
    cap = 2 * n + w + 2  # a path has at most 2N - 1 cells; margin for corrupt costs
    buf_r = np.empty(cap, np.int64)
    buf_k = np.empty(cap, np.int64)
    empty = np.zeros(0, np.int64)
    if n < 4:
        acc = np.empty((n, w + 1))
        _accumulate_band(cost, n, _BIG * n, acc)
        p = _walk_back(acc, n - 1, h, h, buf_r, buf_k)
        if p < 0:
            return empty, empty, -p
        rr = buf_r[:p][::-1].copy()
        return rr, rr + buf_k[:p][::-1] - h, 0
    mid = n // 2
    nb = n - mid  # backward rows: original rows n-1 .. mid
    fill = _BIG * max(mid + 1, nb)
    rev = cost[::-1, ::-1].copy()
    fwd = np.empty((mid + 1, w + 1))
    bwd = np.empty((nb, w + 1))
    _accumulate_band(cost, mid + 1, fill, fwd)
    _accumulate_band(rev, nb, fill, bwd)
    k = 0
    low = np.inf
    for q in range(w):
        v = fwd[mid, q] + bwd[nb - 1, w - 1 - q] - cost[mid, q]
        if q == 0 or v < low:
            low = v
            k = q
    p1 = _walk_back(fwd, mid, h, k, buf_r, buf_k)
    if p1 < 0:
        return empty, empty, -p1
    r1 = buf_r[:p1][::-1].copy()
    k1 = buf_k[:p1][::-1].copy()
    p2 = _walk_back(bwd, nb - 1, h, 2 * h - k, buf_r, buf_k)
    if p2 < 0:
        return empty, empty, -p2
    # the backward half runs (n-1, h) .. (mid, k) in reversed coordinates: map it back
    total = p1 + p2 - 1
    rows = np.empty(total, np.int64)
    cols = np.empty(total, np.int64)
    for q in range(p1):
        rows[q] = r1[q]
        cols[q] = r1[q] + k1[q] - h
    for q in range(1, p2):
        i = n - 1 - buf_r[q]
        rows[p1 - 1 + q] = i
        cols[p1 - 1 + q] = i + (2 * h - buf_k[q]) - h
    return rows, cols, 0


def middle_points(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one pairs from a warping path: a point matched to several gets the middle.

    Each run of path cells sharing a row keeps the middle of its columns; then each run
    sharing a column keeps its middle row.

    Args:
        rows, cols: (P,) non-decreasing path.
    Returns:
        (K,) left rows and right columns, strictly increasing.
    """
    r = np.ascontiguousarray(rows, dtype=np.int64)
    c = np.ascontiguousarray(cols, dtype=np.int64)
    if r.shape != c.shape or r.ndim != 1:
        raise VisionError(f"path rows {r.shape} and cols {c.shape} must be equal 1-D arrays")
    return _middle_points_kernel(r, c)


def refine_on_epipolar(
    lines: np.ndarray, right: np.ndarray, j: np.ndarray, reach: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Move each matched right sample onto its epipolar line along the right polyline.

    For pair k with line ``lines[k]`` and right sample ``j[k]``, the polyline segments
    within ``reach`` samples of j are searched for a sign change of the signed distance;
    the crossing nearest to j is interpolated linearly. Without a crossing the sample
    itself is kept. Compiled (`_refine_kernel`).

    Args:
        lines: (K, 3) right-image lines (a^2 + b^2 = 1); right: (M, 2) [px] contour;
        j: (K,) sample index matched to each line; reach: [samples] searched each side.
    Returns:
        (K, 2) [px] refined right points and (K,) [px] their epipolar distances.
    """
    return _refine_kernel(
        np.ascontiguousarray(lines, dtype=np.float64),
        np.ascontiguousarray(right, dtype=np.float64),
        np.ascontiguousarray(j, dtype=np.int64),
        int(reach),
    )


def match_dtw(
    left: ArrayLike, right: ArrayLike, fundamental: ArrayLike, config: MatchConfig | None = None
) -> ContourMatch:
    """Thesis DTW matching of two closed contours (see module docstring)."""
    cfg = config or MatchConfig(method="dtw")
    lp = _contour(left, "left")
    rp = _contour(right, "right")
    n = len(lp)
    if n < 8 or len(rp) < 8:
        return ContourMatch.empty()
    if len(rp) != n:  # equal counts: the natural alignment is the diagonal
        rp = resample_count(rp, n)
    lines = epipolar_lines(fundamental, lp)
    i0, j0 = select_start(lp, rp, lines, cfg.start_candidates)
    # both sequences rotated to start at the starting pair; the loop closes at the end
    half = max(int(np.rint(cfg.band * n)), cfg.min_band)
    half = min(half, n - 1)
    cost = _band_cost(lines, rp, i0, j0, half, cfg.cost_cap)
    prow, pcol, status = _dtw_band_kernel(cost)
    _check_status(status)
    r, cc = _middle_points_kernel(prow, pcol)
    il = (r + i0) % n
    jr = (cc + j0) % n
    refined, res = _refine_kernel(lines[il], rp, jr, 2)
    return ContourMatch(il, jr, lp[il], refined, res, res <= cfg.max_residual)


def _contour(points: ArrayLike, name: str) -> np.ndarray:
    """(N, 2) float64 C-contiguous contour; `VisionError` for another shape or NaN."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise VisionError(f"{name} contour must be (N, 2) [px], got shape {p.shape}")
    if not np.isfinite(p).all():
        raise VisionError(f"{name} contour holds NaN or infinite points")
    return p


def resample_count(points: ArrayLike, count: int) -> np.ndarray:
    """``count`` points at equal arc length along a closed polyline, from its first point
    (see `handbridge.vision.contours.resample_count_closed`)."""
    return resample_count_closed(points, count)


def _moments(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = p.mean(axis=0)
    q = p - c
    return c, (q.T @ q) / len(p)


def match_icp(
    left: ArrayLike, right: ArrayLike, fundamental: ArrayLike, config: MatchConfig | None = None
) -> ContourMatch:
    """Affine ICP matching (ellipse pre-alignment, Argyros & Lourakis); see module doc."""
    cfg = config or MatchConfig(method="icp")
    lp = np.asarray(left, dtype=np.float64)
    rp = np.asarray(right, dtype=np.float64)
    n, m = len(lp), len(rp)
    if n < 8 or m < 8:
        return ContourMatch.empty()
    cl, sl = _moments(lp)
    cr, sr = _moments(rp)
    el, vl = np.linalg.eigh(sl)
    er, vr = np.linalg.eigh(sr)
    al = np.arctan2(vl[1, 1], vl[0, 1])  # major axis angles
    ar = np.arctan2(vr[1, 1], vr[0, 1])
    d = (ar - al + np.pi / 2) % np.pi - np.pi / 2  # axis ambiguity: smallest rotation
    scale = float(np.sqrt(np.sqrt(er.prod() / max(el.prod(), 1e-12))))
    cs, sn = np.cos(d) * scale, np.sin(d) * scale
    a = np.array([[cs, -sn], [sn, cs]])
    t = cr - a @ cl
    tree = cKDTree(rp)
    x1 = np.column_stack([lp, np.ones(n)])
    keep = max(int(cfg.icp_keep * n), 3)
    prev = np.inf
    for _ in range(cfg.icp_iterations):
        moved = lp @ a.T + t
        dd, jj = tree.query(moved)
        sel = np.argpartition(dd, keep - 1)[:keep]
        sol, *_ = np.linalg.lstsq(x1[sel], rp[jj[sel]], rcond=None)
        a, t = sol[:2].T, sol[2]
        err = float(np.mean(dd[sel] ** 2))
        if prev - err < 1e-4 * max(prev, 1e-9):
            break
        prev = err
    moved = lp @ a.T + t
    _, jj = tree.query(moved)
    order = np.arange(n)
    lines = epipolar_lines(fundamental, lp)
    refined, res = refine_on_epipolar(lines, rp, jj.astype(int))
    return ContourMatch(order, jj.astype(int), lp, refined, res, res <= cfg.max_residual)


def match_contours(
    left: ArrayLike, right: ArrayLike, fundamental: ArrayLike, config: MatchConfig | None = None
) -> ContourMatch:
    """Match two hand contours with ``config.method`` ("dtw" or "icp")."""
    cfg = config or MatchConfig()
    if cfg.method == "dtw":
        return match_dtw(left, right, fundamental, cfg)
    if cfg.method == "icp":
        return match_icp(left, right, fundamental, cfg)
    raise ConfigError(f"matching method {cfg.method!r} unknown; valid: 'dtw', 'icp'")


def tip_link_cost(
    left_index: np.ndarray,
    right_index: np.ndarray,
    tips_left: np.ndarray,
    tips_right: np.ndarray,
    n_right: int,
    lines: np.ndarray,
    centres_right: np.ndarray,
    tolerance: float,
    max_epipolar: float = 4.0,
) -> np.ndarray:
    """(K, L) cost of linking each left tip candidate to each right one (1e9: no link).

    A left tip's contour sample is carried to the right contour through the nearest
    matched left sample; the cost is the cyclic distance [samples] from there to the
    right tip's sample plus the epipolar distance [px] of the right tip-circle centre
    from the left centre's line, when the first is within ``tolerance`` and the second
    within ``max_epipolar``.

    Args:
        left_index: (M,) matched left contour samples, sorted ascending.
        right_index: (M,) their right samples (same order).
        tips_left: (K,) left tip samples; tips_right: (L,) right tip samples.
        n_right: right contour length [samples].
        lines: (K, 3) epipolar lines of the left centres (`epipolar_lines`).
        centres_right: (L, 2) [px] right tip-circle centres.
        tolerance: [samples]; max_epipolar: [px].
    """
    return _link_cost_kernel(
        np.ascontiguousarray(left_index, dtype=np.int64),
        np.ascontiguousarray(right_index, dtype=np.int64),
        np.ascontiguousarray(tips_left, dtype=np.int64),
        np.ascontiguousarray(tips_right, dtype=np.int64),
        int(n_right),
        np.ascontiguousarray(lines, dtype=np.float64),
        np.ascontiguousarray(centres_right, dtype=np.float64),
        float(tolerance),
        float(max_epipolar),
    )


@njit
def _link_cost_kernel(
    li: np.ndarray,
    ri: np.ndarray,
    sl: np.ndarray,
    sr: np.ndarray,
    n: int,
    lines: np.ndarray,
    cr: np.ndarray,
    tol: float,
    ep_max: float,
) -> np.ndarray:
    """Loop form of `tip_link_cost` (see there)."""
    k, kr, m = len(sl), len(sr), len(li)
    cost = np.full((k, kr), 1e9)
    if m == 0:
        return cost
    for a in range(k):
        s = sl[a]
        pos = min(np.searchsorted(li, s), m - 1)
        prev = max(pos - 1, 0)
        take = pos if abs(li[pos] - s) <= abs(li[prev] - s) else prev
        jr = ri[take]
        for b in range(kr):
            d = abs(jr - sr[b])
            d = min(d, n - d)
            ep = abs(lines[a, 0] * cr[b, 0] + lines[a, 1] * cr[b, 1] + lines[a, 2])
            if d <= tol and ep <= ep_max:
                cost[a, b] = d + ep
    return cost
