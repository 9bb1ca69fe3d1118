"""RobotCommand: records, validation, access by name."""

from __future__ import annotations

import json

import numpy as np
import pytest

from handbridge.errors import RetargetConfigError
from handbridge.retarget import RobotCommand


def _cmd(rng: np.random.Generator) -> RobotCommand:
    return RobotCommand(
        robot="allegro_right",
        joint_names=("a", "b", "c"),
        q=rng.normal(size=3),
        tip_errors=rng.random(4) * 1e-3,
        min_distance=0.0123456789,
        success=True,
        time=1.234e-4,
        index=7,
        penetration=1e-4,
        flags=("clipped", "backoff"),
    )


def test_record_round_trip_is_bit_exact(rng: np.random.Generator) -> None:
    cmd = _cmd(rng)
    back = RobotCommand.from_record(json.loads(json.dumps(cmd.to_record())))
    assert back.joint_names == cmd.joint_names and back.flags == cmd.flags
    assert back.q.tobytes() == cmd.q.tobytes()
    assert back.tip_errors.tobytes() == cmd.tip_errors.tobytes()
    assert back.min_distance == cmd.min_distance and back.time == cmd.time
    assert (back.index, back.success, back.held) == (7, True, False)


def test_validation_and_access(rng: np.random.Generator) -> None:
    cmd = _cmd(rng)
    assert cmd.as_dict()["b"] == cmd.q[1]
    assert cmd.position("c") == cmd.q[2]
    with pytest.raises(RetargetConfigError, match=r"joint 'z' is not in this command"):
        cmd.position("z")
    with pytest.raises(RetargetConfigError, match="3 values for 2 joints"):
        RobotCommand("r", ("a", "b"), np.zeros(3), np.zeros(1), 0.0, True)
    with pytest.raises(RetargetConfigError, match=r"unknown flag 'odd'"):
        RobotCommand("r", ("a",), np.zeros(1), np.zeros(1), 0.0, True, flags=("odd",))
    with pytest.raises(ValueError):
        cmd.q[0] = 1.0  # read-only
