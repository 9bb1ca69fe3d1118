"""Palm pose from 3D measurements (handbridge.vision.palm): the compiled estimator against
the former numpy one, and recovery of a known hand frame."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import ArrayLike

from handbridge.hand import TIP_INDICES, HandModel
from handbridge.vision.palm import PalmConfig, PalmEstimate, estimate_palm, knuckle_direction

# ------------------------------------------------------------------------------------------
# The former numpy estimator (reference of the compiled kernel).


def _ref_unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.sqrt(v @ v)), 1e-12)


def _ref_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _ref_median(a: np.ndarray) -> np.ndarray:
    n = len(a)
    h = n // 2
    if n % 2:
        return np.partition(a, h, axis=0)[h]
    part = np.partition(a, (h - 1, h), axis=0)
    return 0.5 * (part[h - 1] + part[h])


def _ref_percentile(a: np.ndarray, q: float) -> float:
    pos = q / 100.0 * (len(a) - 1)
    lo = int(np.floor(pos))
    hi = min(lo + 1, len(a) - 1)
    part = np.partition(a, (lo, hi))
    frac = pos - lo
    return float(part[lo] + (part[hi] - part[lo]) * frac)


def _ref_plane_basis(n: np.ndarray) -> np.ndarray:
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    b1 = _ref_unit(_ref_cross(n, e))
    return np.column_stack([b1, _ref_cross(n, b1)])


def _ref_minor_axis(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = float(m[0, 0]), float(0.5 * (m[0, 1] + m[1, 0])), float(m[1, 1])
    half = 0.5 * (a + c)
    disc = float(np.sqrt(max(0.25 * (a - c) ** 2 + b * b, 0.0)))
    theta = 0.5 * float(np.arctan2(2.0 * b, a - c)) + 0.5 * np.pi  # minor axis angle
    return np.array([half - disc, half + disc]), np.array([np.cos(theta), np.sin(theta)])


def _ref_knuckle_direction(tips: np.ndarray, known: np.ndarray) -> np.ndarray | None:
    k = known[1:5]
    if k.sum() < 2:
        return None
    p = tips[1:5][k]
    s = np.array([1.5, 0.5, -0.5, -1.5])[k]
    s = s - s.mean()
    if float(s @ s) <= 0:
        return None
    d = (s[:, None] * (p - p.mean(axis=0))).sum(axis=0) / float(s @ s)
    if not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-6:
        return None
    return _ref_unit(d)


def _ref_estimate_palm(
    tips: ArrayLike,
    tips_known: ArrayLike,
    rim: ArrayLike,
    hand_length: float,
    previous: np.ndarray | None = None,
    config: PalmConfig | None = None,
    tip_line: ArrayLike | None = None,
) -> PalmEstimate:
    cfg = config or PalmConfig()
    t = np.asarray(tips, dtype=np.float64)
    known = np.asarray(tips_known, dtype=bool) & np.isfinite(t).all(axis=1)
    r = np.asarray(rim, dtype=np.float64).reshape(-1, 3)
    r = r[np.isfinite(r).all(axis=1)]
    nan = np.full((4, 4), np.nan)
    if len(r) < cfg.min_rim_points:
        return PalmEstimate(nan, 0.0, False)
    y = _ref_knuckle_direction(t, known)
    if y is None:
        return PalmEstimate(nan, 0.0, False)
    centre = _ref_median(r)
    # robust: drop rim points far from the centre (mismatches)
    q = r - centre
    dist = np.sqrt(np.einsum("nd,nd->n", q, q))
    r = r[dist <= max(3.0 * float(_ref_median(dist)), 1e-3)]
    centre = r.mean(axis=0)
    confidence = 1.0
    if known[1] and known[4] and np.linalg.norm(t[1] - t[4]) < cfg.min_tip_spread:
        confidence = 0.5
    q = r - centre
    cov = q.T @ q / len(q)
    # least-spread direction of the rim in the plane normal to y; then undo the tilt of
    # the tip line (fingers differ in length) with the model's tip line, and repeat
    u = y
    for _ in range(2):
        basis = _ref_plane_basis(y)  # (3, 2) orthonormal, normal to y
        w, v0 = _ref_minor_axis(basis.T @ cov @ basis)
        x = _ref_unit(basis @ v0)
        if tip_line is None:
            break
        d0 = np.asarray(tip_line, dtype=np.float64)
        phi = float(np.arctan2(d0[2], d0[1]))
        up = _ref_unit(u - x * float(u @ x))
        # orient x so that z = x cross y points toward the fingers before the correction
        z0 = _ref_cross(x, up)
        fingers0 = t[1:5][known[1:5]]
        if len(fingers0) and float(np.mean((fingers0 - centre) @ z0)) < 0:
            x = -x
        y = _ref_unit(np.cos(phi) * up - np.sin(phi) * _ref_cross(x, up))
    elong = float(np.sqrt(max(w[1], 0.0) / max(w[0], 1e-12)))
    if elong < 1.3:
        confidence *= 0.5
    z = _ref_cross(x, y)
    # the fingers lie on the +z side of the rim centre
    fingers = t[1:5][known[1:5]]
    score = float(np.mean((fingers - centre) @ z)) if len(fingers) else 0.0
    if previous is not None and np.isfinite(previous).all() and abs(score) < 0.01:
        score = float(previous[:3, 2] @ z)
    if score < 0:
        x, z = -x, -z
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
    pose[:3, 3] = centre - pose[:3, :3] @ (np.asarray(cfg.rim_centroid) * hand_length)
    if cfg.wrist_edge is not None:
        # along z, the wrist end of the rim is a better anchor than its centroid: curled
        # fingers and the thumb move the centroid, not the wrist edge
        zr = (r - pose[:3, 3]) @ z
        edge = _ref_percentile(zr, 3.0)
        pose[:3, 3] += z * (edge - cfg.wrist_edge * hand_length)
    return PalmEstimate(pose, confidence, True)


def _scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A hand frame (4, 4), its fingertips (5, 3) and a noisy palm rim (K, 3) [m]."""
    model = HandModel.default()
    L = model.hand_length
    a = rng.normal(size=3)
    a *= rng.uniform(0.2, 1.2) / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    th = np.linalg.norm(a)
    rot = np.eye(3) + np.sin(th) / th * k + (1 - np.cos(th)) / th**2 * k @ k
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, [0.02, -0.01, 0.5]
    kp = model.forward(model.neutral_pose())  # hand frame
    tips = kp[list(TIP_INDICES)] @ rot.T + pose[:3, 3]
    phi = rng.uniform(0, 2 * np.pi, 300)  # rim: a thin ellipse (x thin, z long) on the palm
    rim_h = np.column_stack(
        [0.004 * rng.normal(size=300), 0.04 * np.cos(phi), 0.05 * np.sin(phi) + 0.05]
    )
    rim = rim_h @ rot.T + pose[:3, 3] + rng.normal(0, 5e-4, (300, 3))
    rim[:5] += 0.3  # mismatches, dropped as outliers
    return pose, tips, rim, L


