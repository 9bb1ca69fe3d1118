"""Skin model: Bayes histogram classifier, hysteresis, adaptation, files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from test_vision_support import NONSKIN_BGR, SKIN_TONES_BGR, background

from handbridge.errors import ConfigError, VisionError
from handbridge.vision.skin import (
    AdaptiveSkin,
    SkinConfig,
    SkinModel,
    default_model_path,
    hysteresis,
    precision_recall,
)


def _scene(
    rng: np.random.Generator, kind: str, tone: tuple[int, int, int]
) -> tuple[np.ndarray, np.ndarray]:
    img = background(rng, 240, 320, kind)
    mask = np.zeros((240, 320), np.uint8)
    for _ in range(3):
        c = (int(rng.integers(40, 280)), int(rng.integers(40, 200)))
        cv2.ellipse(
            mask,
            c,
            (int(rng.integers(15, 40)), int(rng.integers(15, 40))),
            float(rng.uniform(0, 180)),
            0,
            360,
            1,
            -1,
        )
    m = mask.astype(bool)
    shade = rng.uniform(0.8, 1.1)
    img[m] = np.clip(np.array(tone) * shade + rng.normal(0, 3, (int(m.sum()), 3)), 0, 255).astype(
        np.uint8
    )
    return img, m


def _model(rng: np.random.Generator) -> SkinModel:
    samples = [
        _scene(rng, k, t) for k in ("plain", "clutter") for t in SKIN_TONES_BGR for _ in range(2)
    ]
    return SkinModel.train(samples)


def test_trained_model_segments_plain_and_cluttered_images(rng: np.random.Generator) -> None:
    model = _model(rng)
    for kind, want in (("plain", 0.95), ("clutter", 0.9)):
        pr = np.array(
            [
                precision_recall(model.segment(img), m)
                for img, m in (_scene(rng, kind, t) for t in SKIN_TONES_BGR)
            ]
        )
        assert pr.mean(axis=0).min() >= want, (kind, pr)


def test_hysteresis_keeps_weak_pixels_only_when_connected_to_strong_ones() -> None:
    prob = np.zeros((20, 40), np.uint8)
    prob[5:15, 2:12] = 100  # weak blob with a strong pixel
    prob[9, 6] = 250
    prob[5:15, 20:30] = 100  # weak blob alone
    m = hysteresis(prob, t_max=0.8, t_min=0.3)
    assert m[5:15, 2:12].all()
    assert not m[5:15, 20:30].any()


def test_adaptation_follows_an_illumination_drift(rng: np.random.Generator) -> None:
    model = _model(rng)
    gain = np.array([1.35, 1.0, 0.7])  # strong white-balance shift (B, G, R)
    fixed = AdaptiveSkin(model, SkinConfig(adapt_rate=0.0))
    adaptive = AdaptiveSkin(
        model, SkinConfig(adapt_rate=0.5, adapt_weight=0.8, min_adapt_pixels=50)
    )
    rec_fixed, rec_adapt = [], []
    for step in range(12):
        g = 1.0 + (gain - 1.0) * min(step / 6, 1.0)
        img, m = _scene(rng, "clutter", SKIN_TONES_BGR[0])
        img = np.clip(img * g, 0, 255).astype(np.uint8)
        rec_fixed.append(precision_recall(fixed.segment(img), m)[1])
        seg = adaptive.segment(img)
        rec_adapt.append(precision_recall(seg, m)[1])
        adaptive.update(img, m & seg | m, ~m)  # the tracker feeds its segmented hand back
    assert adaptive.adapted and not fixed.adapted
    assert np.mean(rec_adapt[-4:]) >= 0.9
    assert np.mean(rec_adapt[-4:]) > np.mean(rec_fixed[-4:])


def test_save_load_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    model = _model(rng)
    path = tmp_path / "skin.npz"
    model.save(path)
    back = SkinModel.load(path)
    np.testing.assert_array_equal(back.skin_hist, model.skin_hist)
    np.testing.assert_array_equal(back.lut, model.lut)
    assert back.prior == model.prior


def test_shipped_default_model_loads() -> None:
    assert default_model_path().is_file()
    m = SkinModel.default()
    assert m.bins == (64, 64)


def test_bad_inputs_raise(tmp_path: Path) -> None:
    with pytest.raises(VisionError, match="does not exist"):
        SkinModel.load(tmp_path / "nope.npz")
    np.savez(tmp_path / "bad.npz", foo=np.zeros(3))
    with pytest.raises(VisionError, match="not a valid skin model"):
        SkinModel.load(tmp_path / "bad.npz")
    with pytest.raises(ConfigError, match="t_min <= t_max"):
        SkinConfig(t_max=0.2, t_min=0.5)
    with pytest.raises(ConfigError, match="colour space"):
        SkinModel.train([], colour_space="hsv")  # type: ignore[arg-type]
    with pytest.raises(VisionError, match="both skin and non-skin"):
        SkinModel.train([(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), bool))])
    with pytest.raises(VisionError, match=r"\(H, W, 3\) uint8"):
        SkinModel.train([(np.zeros((4, 4), np.uint8), np.zeros((4, 4), bool))])
    assert NONSKIN_BGR


def test_smoothing_fills_an_unseen_bin_between_skin_bins() -> None:
    skin = np.zeros((64, 64))
    skin[36, 30] = skin[38, 30] = skin[37, 29] = skin[37, 31] = 500.0  # ring around (37, 30)
    nonskin = np.zeros((64, 64))
    nonskin[10:20, 10:20] = 1000.0  # far away in chroma
    raw = SkinModel(skin, nonskin, prior=0.3, smooth=0.0)
    smoothed = SkinModel(skin, nonskin, prior=0.3, smooth=0.7)
    assert raw.lut[37, 30] == 0.0  # never seen: not skin
    assert smoothed.lut[37, 30] > 0.9 * 255  # surrounded by skin: skin
    assert smoothed.lut[15, 15] < 0.01 * 255  # the non-skin block stays non-skin
    with pytest.raises(ConfigError, match="smooth"):
        SkinModel(skin, nonskin, smooth=-1.0)


def test_smoothing_survives_save_and_load(tmp_path: Path, rng: np.random.Generator) -> None:
    model = _model(rng)
    sharp = SkinModel(model.skin_hist, model.nonskin_hist, prior=model.prior, smooth=0.0)
    sharp.save(tmp_path / "sharp.npz")
    back = SkinModel.load(tmp_path / "sharp.npz")
    assert back.smooth == 0.0
    np.testing.assert_array_equal(back.lut, sharp.lut)


def test_masked_histograms_equal_calchist_on_ycrcb(rng: np.random.Generator) -> None:
    from handbridge.vision.skin import _masked_hists_kernel

    img = rng.integers(0, 256, (90, 70, 3), dtype=np.uint8)
    view = img[5:80, 3:61]  # a non-contiguous region, as the tracker passes
    inner = rng.random(view.shape[:2]) < 0.4
    outer = rng.random(view.shape[:2]) < 0.3
    hs, hn = _masked_hists_kernel(view, inner, outer, 64, 32)
    ycc = cv2.cvtColor(np.ascontiguousarray(view), cv2.COLOR_BGR2YCrCb)
    for got, m in ((hs, inner), (hn, outer)):
        ref = cv2.calcHist([ycc], [1, 2], m.astype(np.uint8), [64, 32], [0, 256, 0, 256])
        np.testing.assert_array_equal(got, ref)


def test_adaptation_rejects_masks_of_another_size() -> None:
    skin = AdaptiveSkin(SkinModel.default())
    img = np.zeros((20, 30, 3), np.uint8)
    ok = np.ones((20, 30), bool)
    with pytest.raises(VisionError, match="differ from the image"):
        skin.update(img, np.ones((21, 30), bool), ok)


def test_adaptive_probability_equals_the_back_projection_for_every_colour() -> None:
    """`AdaptiveSkin.probability` (a compiled look-up per chroma value) gives
    ``calcBackProject``'s bits on every 24-bit colour, for tables of any bin counts with
    values off the 0..255 range and on the half steps (rounded half to even), also in a
    non-contiguous region, and follows a replaced table."""
    from handbridge.vision.skin import _to_space, back_project

    rng = np.random.default_rng(183)
    code = np.arange(1 << 24, dtype=np.uint32)
    every = np.stack([code >> 16, (code >> 8) & 255, code & 255], -1).astype(np.uint8)
    every = every.reshape(4096, 4096, 3)
    skin = AdaptiveSkin(SkinModel.default())
    tables = [
        skin.lut,
        (rng.integers(-4, 520, (64, 64)) * 0.5).astype(np.float32),
        rng.uniform(-3.0, 300.0, (48, 40)).astype(np.float32),
        rng.uniform(0.0, 255.0, (7, 256)).astype(np.float32),
    ]
    for lut in tables:
        skin.lut = lut
        want = back_project(_to_space(every, "ycrcb"), lut)
        np.testing.assert_array_equal(skin.probability(every), want)
    roi = every[1000:1170, 33:250]
    want = back_project(_to_space(roi, "ycrcb"), tables[-1])
    np.testing.assert_array_equal(skin.probability(roi), want)
