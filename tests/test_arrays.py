"""The array loader and the keypoint checks: property tests (any array, any file) and the
units/handedness rules on real keypoints."""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from handbridge.arrays import load_array
from handbridge.errors import ConfigError, HandModelError
from handbridge.hand.keypoint_checks import check_hand_keypoints

_DTYPES = st.sampled_from(
    ["float64", "float32", "float16", "int64", "int8", "uint8", "bool", "complex128", "<U3",
     "datetime64[s]"]
)  # fmt: skip
_SHAPES = st.one_of(
    hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=5),
    st.sampled_from([(21, 3), (0, 21, 3), (2, 21, 3), (1, 21, 3, 1), (3, 20)]),
)


@settings(max_examples=150, deadline=None)
@given(hnp.arrays(_DTYPES, _SHAPES), st.booleans())
def test_any_array_file_loads_right_or_is_refused(array: np.ndarray, as_npz: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / ("a.npz" if as_npz else "a.npy")
        if as_npz:
            np.savez(path, keypoints=array)
        else:
            np.save(path, array)
        try:
            kp = load_array(path, "keypoints", tail=(21, 3), npz_keys=("keypoints",))
        except ConfigError:
            return
    assert kp.dtype == np.float64 and kp.ndim == 3 and kp.shape[1:] == (21, 3)
    assert kp.shape[0] >= 1
    try:
        check = check_hand_keypoints(kp)
    except HandModelError:
        return
    assert check.usable.shape == (kp.shape[0],) and check.usable.any()
    assert 0.1 <= check.hand_length <= 0.3


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=400))
def test_any_bytes_are_refused_cleanly(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("a.npy", "a.npz"):
            path = Path(tmp) / name
            path.write_bytes(data)
            with pytest.raises(ConfigError):
                load_array(path, "keypoints", tail=(21, 3), npz_keys=("keypoints",))


@settings(max_examples=100, deadline=None)
@given(st.floats(min_value=1e-6, max_value=1e9, allow_nan=False), st.integers(0, 2**31 - 1))
def test_units_are_judged_by_the_hand_length(scale: float, seed: int) -> None:
    from handbridge.hand.model import HandModel

    rng = np.random.default_rng(seed)
    model = HandModel.default(hand_length=0.18)
    kp = np.stack([model.forward(model.random_pose(rng)) for _ in range(3)]) * scale
    if 0.1 / 0.18 * 1.02 <= scale <= 0.3 / 0.18 * 0.98:
        assert check_hand_keypoints(kp).handedness in ("right", None)
    elif not 0.1 / 0.18 * 0.98 <= scale <= 0.3 / 0.18 * 1.02:
        with pytest.raises(HandModelError, match="m long"):
            check_hand_keypoints(kp)


def test_real_keypoints_are_a_right_hand(real_keypoints: np.ndarray) -> None:
    check = check_hand_keypoints(real_keypoints, side="right")
    assert check.handedness == "right" and not check.side_mismatch and check.usable.all()
    mirrored = real_keypoints * np.array([-1.0, 1.0, 1.0])
    with pytest.warns(UserWarning, match="look like a left hand"):
        check = check_hand_keypoints(mirrored, side="right")
    assert check.handedness == "left" and check.side_mismatch
    with pytest.raises(HandModelError, match="look like millimetres"):
        check_hand_keypoints(real_keypoints * 1e3)


def test_pickles_are_never_loaded(tmp_path: Path) -> None:
    buf = io.BytesIO()
    np.save(buf, np.array([{"boom": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "p.npy").write_bytes(buf.getvalue())
    with pytest.raises(ConfigError, match="pickle"):
        load_array(tmp_path / "p.npy", "keypoints", tail=(21, 3))
