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

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from handbridge.errors import ConfigError, VisionError

Method = Literal["dtw", "icp"]
METHODS: tuple[str, ...] = ("dtw", "icp")


@dataclass(frozen=True)
class MatchConfig:
    """Settings of the stereo contour matcher.

    Attributes:
        method: "dtw" (epipolar dynamic time warping) or "icp" (affine ICP baseline).
        band: DTW band half-width as a fraction of the longer contour (>= min_band).
        min_band: least DTW band half-width [samples].
        cost_cap: epipolar distances are clipped at this [px] in the DTW cost.
        start_candidates: left points tried as DTW starting point.
        icp_iterations: most ICP iterations.
        icp_keep: fraction of the closest pairs used in each ICP step.
        max_residual: matches whose refined epipolar distance exceeds this [px] are
            marked invalid.
    """

    method: Method = "dtw"
    band: float = 0.06
    min_band: int = 10
    cost_cap: float = 20.0
    start_candidates: int = 48
    icp_iterations: int = 30
    icp_keep: float = 0.9
    max_residual: float = 1.0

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


def _tangents(p: np.ndarray) -> np.ndarray:
    n = len(p)
    i = np.arange(n)
    t = p[(i + 2) % n] - p[(i - 2) % n]
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)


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
    agrees with the left tangent.
    """
    n, m = len(left), len(right)
    rows = np.unique(np.linspace(0, n - 1, min(candidates, n)).astype(int))
    d = signed_distances(lines[rows], right)  # (C, M)
    s = d >= 0
    change = s != np.roll(s, -1, axis=1)  # crossing between j and j+1
    count = change.sum(axis=1)
    ok = count == 2
    if not ok.any():
        return _extreme_start(left, right, lines)
    rows, d, change = rows[ok], d[ok], change[ok]
    # the two crossing positions per row (first and last True)
    j1 = np.argmax(change, axis=1)
    j2 = m - 1 - np.argmax(change[:, ::-1], axis=1)
    far = np.linalg.norm(right[j1] - right[j2], axis=1) >= min_separation
    if not far.any():
        return _extreme_start(left, right, lines)
    rows, j1, j2, d = rows[far], j1[far], j2[far], d[far]
    tl = _tangents(left)[rows]
    tr = _tangents(right)
    c1 = np.einsum("kd,kd->k", tl, tr[j1])
    c2 = np.einsum("kd,kd->k", tl, tr[j2])
    best = int(np.argmax(np.abs(c1 - c2)))
    i = int(rows[best])
    j = int(j1[best] if c1[best] > c2[best] else j2[best])
    # the crossing lies between j and j+1: take the closer of the two
    dj = d[best, [j, (j + 1) % m]]
    return i, (j if abs(dj[0]) <= abs(dj[1]) else (j + 1) % m)


_BIG = 1.0e6  # cost of a band cell outside the matrix (finite, so sums stay exact)


def dtw_band(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """DTW in a diagonal band from (0, 0) to (N-1, N-1), steps (1,1), (1,0), (0,1).

    The band is stored skewed: ``cost[i, k]`` is cell (i, j = i + k - h) with
    h = (W - 1) / 2, so the diagonal step keeps k, the vertical step (i-1, j) comes from
    k + 1 of the previous row and the horizontal one from k - 1 of the same row. Cells
    with j outside 0..N-1 must hold a large cost (see ``_BIG``).

    The accumulated cost is computed from both ends at once (the reversed problem is
    the same DTW on ``cost[::-1, ::-1]``), two rows per vectorised step, and the two
    halves meet in the middle row at the cell where forward plus backward cost is least;
    this halves the number of Python-level steps.

    Args:
        cost: (N, W) node costs, W odd.
    Returns:
        path rows i and columns j (P,), both non-decreasing, (0, 0) to (N-1, N-1).
    """
    n, w = cost.shape
    h = (w - 1) // 2
    if n < 4:
        acc = _accumulate(cost[:, None, :])[:, 0, :]
        return _path(_backtrack(acc, h, h), h)
    mid = n // 2
    nb = n - mid  # backward rows: original rows n-1 .. mid
    rows = max(mid + 1, nb)
    both = np.stack([cost[:rows], cost[::-1, ::-1][:rows]], axis=1)  # (rows, 2, W)
    acc = _accumulate(both)
    fwd, bwd = acc[: mid + 1, 0, :], acc[:nb, 1, :]
    meet = fwd[mid, :w] + bwd[nb - 1, :w][::-1] - cost[mid]
    k = int(np.argmin(meet))
    r1, k1 = _backtrack(fwd, h, k)
    r2, k2 = _backtrack(bwd, h, 2 * h - k)
    # map the backward half back: i = n-1-i', k = 2h-k'; it runs (mid, k) -> (n-1, h)
    r2 = (n - 1 - r2)[::-1]
    k2 = (2 * h - k2)[::-1]
    rr = np.concatenate([r1, r2[1:]])
    kk = np.concatenate([k1, k2[1:]])
    return rr, rr + kk - h


def _accumulate(cost: np.ndarray) -> np.ndarray:
    """Accumulated DTW cost of B stacked skewed bands (R, B, W) -> (R, B, W + 1)."""
    n, nb, w = cost.shape
    h = (w - 1) // 2
    s = np.cumsum(cost, axis=2)  # running sums per row
    s_prev = s - cost  # S[k-1]
    acc = np.full((n, nb, w + 1), np.inf)  # column w stays +inf (no vertical step there)
    acc[0, :, h:w] = np.cumsum(cost[0, :, h:], axis=1)  # first row: horizontal from (0, 0)
    acc[0, :, :h] = _BIG * n
    tmp = np.empty((nb, w))
    minimum, subtract, add, cummin = np.minimum, np.subtract, np.add, np.minimum.accumulate
    diag_v, up_v = acc[:-1, :, :w], acc[:-1, :, 1:]
    for d, u, q, ss, o in zip(diag_v, up_v, s_prev[1:], s[1:], acc[1:, :, :w], strict=True):
        minimum(d, u, out=tmp)
        subtract(tmp, q, out=tmp)
        cummin(tmp, axis=1, out=tmp)
        add(tmp, ss, out=o)
    return acc


def _path(rk: tuple[np.ndarray, np.ndarray], h: int) -> tuple[np.ndarray, np.ndarray]:
    r, k = rk
    return r, r + k - h


def _backtrack(acc: np.ndarray, h: int, k_end: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and band columns of the best path from (0, h) to (last row, k_end).

    Pointers are found vectorised; only the walk itself is a loop (P steps).
    """
    n, w1 = acc.shape
    w = w1 - 1
    inf_row = np.full((1, w1), np.inf)
    prev = np.vstack([inf_row, acc[:-1]])
    left = np.hstack([np.full((n, 1), np.inf), acc[:, : w - 1]])
    # 0: diagonal, 1: vertical, 2: horizontal (ties prefer the diagonal step)
    diag, up = prev[:, :w], prev[:, 1:]
    best = np.minimum(diag, up)
    code_a = (up < diag).astype(np.uint8)
    code_a[left < best] = 2
    code = code_a.tobytes()
    i, k = n - 1, k_end
    rows = [i]
    ks = [k]
    while i > 0 or k != h:
        c = code[i * w + k] if i > 0 else (2 if k > h else 3)
        if c == 0:
            i -= 1
        elif c == 1:
            i -= 1
            k += 1
        elif c == 2:
            k -= 1
        else:
            raise VisionError("DTW backtrack reached row 0 left of the start (corrupt costs)")
        if k < 0 or k >= w:
            raise VisionError("DTW backtrack left the band (corrupt cost matrix)")
        rows.append(i)
        ks.append(k)
    return np.asarray(rows[::-1]), np.asarray(ks[::-1])


