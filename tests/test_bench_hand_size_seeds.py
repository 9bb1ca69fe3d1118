"""bench_hand_size gives each row the same seed whatever else the run lists.

Its rows once took consecutive seeds in the order the run listed them, so
``--sequences pushing`` tracked pushing on rotating's seeds (pushing left 0.22 m: seed 506,
0.89 mm) and ``--sequences rotating,pushing`` on those of the full run (seed 512, no tip
seen), which read as state leaking from one tracker into the next.
"""

from __future__ import annotations

from types import ModuleType

import pytest
from conftest import load_benchmark

from handbridge.errors import ConfigError
from handbridge.render.sequences import SEQUENCES


def _bench() -> ModuleType:
    return load_benchmark("bench_hand_size")


def test_default_run_keeps_its_seeds() -> None:
    b = _bench()
    tracked = [
        b.row_seed(500, seq, side, length)
        for seq in b.TRACKED
        for side in b.SIDES
        for length in b.SIZES
    ]
    calibration = [b.row_seed(500, None, side, length) for side in b.SIDES for length in b.SIZES]
    assert tracked == list(range(501, 531))
    assert calibration == list(range(531, 537))


def test_row_seed_does_not_depend_on_the_other_sequences() -> None:
    b = _bench()
    # the full run's seeds for pushing, with or without rotating listed before it
    assert b.row_seed(500, "pushing", "left", 0.22) == 512
    assert b.row_seed(500, "pushing", "right", 0.15) == 507
    assert b.row_seed(500, "moving_object", "left", 0.22) == 530
    # every row of every sequence and the calibration clips: no two share a seed
    rows = [
        b.row_seed(500, seq, side, length)
        for seq in (*SEQUENCES, None)
        for side in b.SIDES
        for length in b.SIZES
    ]
    assert len(set(rows)) == len(rows)


def test_row_seed_rejects_bad_rows() -> None:
    b = _bench()
    with pytest.raises(ConfigError, match="unknown sequence 'pusing'"):
        b.row_seed(500, "pusing", "left", 0.22)
    with pytest.raises(ConfigError, match=r"length 0\.2"):
        b.row_seed(500, "pushing", "left", 0.2)


def test_row_filter_keeps_the_benchmark_order_and_rejects_unknown_rows() -> None:
    b = _bench()
    assert b.row_filter("left,right", "0.22,0.15") == (("right", "left"), (0.15, 0.22))
    assert b.row_filter("left", "0.22") == (("left",), (0.22,))
    with pytest.raises(ConfigError, match=r"0\.2\b.*valid: sides"):
        b.row_filter("left", "0.2")
    with pytest.raises(ConfigError, match="'middle'"):
        b.row_filter("middle", "0.22")
    with pytest.raises(ConfigError, match="comma-separated lengths"):
        b.row_filter("left", "big")
