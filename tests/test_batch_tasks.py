"""Batch tasks: a worker's loop cache (`LoopCache`, `Loop.fresh`) gives each item the
output bytes of a loop built anew, whatever ran before it in that worker."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import require_menagerie

from handbridge.batch.tasks import LoopCache, run_item
from handbridge.cli import main
from handbridge.errors import ConfigError
from handbridge.io.capture import CaptureReader


@pytest.fixture(scope="module")
def synthetic_captures(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    require_menagerie()
    root = tmp_path_factory.mktemp("synthetic")
    paths = []
    for k, seq in enumerate(("pinch_grasp", "waving", "pinch_grasp")):
        path = root / f"{k}_{seq}.mcap"
        args = ["record", "--synthetic", seq, "--frames", "3", "--out", str(path)]
        assert main([*args, "--quiet", "--no-sim"]) == 0
        paths.append(path)
    return paths


def _outputs(op: str, items: list[Path], out: Path, loops: LoopCache | None) -> dict[str, bytes]:
    out.mkdir()
    for item in items:
        result = run_item(op, str(item), str(out), loops=loops)
        assert result.status == "done", result.error
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


@pytest.mark.parametrize("op", ["track", "replay"])
def test_a_cached_loop_gives_the_bytes_of_a_new_one(
    op: str, tmp_path: Path, synthetic_captures: list[Path]
) -> None:
    loops = LoopCache()
    # the same captures, twice over, one after the other in one "worker"
    cached = _outputs(op, [*synthetic_captures, *synthetic_captures[::-1]], tmp_path / "c", loops)
    fresh = _outputs(op, synthetic_captures, tmp_path / "f", None)
    assert len(loops) == 1, "the three captures share one set-up: one loop built"
    assert cached == fresh and len(fresh) == 3
    if op == "replay":  # and each reproduces its recorded commands bit for bit
        assert all(b'"exact": true' in data for data in fresh.values())


def test_fresh_shares_the_parts_and_renews_the_stages(synthetic_captures: list[Path]) -> None:
    loops = LoopCache()
    reader = CaptureReader(synthetic_captures[0])
    first = loops.loop_for(reader)
    second = loops.loop_for(reader)
    assert second.robot is first.robot and second.retarget_config is first.retarget_config
    assert second.hand_model is first.hand_model and second.rig is first.rig
    assert second.tracker is not first.tracker and second.retargeter is not first.retargeter
    assert second.ik is not first.ik


class _Reader:
    """A capture's metadata with the match method changed (another set-up)."""

    def __init__(self, reader: CaptureReader, method: str) -> None:
        loop = dict(json.loads(reader.metadata["loop"]), method=method)
        self.metadata = dict(reader.metadata, loop=json.dumps(loop))
        self.path = reader.path


def test_the_cache_is_bounded(synthetic_captures: list[Path]) -> None:
    with pytest.raises(ConfigError, match="loop cache size must be >= 1, got 0"):
        LoopCache(0)
    loops = LoopCache(size=1)
    reader = CaptureReader(synthetic_captures[0])
    dtw = loops.loop_for(reader)
    icp = loops.loop_for(_Reader(reader, "icp"))
    assert (dtw.config.method, icp.config.method) == ("dtw", "icp") and len(loops) == 1
    assert loops.loop_for(_Reader(reader, "icp")).robot is icp.robot, "icp's set-up kept"
    assert loops.loop_for(reader).robot is not dtw.robot, "dtw's set-up was dropped"
