"""pick_replay: a pick driven by recorded hand poses scores as the run it was recorded
from, and only the recording drives it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import load_benchmark, require_menagerie


@pytest.mark.slow
def test_a_replayed_pick_scores_as_the_recorded_run_and_follows_the_recording(
    tmp_path: Path,
) -> None:
    require_menagerie()
    bench = load_benchmark("pick_replay")
    rec, recorded = bench.record("allegro", "cylinder", 3, "truth")
    path = tmp_path / "run.npz"
    rec.save(path)
    again = bench.Recording.load(path)
    assert again.side == rec.side and again.keypoints.shape == (len(rec.times), 21, 3)
    replayed = bench.replay("allegro", "cylinder", 3, again)
    assert recorded["lifted"]
    same = json.dumps(replayed, sort_keys=True) == json.dumps(recorded, sort_keys=True)
    assert same  # every score, to the last bit (NaN where the truth error has no truth)
    # A recording whose hand is lost from the reach on: the robot never grasps.
    lost = np.asarray(rec.times) > 1.0
    blind = rec._replace(
        angles=np.where(lost[:, None], np.nan, rec.angles),
        wrists=np.where(lost[:, None, None], np.nan, rec.wrists),
        keypoints=np.where(lost[:, None, None], np.nan, rec.keypoints),
    )
    assert not bench.replay("allegro", "cylinder", 3, blind)["lifted"]


def test_grasp_overrides_name_a_field_of_the_grasp_config() -> None:
    bench = load_benchmark("pick_replay")
    config = bench.grasp_config(["force=4", "thumb_wait=false", "grasp_fingers=2"])
    assert (config.force, config.thumb_wait, config.grasp_fingers) == (4.0, False, 2)
    with pytest.raises(SystemExit, match="no GraspConfig field 'forse'"):
        bench.grasp_config(["forse=4"])
