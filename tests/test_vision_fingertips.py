"""Fingertips: k-curvature, circle fits, identities, on drawn hand silhouettes."""

from __future__ import annotations

import numpy as np
import pytest
from test_vision_support import hand_pose_facing, render_pair

from handbridge.errors import ConfigError
from handbridge.hand import JOINT_NAMES, TIP_INDICES, HandModel
from handbridge.stereo import default_rig
from handbridge.vision.contours import extract_contour, resample_closed, signed_area
from handbridge.vision.fingertips import (
    FingertipConfig,
    detect_fingertips,
    fit_circles,
    k_curvature,
    order_five,
)


def spread_angles(model: HandModel) -> np.ndarray:
    a = model.neutral_pose().angles.copy()
    for name, v in (
        ("index_mcp_abd", 0.2),
        ("ring_mcp_abd", -0.2),
        ("little_mcp_abd", -0.4),
        ("thumb_cmc_abd", 0.3),
    ):
        a[JOINT_NAMES.index(name)] = v
    return np.clip(a, model.limits[:, 0], model.limits[:, 1])


def test_circle_fit_is_exact_on_arcs() -> None:
    t = np.linspace(-1.2, 1.2, 15)
    arcs = np.stack(
        [
            np.column_stack([3 + 7 * np.cos(t), -2 + 7 * np.sin(t)]),
            np.column_stack([40 + 4 * np.cos(t + 1), 9 + 4 * np.sin(t + 1)]),
        ]
    )
    c, r = fit_circles(arcs)
    np.testing.assert_allclose(c, [[3, -2], [40, 9]], atol=1e-8)
    np.testing.assert_allclose(r, [7, 4], atol=1e-8)


def test_k_curvature_is_high_at_a_needle_and_low_on_a_line() -> None:
    # a thin long rectangle: its two short ends are sharp and convex
    c = np.array([[0, 0], [200, 0], [200, 10], [0, 10]], float)
    c = resample_closed(c[::-1] if signed_area(c) < 0 else c, 1.0)
    sharp, convex = k_curvature(c, [20, 30])
    mid = np.argmin(np.abs(c[:, 0] - 100) + np.abs(c[:, 1]))
    end = np.argmin(np.abs(c[:, 0] - 200) + np.abs(c[:, 1] - 5))
    assert sharp[end] > 0.75 and convex[end]  # cos = 0.8 at k = 20 for a 10 px end
    assert sharp[mid] < -0.99


def test_five_tips_found_with_identities(rng: np.random.Generator) -> None:
    rig = default_rig()
    model = HandModel.default()
    _frame, kp, (mask, _) = render_pair(
        rig, model, hand_pose_facing(model), spread_angles(model), rng
    )
    contour = extract_contour(mask, step=1.0)
    r_px = rig.left.fx * float(model.finger_radii.max()) / 0.55
    tips = detect_fingertips(contour, r_px, 1.0)
    assert len(tips.samples) == 5
    ids = order_five(tips.samples, len(contour))
    assert ids is not None
    # circle centres are the tip spheres' centres: one radius behind the tip keypoint
    uv, _ = rig.project(kp)
    truth = uv[list(TIP_INDICES)]
    err = np.linalg.norm(tips.apex[ids] - truth, axis=1)
    assert np.median(err) < 1.5, err
    assert err.max() < 3.0, err


def test_order_five_is_independent_of_the_start_of_the_contour() -> None:
    idx = np.array([10, 60, 80, 100, 118])  # thumb far from index; little-thumb gap largest
    n = 300
    base = order_five(idx, n)
    assert base is not None
    for shift in (37, 150, 299):
        moved = np.sort((idx + shift) % n)
        got = order_five(moved, n)
        assert got is not None
        np.testing.assert_array_equal(moved[got], (idx[base] + shift) % n)
    assert order_five(idx[:4], n) is None


def test_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="scales"):
        FingertipConfig(scales=())
    with pytest.raises(ConfigError, match="min_sharpness"):
        FingertipConfig(min_sharpness=3.0)


# ------------------------------------------------------------------------------------------
# The former vectorised numpy detector, the reference of the compiled kernels: the same
# candidates (indices, sharpness bit for bit), circle fits equal to rounding (the kernels
# sum sequentially, numpy pairwise).


def _ref_per_scale(p: np.ndarray, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(p)
    a = np.stack([p[(np.arange(n) - k) % n] - p for k in ks])  # (S, N, 2)
    b = np.stack([p[(np.arange(n) + k) % n] - p for k in ks])
    norm = np.sqrt((a[..., 0] ** 2 + a[..., 1] ** 2) * (b[..., 0] ** 2 + b[..., 1] ** 2))
    cos = (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]) / np.maximum(norm, 1e-12)
    return cos, a[..., 1] * b[..., 0] - a[..., 0] * b[..., 1]