@pytest.mark.parametrize("seed", range(6))
def test_compiled_palm_equals_the_numpy_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pose, tips, rim, L = _scene(rng)
    known = rng.random(5) < 0.8
    known[[1, 4]] = True
    line = knuckle_direction(tips, np.ones(5, bool))
    for kw in ({}, {"previous": pose, "tip_line": line}, {"config": PalmConfig(wrist_edge=None)}):
        got = estimate_palm(tips, known, rim, L, **kw)  # type: ignore[arg-type]
        want = _ref_estimate_palm(tips, known, rim, L, **kw)  # type: ignore[arg-type]
        assert got.valid == want.valid and got.confidence == want.confidence
        np.testing.assert_allclose(got.pose, want.pose, rtol=0, atol=1e-12)
    got = estimate_palm(tips, known, rim, L)
    assert got.valid
    # x is the rim's thin direction; y the tip line, tilted from the true y by the open
    # hand's finger lengths (and the subset of known tips)
    cosines = np.abs(np.einsum("ij,ij->j", got.pose[:3, :3], pose[:3, :3]))
    assert cosines[0] > 0.98 and cosines[1] > 0.8


def test_palm_needs_rim_and_tips() -> None:
    rng = np.random.default_rng(1)
    _pose, tips, rim, L = _scene(rng)
    assert not estimate_palm(tips, np.ones(5, bool), rim[:10], L).valid
    known = np.zeros(5, bool)
    known[1] = True
    assert not estimate_palm(tips, known, rim, L).valid
    assert knuckle_direction(tips, known) is None
    nan_tips = tips.copy()
    nan_tips[2:] = np.nan
    assert knuckle_direction(nan_tips, np.ones(5, bool)) is None  # NaN tips flagged known
