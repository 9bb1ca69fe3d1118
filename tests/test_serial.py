"""Lossless array records: the basis of bit-exact replay."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handbridge.errors import RecordingError
from handbridge.serial import array_from_record, array_to_record


@pytest.mark.parametrize("dtype", ["bool", "uint8", "int32", "int64", "float32", "float64"])
def test_round_trip_is_bit_exact_through_json(rng: np.random.Generator, dtype: str) -> None:
    a = (rng.normal(size=(3, 4, 2)) * 1e3).astype(dtype)
    back = array_from_record(json.loads(json.dumps(array_to_record(a))))
    assert back.dtype == a.dtype
    assert back.shape == a.shape
    assert back.tobytes() == a.tobytes()


def test_nan_and_empty_survive() -> None:
    a = np.array([np.nan, -0.0, np.inf])
    back = array_from_record(array_to_record(a))
    assert back.tobytes() == a.tobytes()
    assert array_from_record(array_to_record(np.zeros((0, 3)))).shape == (0, 3)


def test_zero_dimensional_arrays_keep_their_shape() -> None:
    for value in (np.float64(1.5), np.array(True), np.array(7, dtype=np.int64)):
        back = array_from_record(array_to_record(value))
        assert back.shape == ()
        assert back.tobytes() == np.asarray(value).tobytes()


def test_unsupported_dtype_is_named() -> None:
    with pytest.raises(RecordingError, match="complex128"):
        array_to_record(np.zeros(2, dtype=complex))


@pytest.mark.parametrize(
    ("record", "match"),
    [
        ([1, 2], "not an array record"),
        ({"dtype": "float64", "shape": [2]}, "not an array record"),
        ({"dtype": "object", "shape": [1], "b64": ""}, "dtype 'object'"),
        ({"dtype": "float64", "shape": [-1], "b64": ""}, "bad shape"),
        ({"dtype": "float64", "shape": [2], "b64": "!!"}, "base64"),
        ({"dtype": "float64", "shape": [2], "b64": "AAAAAAAAAAA="}, "needs 16"),
    ],
)
def test_malformed_records_are_rejected(record: object, match: str) -> None:
    with pytest.raises(RecordingError, match=match):
        array_from_record(record)
