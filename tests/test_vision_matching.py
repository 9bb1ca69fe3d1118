"""Stereo contour matching: DTW (thesis) and affine ICP, on projected 3D curves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handbridge.errors import ConfigError, VisionError
from handbridge.stereo import default_rig
from handbridge.vision import matching
from handbridge.vision.contours import resample_closed, signed_area
from handbridge.vision.matching import (
    ContourMatch,
    MatchConfig,
    dtw_band,
    epipolar_lines,
    match_contours,
    middle_points,
    resample_count,
    select_start,
)


def _curve(bend: float, n: int = 3000) -> np.ndarray:
    """A five-lobed closed curve ("hand") 0.5 m away, bent out of plane by ``bend`` [m]."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = 0.05 + 0.035 * np.clip(np.cos(5 * t), 0, None) ** 3
    x, y = r * np.cos(t), 1.6 * r * np.sin(t)  # elongated like a hand
    return np.column_stack([x + 0.06, y, 0.5 + bend * np.sin(2 * t) + 0.15 * x])


def _views(bend: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, object]:
    rig = default_rig()
    X = _curve(bend)
    uvl, uvr = rig.project(X)
    if signed_area(uvl) < 0:
        X, uvl, uvr = X[::-1], uvl[::-1], uvr[::-1]
    return X, resample_count(uvl, 400), resample_count(uvr, 400), rig


def _curve_error(X: np.ndarray, pts: np.ndarray) -> np.ndarray:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(X).query(pts)
    return d


@pytest.mark.parametrize("method", ["dtw", "icp"])
def test_planar_contour_matches_to_the_curve(method: str) -> None:
    X, left, right, rig = _views(bend=0.0)
    m = match_contours(left, right, rig.fundamental, MatchConfig(method=method))
    assert m.valid.mean() > 0.9
    P = rig.triangulate(m.left[m.valid], m.right[m.valid])
    assert np.median(_curve_error(X, P)) < 0.5e-3


def test_dtw_beats_icp_on_a_non_planar_contour() -> None:
    X, left, right, rig = _views(bend=0.04)
    err = {}
    for method in ("dtw", "icp"):
        m = match_contours(left, right, rig.fundamental, MatchConfig(method=method))
        P = rig.triangulate(m.left, m.right)
        err[method] = float(np.median(_curve_error(X, P)))
    assert err["dtw"] < 0.5e-3
    assert err["dtw"] < err["icp"]


def test_dtw_matches_are_monotone_and_epipolar() -> None:
    _, left, right, rig = _views(bend=0.02)
    m = match_contours(left, right, rig.fundamental, MatchConfig(method="dtw"))
    assert len(np.unique(m.right_index)) == len(m.right_index)  # one-to-one (middle points)
    np.testing.assert_array_less(m.residual[m.valid], 1.0 + 1e-9)


def test_dtw_band_finds_the_cheap_diagonal() -> None:
    n, h = 50, 5
    cost = np.full((n, 2 * h + 1), 5.0)
    cost[:, h] = 0.0  # the diagonal is free
    cost[:h, :h][np.add.outer(np.arange(h), np.arange(h)) < h] = 1e6
    rows, cols = dtw_band(cost)
    np.testing.assert_array_equal(rows, np.arange(n))
    np.testing.assert_array_equal(cols, np.arange(n))


def test_middle_points_picks_the_middle_of_runs() -> None:
    rows = np.array([0, 1, 1, 1, 2, 3, 4])
    cols = np.array([0, 1, 2, 3, 4, 4, 4])
    r, c = middle_points(rows, cols)
    np.testing.assert_array_equal(r, [0, 1, 3])
    np.testing.assert_array_equal(c, [0, 2, 4])


def test_start_pair_lies_on_one_epipolar_line() -> None:
    _, left, right, rig = _views(bend=0.0)
    lines = epipolar_lines(rig.fundamental, left)
    i, j = select_start(left, right, lines, 48)
    assert abs(lines[i, :2] @ right[j] + lines[i, 2]) < 2.0


def test_resample_keeps_the_curve() -> None:
    c = (
        np.column_stack(
            [
                np.cos(np.linspace(0, 2 * np.pi, 77, endpoint=False)),
                np.sin(np.linspace(0, 2 * np.pi, 77, endpoint=False)),
            ]
        )
        * 50
    )
    r = resample_closed(c, 2.0)
    assert abs(np.linalg.norm(r, axis=1).mean() - 50) < 0.5
    assert len(resample_count(c, 123)) == 123
    assert cv2.contourArea(r.astype(np.float32)) > 7000


