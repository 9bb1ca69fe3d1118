"""The tip verdicts' repeated questions (`tip_verdict._Asked`, `_pixels`) and the edge
search's channel mean (`tip_edges._channel_mean`): the same answers as the computations
they replace, each question computed once per judged fit."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from handbridge.vision.tip_edges import _channel_mean
from handbridge.vision.tip_verdict import _Asked, _pixels


def test_channel_mean_equals_numpys_float32_mean_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (61, 47, 3), dtype=np.uint8)
    image[0, :3] = [[255, 255, 255], [0, 0, 1], [254, 255, 253]]  # sums 765, 1, 762
    crop = image[5:40, 7:31]  # a crop, as the search takes it (not contiguous)
    got = _channel_mean(crop)
    assert got.dtype == np.float32
    assert np.array_equal(got, crop.mean(axis=2, dtype=np.float32))
    assert np.array_equal(_channel_mean(image[:1]), image[:1].mean(axis=2, dtype=np.float32))


def test_pixels_match_the_nan_to_num_rounding_with_and_without_bad_points() -> None:
    origin = np.array([12.0, 30.0])
    uv = np.array([[20.4, 40.5], [13.5, 31.49], [-3.7, 8.2]])
    ref = np.nan_to_num(np.rint(uv - origin), nan=-10).astype(np.int64)
    assert np.array_equal(_pixels(uv, origin), ref)
    bad = uv.copy()
    bad[1] = np.nan
    ref = np.nan_to_num(np.rint(bad - origin), nan=-10).astype(np.int64)
    got = _pixels(bad, origin)
    assert np.array_equal(got, ref)
    assert got[1].tolist() == [-10, -10]


def test_asked_computes_each_answer_once_and_hands_out_copies() -> None:
    calls = {"shown": 0, "counts": 0, "hand": 0}

    def ask(name: str, value: np.ndarray) -> Callable[[], np.ndarray]:
        def answer() -> np.ndarray:
            calls[name] += 1
            return value

        return answer

    asked = _Asked(
        ask("shown", np.array([True, False, True, False, False])),
        ask("counts", np.arange(10).reshape(2, 5)),
        ask("hand", np.ones(5, bool)),
    )
    first = asked.shown()
    first[:] = False  # a caller editing its answer in place
    assert asked.shown().tolist() == [True, False, True, False, False]
    assert asked.tip_counts().min(axis=0).tolist() == [0, 1, 2, 3, 4]
    assert asked.tip_counts().shape == (2, 5)
    assert calls == {"shown": 1, "counts": 1, "hand": 0}  # on_hand never asked
    assert asked.on_hand().all() and asked.on_hand().all()
    assert calls["hand"] == 1
