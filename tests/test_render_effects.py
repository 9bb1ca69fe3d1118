"""Sensor effects: noise, drift, blur, drops and camera time offset."""

from __future__ import annotations

import numpy as np
import pytest

from handbridge.errors import ConfigError
from handbridge.render import EffectsState, SensorEffects, SyntheticConfig, SyntheticSource
from handbridge.render.effects import average_images


def test_noise_has_the_asked_standard_deviation(rng: np.random.Generator) -> None:
    state = EffectsState(SensorEffects(noise_sigma=4.0), rng)
    image = np.full((240, 320, 3), 128, dtype=np.uint8)
    noisy = state.apply(image, 0.0, 0).astype(np.float64) - 128
    assert abs(noisy.mean()) < 0.05
    assert abs(noisy.std() - 4.0) < 0.15


def test_drift_changes_gain_smoothly(rng: np.random.Generator) -> None:
    state = EffectsState(SensorEffects(drift=0.2, white_balance_drift=0.05, drift_period=4.0), rng)
    g = np.array([state.gains(t, 0) for t in np.linspace(0, 4, 81)])
    assert g.min() > 0.75 and g.max() < 1.26 and np.ptp(g[:, 0]) > 0.2
    assert np.abs(np.diff(g, axis=0)).max() < 0.05
    assert not np.allclose(state.gains(1.0, 0), state.gains(1.0, 1))  # white balance per camera
    image = np.full((4, 4, 3), 100, dtype=np.uint8)
    out = state.apply(image, 1.0, 0)
    np.testing.assert_allclose(out[0, 0], np.rint(100 * state.gains(1.0, 0)), atol=1)


def test_drops_and_time_offset() -> None:
    cfg = SyntheticConfig(
        sequence="waving",
        frames=30,
        seed=4,
        effects=SensorEffects(drop_rate=0.3, time_offset=0.02),
        masks=False,
    )
    with SyntheticSource(cfg) as source:
        frames = list(source)
    assert 10 < len(frames) < 30 and len(frames) == len(source)
    indices = [f.index for f in frames]
    assert indices == sorted(indices) and len(set(np.diff(indices))) > 1  # gaps
    for f in frames:
        assert f.t_right - f.t_left == pytest.approx(0.02)
        assert f.truth.t_right == f.t_right
    # The right keypoints are the hand at the right camera's own time.
    with SyntheticSource(cfg.__class__(sequence="waving", frames=2, masks=False)) as sync:
        g0 = sync.render_frame(1).truth
    g = next(f.truth for f in frames if f.index >= 1)
    assert not np.allclose(g.keypoints_right, g0.keypoints_right)


def test_motion_blur_averages_the_exposure() -> None:
    base = dict(sequence="waving", frames=2, fps=15.0, masks=False)
    with SyntheticSource(SyntheticConfig(**base)) as sharp:
        a = sharp.render_frame(1)
    blur = SensorEffects(motion_blur_samples=6, exposure=0.05)
    with SyntheticSource(SyntheticConfig(effects=blur, **base)) as blurred:
        b = blurred.render_frame(1)
    np.testing.assert_array_equal(a.truth.keypoints_left, b.truth.keypoints_left)
    diff = np.abs(a.left.astype(int) - b.left.astype(int))
    assert diff.max() > 20 and (diff > 0).mean() < 0.2  # edges of the moving hand only
    imgs = [np.full((2, 2, 3), v, dtype=np.uint8) for v in (10, 20, 31)]
    assert average_images(imgs)[0, 0, 0] == 20


@pytest.mark.parametrize(
    ("field", "value"),
    [("noise_sigma", -1.0), ("drop_rate", 1.0), ("motion_blur_samples", 100), ("exposure", 0.0)],
)
def test_bad_effects_are_refused(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        SensorEffects(**{field: value})


def test_source_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="unknown SyntheticConfig field"):
        SyntheticSource(sequense="waving")
    with pytest.raises(ConfigError, match=r"hand_length must be in \[0.12, 0.25\]"):
        SyntheticConfig(hand_length=0.5)
    with pytest.raises(ConfigError, match="fps must be > 0"):
        SyntheticConfig(fps=0.0)
    with pytest.raises(ConfigError, match="frames must be an integer"):
        SyntheticConfig(frames=2.5)  # type: ignore[arg-type]
    source = SyntheticSource(sequence="pushing", with_object=True, frames=2, masks=False)
    assert source.config.sequence == "pushing" and len(source) == 2
    source.close()