def test_bad_config_names_valid_methods() -> None:
    with pytest.raises(ConfigError, match="'dtw', 'icp'"):
        MatchConfig(method="sift")  # type: ignore[arg-type]


def test_two_sided_dtw_finds_a_path_as_cheap_as_the_one_sided(rng: np.random.Generator) -> None:
    n, h = 121, 9
    cost = rng.random((n, 2 * h + 1))
    _mark_corners(cost, h)
    acc = _ref_accumulate(cost[:, None, :])[:, 0, :]
    best = acc[-1, h]  # the one-sided optimum at (N-1, N-1)
    rows, cols = dtw_band(cost)
    k = cols - rows + h
    assert rows[0] == 0 and cols[0] == 0 and rows[-1] == n - 1 and cols[-1] == n - 1
    assert (np.diff(rows) >= 0).all() and (np.diff(cols) >= 0).all()
    assert np.diff(rows).max() <= 1 and np.diff(cols).max() <= 1
    np.testing.assert_allclose(cost[rows, k].sum(), best, rtol=1e-9)  # sums pass _BIG cells


# ------------------------------------------------------------------------------------------
# The former vectorised numpy DTW matcher, kept here as the reference the compiled kernels
# must reproduce exactly (same path, same matches, bit for bit).


def _mark_corners(cost: np.ndarray, h: int) -> None:
    """Band cells whose column falls off the matrix (two corner triangles) get _BIG."""
    n = len(cost)
    corner = np.add.outer(np.arange(h), np.arange(h)) < h
    cost[:h, :h][corner] = matching._BIG
    cost[n - h :, h + 1 :][corner[::-1, ::-1]] = matching._BIG


def _ref_tangents(p: np.ndarray) -> np.ndarray:
    n = len(p)
    i = np.arange(n)
    t = p[(i + 2) % n] - p[(i - 2) % n]
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)


def _ref_select_start(
    left: np.ndarray, right: np.ndarray, lines: np.ndarray, candidates: int
) -> tuple[int, int]:
    n, m = len(left), len(right)
    rows = np.unique(np.linspace(0, n - 1, min(candidates, n)).astype(int))
    d = lines[rows, :2] @ right.T + lines[rows, 2:3]
    s = d >= 0
    change = s != np.roll(s, -1, axis=1)
    ok = change.sum(axis=1) == 2
    assert ok.any()  # the reference cases all have a qualifying line
    rows, d, change = rows[ok], d[ok], change[ok]
    j1 = np.argmax(change, axis=1)
    j2 = m - 1 - np.argmax(change[:, ::-1], axis=1)
    far = np.linalg.norm(right[j1] - right[j2], axis=1) >= 15.0
    rows, j1, j2, d = rows[far], j1[far], j2[far], d[far]
    tl = _ref_tangents(left)[rows]
    tr = _ref_tangents(right)
    c1 = np.einsum("kd,kd->k", tl, tr[j1])
    c2 = np.einsum("kd,kd->k", tl, tr[j2])
    best = int(np.argmax(np.abs(c1 - c2)))
    j = int(j1[best] if c1[best] > c2[best] else j2[best])
    dj = d[best, [j, (j + 1) % m]]
    return int(rows[best]), (j if abs(dj[0]) <= abs(dj[1]) else (j + 1) % m)


def _ref_accumulate(cost: np.ndarray) -> np.ndarray:
    """(R, B, W) stacked skewed bands -> (R, B, W + 1) accumulated costs (prefix minima)."""
    n, nb, w = cost.shape
    h = (w - 1) // 2
    s = np.cumsum(cost, axis=2)
    acc = np.full((n, nb, w + 1), np.inf)
    acc[0, :, h:w] = np.cumsum(cost[0, :, h:], axis=1)
    acc[0, :, :h] = matching._BIG * n
    for i in range(1, n):
        tmp = np.minimum(acc[i - 1, :, :w], acc[i - 1, :, 1:]) - (s[i] - cost[i])
        acc[i, :, :w] = np.minimum.accumulate(tmp, axis=1) + s[i]
    return acc