def middle_points(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one pairs from a warping path: a point matched to several gets the middle.

    Args:
        rows, cols: (P,) non-decreasing path.
    Returns:
        (K,) left rows and right columns, strictly increasing.
    """
    # each row -> middle of its run of columns
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    ends = np.r_[starts[1:], len(rows)] - 1
    r = rows[starts]
    c = cols[(starts + ends) // 2]
    # each column (run of rows sharing it) -> middle row
    starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
    ends = np.r_[starts[1:], len(c)] - 1
    mid = (starts + ends) // 2
    return r[mid], c[mid]


def refine_on_epipolar(
    lines: np.ndarray, right: np.ndarray, j: np.ndarray, reach: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Move each matched right sample onto its epipolar line along the right polyline.

    For pair k with line ``lines[k]`` and right sample ``j[k]``, the polyline segments
    within ``reach`` samples of j are searched for a sign change of the signed distance;
    the crossing nearest to j is interpolated linearly. Without a crossing the sample
    itself is kept.

    Returns:
        (K, 2) [px] refined right points and (K,) [px] their epipolar distances.
    """
    m = len(right)
    offs = np.arange(-reach, reach + 1)
    idx = (j[:, None] + offs[None, :]) % m  # (K, 2r+1)
    pts = right[idx]  # (K, 2r+1, 2)
    d = np.einsum("kpd,kd->kp", pts, lines[:, :2]) + lines[:, 2:3]
    a, b = d[:, :-1], d[:, 1:]
    cross = (a == 0) | (np.sign(a) != np.sign(b))
    # prefer the segment nearest to j: rank by |segment centre - j|
    rank = np.abs(np.arange(2 * reach) - (reach - 0.5))
    score = np.where(cross, rank[None, :], np.inf)
    seg = np.argmin(score, axis=1)
    has = np.isfinite(score[np.arange(len(j)), seg])
    ka = np.arange(len(j))
    da, db = a[ka, seg], b[ka, seg]
    t = np.where(has, da / np.where(da - db == 0, 1.0, da - db), 0.0)
    t = np.clip(t, 0.0, 1.0)
    p0 = pts[ka, seg]
    p1 = pts[ka, seg + 1]
    out = np.where(has[:, None], p0 + t[:, None] * (p1 - p0), pts[:, reach])
    res = np.abs(np.einsum("kd,kd->k", out, lines[:, :2]) + lines[:, 2])
    return out, res


def match_dtw(
    left: ArrayLike, right: ArrayLike, fundamental: ArrayLike, config: MatchConfig | None = None
) -> ContourMatch:
    """Thesis DTW matching of two closed contours (see module docstring)."""
    cfg = config or MatchConfig(method="dtw")
    lp = np.asarray(left, dtype=np.float64)
    rp = np.asarray(right, dtype=np.float64)
    n = len(lp)
    if n < 8 or len(rp) < 8:
        return ContourMatch.empty()
    if len(rp) != n:  # equal counts: the natural alignment is the diagonal
        rp = resample_count(rp, n)
    lines = epipolar_lines(fundamental, lp)
    i0, j0 = select_start(lp, rp, lines, cfg.start_candidates)
    # rotate both sequences to start at the starting pair; close the loop at the end
    li = (np.arange(n) + i0) % n
    rj = (np.arange(n) + j0) % n
    half = max(int(np.rint(cfg.band * n)), cfg.min_band)
    half = min(half, n - 1)
    ln = lines[li]
    rr = rp[rj]
    rr_pad = np.concatenate([rr[n - half :], rr, rr[:half]])  # wrapped cells get _BIG below
    win = sliding_window_view(rr_pad, 2 * half + 1, axis=0)  # (N, 2, W) view
    c = np.abs(ln[:, 0:1] * win[:, 0, :] + ln[:, 1:2] * win[:, 1, :] + ln[:, 2:3])
    np.minimum(c, cfg.cost_cap, out=c)
    # cells with column j = i + k - half outside 0..N-1 (upper-left and lower-right corners)
    c[:half, :half][_corner(half)] = _BIG
    c[n - half :, half + 1 :][_corner(half)[::-1, ::-1]] = _BIG
    cost = c
    prow, pcol = dtw_band(cost)
    r, cc = middle_points(prow, pcol)
    il = li[r]
    jr = rj[cc]
    refined, res = refine_on_epipolar(lines[il], rp, jr)
    return ContourMatch(il, jr, lp[il], refined, res, res <= cfg.max_residual)


def _corner(half: int) -> np.ndarray:
    """(half, half) bool: cell (i, k) of the first band rows has column i + k - half < 0."""
    i = np.arange(half)[:, None]
    k = np.arange(half)[None, :]
    return i + k - half < 0


def resample_count(points: ArrayLike, count: int) -> np.ndarray:
    """``count`` points at equal arc length along a closed polyline, from its first point."""
    p = np.asarray(points, dtype=np.float64)
    q = np.vstack([p, p[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
    t = np.arange(count) * (s[-1] / count)
    return np.column_stack([np.interp(t, s, q[:, 0]), np.interp(t, s, q[:, 1])])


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
