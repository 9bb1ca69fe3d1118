"""Two robot hands over the bridge: publishing both commands, following them in pairs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import require_menagerie, shared_path

from handbridge.errors import SimulationError
from handbridge.remote_pair import PairFollower
from handbridge.retarget.pair import MIRROR, PairRetargeter, facing_wrists, pair_configs


def test_follower_steps_once_per_frame_with_both_hands() -> None:
    require_menagerie()
    pr = PairRetargeter(pair_configs("allegro"))
    right = np.load(shared_path("data", "human_hand_keypoints_right.npy"))[:4]
    w = facing_wrists(np.full(4, 0.3))
    pr.reset(w[0])
    cmds = [pr.retarget([k @ MIRROR, k], list(w[i]), None, i) for i, k in enumerate(right)]
    follower = PairFollower(pr.robots, [c.name for c in pr.configs], "table")
    states = []
    for c in cmds[:3]:
        left, rightc = c.commands
        assert follower.step(rightc) is None  # waits for the left hand of the frame
        states.append(follower.step(left))
    assert follower.frames == 3 and all(s is not None for s in states)
    np.testing.assert_array_equal(states[-1].states[1].targets, cmds[2].commands[1].q)
    # a frame whose partner never comes is dropped, the next pair goes on
    follower.step(cmds[3].commands[0])
    late = dataclasses.replace(cmds[3].commands[1], index=5)
    assert follower.step(late) is None
    with pytest.raises(SimulationError, match="this pair runs 'allegro_left', 'allegro_right'"):
        follower.step(dataclasses.replace(late, robot="shadow_right"))
    follower.close()