def _ref_backtrack(acc: np.ndarray, h: int, k_end: int) -> tuple[np.ndarray, np.ndarray]:
    n, w1 = acc.shape
    w = w1 - 1
    prev = np.vstack([np.full((1, w1), np.inf), acc[:-1]])
    left = np.hstack([np.full((n, 1), np.inf), acc[:, : w - 1]])
    diag, up = prev[:, :w], prev[:, 1:]
    code = (up < diag).astype(np.uint8)
    code[left < np.minimum(diag, up)] = 2
    i, k = n - 1, k_end
    rows, ks = [i], [k]
    while i > 0 or k != h:
        c = code[i, k] if i > 0 else 2
        i, k = (i - 1, k) if c == 0 else (i - 1, k + 1) if c == 1 else (i, k - 1)
        rows.append(i)
        ks.append(k)
    return np.asarray(rows[::-1]), np.asarray(ks[::-1])


def _ref_dtw_band(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, w = cost.shape
    h = (w - 1) // 2
    if n < 4:
        r, k = _ref_backtrack(_ref_accumulate(cost[:, None, :])[:, 0, :], h, h)
        return r, r + k - h
    mid = n // 2
    nb = n - mid
    rows = max(mid + 1, nb)
    acc = _ref_accumulate(np.stack([cost[:rows], cost[::-1, ::-1][:rows]], axis=1))
    fwd, bwd = acc[: mid + 1, 0, :], acc[:nb, 1, :]
    k = int(np.argmin(fwd[mid, :w] + bwd[nb - 1, :w][::-1] - cost[mid]))
    r1, k1 = _ref_backtrack(fwd, h, k)
    r2, k2 = _ref_backtrack(bwd, h, 2 * h - k)
    rr = np.concatenate([r1, (n - 1 - r2)[::-1][1:]])
    kk = np.concatenate([k1, (2 * h - k2)[::-1][1:]])
    return rr, rr + kk - h


def _ref_middle_points(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    ends = np.r_[starts[1:], len(rows)] - 1
    r, c = rows[starts], cols[(starts + ends) // 2]
    starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
    ends = np.r_[starts[1:], len(c)] - 1
    mid = (starts + ends) // 2
    return r[mid], c[mid]


def _ref_refine(
    lines: np.ndarray, right: np.ndarray, j: np.ndarray, reach: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    idx = (j[:, None] + np.arange(-reach, reach + 1)[None, :]) % len(right)
    pts = right[idx]
    d = np.einsum("kpd,kd->kp", pts, lines[:, :2]) + lines[:, 2:3]
    a, b = d[:, :-1], d[:, 1:]
    cross = (a == 0) | (np.sign(a) != np.sign(b))
    score = np.where(cross, np.abs(np.arange(2 * reach) - (reach - 0.5))[None, :], np.inf)
    seg = np.argmin(score, axis=1)
    ka = np.arange(len(j))
    has = np.isfinite(score[ka, seg])
    da, db = a[ka, seg], b[ka, seg]
    t = np.clip(np.where(has, da / np.where(da - db == 0, 1.0, da - db), 0.0), 0.0, 1.0)
    p0, p1 = pts[ka, seg], pts[ka, seg + 1]
    out = np.where(has[:, None], p0 + t[:, None] * (p1 - p0), pts[:, reach])
    return out, np.abs(np.einsum("kd,kd->k", out, lines[:, :2]) + lines[:, 2])


def _ref_match_dtw(left: np.ndarray, right: np.ndarray, fundamental: np.ndarray) -> ContourMatch:
    cfg = MatchConfig()
    n = len(left)
    rp = right if len(right) == n else resample_count(right, n)
    lines = epipolar_lines(fundamental, left)
    i0, j0 = _ref_select_start(left, rp, lines, cfg.start_candidates)
    li, rj = (np.arange(n) + i0) % n, (np.arange(n) + j0) % n
    half = min(max(int(np.rint(cfg.band * n)), cfg.min_band), n - 1)
    ln = lines[li]
    rr = rp[rj]
    pad = np.concatenate([rr[n - half :], rr, rr[:half]])
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1, axis=0)
    c = np.abs(ln[:, 0:1] * win[:, 0, :] + ln[:, 1:2] * win[:, 1, :] + ln[:, 2:3])
    np.minimum(c, cfg.cost_cap, out=c)
    _mark_corners(c, half)
    r, cc = _ref_middle_points(*_ref_dtw_band(c))
    il, jr = li[r], rj[cc]
    refined, res = _ref_refine(lines[il], rp, jr)
    return ContourMatch(il, jr, left[il], refined, res, res <= cfg.max_residual)


@pytest.mark.parametrize("shape", [(3, 3), (5, 5), (50, 11), (121, 19), (320, 39), (9, 17)])
def test_compiled_dtw_band_equals_the_numpy_recurrence(
    rng: np.random.Generator, shape: tuple[int, int]
) -> None:
    n, w = shape
    h = (w - 1) // 2
    # coarse costs (many exact ties, as the clipped epipolar costs have) and fine ones
    for cost in (rng.integers(0, 4, shape).astype(float), rng.random(shape) * 3):
        if n >= 4 and h < n:
            _mark_corners(cost, h)
        rows, cols = dtw_band(cost)
        ref_rows, ref_cols = _ref_dtw_band(cost)
        np.testing.assert_array_equal(rows, ref_rows)
        np.testing.assert_array_equal(cols, ref_cols)
        r, c = middle_points(rows, cols)
        ref_r, ref_c = _ref_middle_points(ref_rows, ref_cols)
        np.testing.assert_array_equal(r, ref_r)
        np.testing.assert_array_equal(c, ref_c)


@pytest.mark.parametrize("bend", [0.0, 0.04])
@pytest.mark.parametrize(("count", "right_count"), [(400, 400), (320, 357), (64, 64)])
def test_compiled_dtw_matching_equals_the_numpy_reference(
    bend: float, count: int, right_count: int
) -> None:
    rig = default_rig()
    X = _curve(bend)
    uvl, uvr = rig.project(X)
    if signed_area(uvl) < 0:
        uvl, uvr = uvl[::-1], uvr[::-1]
    left, right = resample_count(uvl, count), resample_count(uvr, right_count)
    got = match_contours(left, right, rig.fundamental, MatchConfig(method="dtw"))
    want = _ref_match_dtw(left, right, np.asarray(rig.fundamental))
    assert len(got.left_index) > 0.8 * count
    for name, a, b in zip(ContourMatch._fields, got, want, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_dtw_rejects_non_finite_contours() -> None:
    _, left, right, rig = _views(bend=0.0)
    bad = right.copy()
    bad[7] = np.nan
    with pytest.raises(VisionError, match="right contour holds NaN"):
        match_contours(left, bad, rig.fundamental)
    with pytest.raises(VisionError, match=r"must be \(N, 2\)"):
        match_contours(left[:, :1], right, rig.fundamental)


def test_compiled_resampling_equals_numpy_interpolation(rng: np.random.Generator) -> None:
    t = np.sort(rng.random(90)) * 2 * np.pi
    p = np.column_stack([200 + 80 * np.cos(t), 150 + 50 * np.sin(t)]) + rng.normal(0, 2, (90, 2))
    q = np.vstack([p, p[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
    at = np.arange(320) * (s[-1] / 320)
    want = np.column_stack([np.interp(at, s, q[:, 0]), np.interp(at, s, q[:, 1])])
    np.testing.assert_array_equal(resample_count(p, 320), want)
    m = int(np.rint(s[-1] / 1.5))
    at = np.arange(m) * (s[-1] / m)
    want = np.column_stack([np.interp(at, s, q[:, 0]), np.interp(at, s, q[:, 1])])
    np.testing.assert_array_equal(resample_closed(p, 1.5), want)


def test_tip_link_cost_equals_the_array_formula(rng: np.random.Generator) -> None:
    from handbridge.vision.matching import epipolar_lines, tip_link_cost

    n = 320
    li = np.sort(rng.choice(n, 250, replace=False))
    ri = (li + 7 + rng.integers(-2, 3, len(li))) % n
    sl = np.sort(rng.choice(n, 5, replace=False))
    sr = np.sort((sl[:4] + 7 + rng.integers(-20, 20, 4)) % n)
    f = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # rectified rig
    cl = rng.uniform(100, 300, (5, 2))
    cr = rng.uniform(100, 300, (4, 2))
    cr[:, 1] = cl[:4, 1] + rng.normal(0, 3, 4)
    lines = epipolar_lines(f, cl)
    got = tip_link_cost(li, ri, sl, sr, n, lines, cr, 12)
    # reference: nearest matched left sample -> its right sample, cyclic distance
    near = np.abs(li[None, :] - sl[:, None]).argmin(axis=1)
    d = np.abs(ri[near][:, None] - sr[None, :])
    d = np.minimum(d, n - d).astype(float)
    ep = np.abs(lines[:, :2] @ cr.T + lines[:, 2:3])
    want = np.where((d <= 12) & (ep <= 4.0), d + ep, 1e9)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert (got < 1e9).any() and (got >= 1e9).any()
    empty = tip_link_cost(li[:0], ri[:0], sl, sr, n, lines, cr, 12)
    assert (empty == 1e9).all()
