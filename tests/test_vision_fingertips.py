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
