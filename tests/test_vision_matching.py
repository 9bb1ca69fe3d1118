"""Stereo contour matching: DTW (thesis) and affine ICP, on projected 3D curves."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.stereo import default_rig
from handbridge.vision.contours import resample_closed, signed_area
from handbridge.vision.matching import (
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
    from handbridge.vision import matching as m

    n, h = 121, 9
    cost = rng.random((n, 2 * h + 1))
    cost[:h, :h][m._corner(h)] = m._BIG
    cost[n - h :, h + 1 :][m._corner(h)[::-1, ::-1]] = m._BIG
    acc = m._accumulate(cost[:, None, :])[:, 0, :]
    best = acc[-1, h]  # the one-sided optimum at (N-1, N-1)
    rows, cols = dtw_band(cost)
    k = cols - rows + h
    assert rows[0] == 0 and cols[0] == 0 and rows[-1] == n - 1 and cols[-1] == n - 1
    assert (np.diff(rows) >= 0).all() and (np.diff(cols) >= 0).all()
    assert np.diff(rows).max() <= 1 and np.diff(cols).max() <= 1
    np.testing.assert_allclose(cost[rows, k].sum(), best, rtol=1e-9)  # sums pass _BIG cells