def _ref_fit_circles(pts: np.ndarray, wt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sw = np.maximum(wt.sum(axis=1), 1e-12)
    m = np.stack([(wt * pts[..., 0]).sum(axis=1), (wt * pts[..., 1]).sum(axis=1)], 1) / sw[:, None]
    q = pts - m[:, None, :]
    z = (q**2).sum(axis=2)
    sxx = (wt * q[..., 0] ** 2).sum(axis=1) + 1e-9
    syy = (wt * q[..., 1] ** 2).sum(axis=1) + 1e-9
    sxy = (wt * q[..., 0] * q[..., 1]).sum(axis=1)
    rx, ry = (wt * q[..., 0] * z).sum(axis=1), (wt * q[..., 1] * z).sum(axis=1)
    det = sxx * syy - sxy**2
    c = 0.5 * np.stack([syy * rx - sxy * ry, sxx * ry - sxy * rx], axis=1) / det[:, None]
    r = np.sqrt(np.maximum((wt * z).sum(axis=1) / sw + (c**2).sum(axis=1), 0.0))
    return c + m, r


def _ref_detect(p: np.ndarray, r_px: float) -> tuple[np.ndarray, ...]:
    from scipy.ndimage import maximum_filter1d

    cfg = FingertipConfig()
    n = len(p)
    r = max(r_px, 1.0)
    ks = np.unique(np.maximum(np.round(np.asarray(cfg.scales) * r), 2).astype(int))
    cos, cross = _ref_per_scale(p, ks)
    sharp = cos.min(axis=0)
    score = np.where((cross > 0).all(axis=0), sharp, -2.0)
    sharp2 = np.where(cross > 0, cos, -1.0).max(axis=0)
    keep: list[int] = []
    passes = ((score, cfg.min_separation, cfg.min_sharpness), (sharp2, 1.8, 0.7))
    for s, sep_r, thr in passes:
        sep = max(int(np.rint(sep_r * r)), 3)
        peak = (s >= maximum_filter1d(s, size=2 * sep + 1, mode="wrap")) & (s >= thr)
        idx = np.flatnonzero(peak)
        for i in idx[np.argsort(-s[idx], kind="stable")].tolist():
            if len(keep) < 5 and all(min(abs(i - j), n - abs(i - j)) > sep for j in keep):
                keep.append(i)
                sharp[i] = s[i]
    sel = np.sort(keep)
    h = max(int(np.rint(cfg.fit_half_arc * r * 1.6)), 3)
    offs = np.arange(-h, h + 1)[None, :]
    pts = p[(sel[:, None] + offs) % n]
    first = np.broadcast_to(np.abs(offs) <= max(r, 2.0), pts.shape[:2]).astype(float)
    _, radius = _ref_fit_circles(pts, first)
    half = np.clip(cfg.fit_half_arc * radius, 2.0, h)
    centre, radius = _ref_fit_circles(pts, (np.abs(offs) <= half[:, None]).astype(float))
    ka = max(int(np.rint(cfg.axis_scale * r)), h + 1)
    d = p[sel] - 0.5 * (p[(sel - ka) % n] + p[(sel + ka) % n])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # the distal axis: circle centre minus the midpoint axis_arc fitted radii either side
    kc = np.clip(np.rint(cfg.axis_arc * radius).astype(int), 2, max(n // 4, 2))
    axis = centre - 0.5 * (p[(sel - kc) % n] + p[(sel + kc) % n])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return sel, sharp[sel], centre, radius, centre + radius[:, None] * d, d, axis


@pytest.mark.parametrize("r_px", [5.0, 8.0, 11.0])
def test_compiled_detector_equals_the_numpy_reference(
    rng: np.random.Generator, r_px: float
) -> None:
    rig = default_rig()
    model = HandModel.default()
    _frame, _kp, (mask, _) = render_pair(
        rig, model, hand_pose_facing(model), spread_angles(model), rng
    )
    contour = extract_contour(mask, step=1.0)
    got = detect_fingertips(contour, r_px, 1.0)
    want = _ref_detect(contour, r_px)
    assert len(got.samples) >= 3
    np.testing.assert_array_equal(got.samples, want[0])
    np.testing.assert_array_equal(got.sharpness, want[1])
    for a, b in zip(got[2:], want[2:], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    ks = np.array([7, 12, 20])
    for a, b in zip(k_curvature(contour, ks), _ref_k_curvature(contour, ks), strict=True):
        np.testing.assert_array_equal(a, b)


def _ref_k_curvature(p: np.ndarray, ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cos, cross = _ref_per_scale(p, ks)
    return cos.min(axis=0), (cross > 0).all(axis=0)


def test_largest_contour_reads_a_bool_mask_in_place_as_its_bytes() -> None:
    """A C-contiguous bool mask is traced through its own bytes (no copy): the same
    chain as its uint8 copy and as a strided view's, the mask left unchanged."""
    from handbridge.vision.contours import largest_contour

    rng = np.random.default_rng(186)
    for _ in range(20):
        mask = np.zeros((90, 120), bool)
        for _ in range(3):
            cx, cy, r = rng.integers(15, 105), rng.integers(15, 75), rng.integers(4, 20)
            yy, xx = np.ogrid[:90, :120]
            mask |= (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
        before = mask.copy()
        got = largest_contour(mask)
        np.testing.assert_array_equal(mask, before)
        np.testing.assert_array_equal(got, largest_contour(mask.astype(np.uint8)))
        wide = np.zeros((90, 240), bool)
        wide[:, ::2] = mask
        np.testing.assert_array_equal(got, largest_contour(wide[:, ::2]))
