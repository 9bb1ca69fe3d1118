"""SimState: validation, accessors and bit-exact records; the sim package's public API."""

from __future__ import annotations

import json

import numpy as np
import pytest

import handbridge.sim as sim_pkg
from handbridge.errors import RecordingError, SimulationError
from handbridge.sim import SimState


def make_state(rng: np.random.Generator, k: int = 3) -> SimState:
    return SimState(
        time=1.234,
        index=7,
        robot="wonik_allegro",
        joint_names=("a", "b"),
        qpos=rng.normal(size=2),
        qvel=rng.normal(size=2),
        targets=np.array([0.1, np.nan]),
        object_pose=np.r_[rng.normal(size=3), 1.0, 0, 0, 0],
        contact_positions=rng.normal(size=(k, 3)),
        contact_normals=rng.normal(size=(k, 3)),
        contact_forces=rng.normal(size=(k, 3)),
        contact_distances=rng.normal(size=k),
        contact_bodies=tuple(f"b{i}" for i in range(k)),
        grasp_epsilon=0.25,
        grasp_volume=0.01,
        force_closure=True,
    )


def test_public_api_names_exist():
    for name in sim_pkg.__all__:
        assert hasattr(sim_pkg, name), name


def test_record_round_trip_is_bit_exact_through_json(rng):
    state = make_state(rng)
    back = SimState.from_record(json.loads(json.dumps(state.to_record())))
    for name in ("qpos", "qvel", "object_pose", "contact_positions", "contact_forces"):
        a, b = getattr(state, name), getattr(back, name)
        assert a.tobytes() == b.tobytes(), name
    assert np.array_equal(back.targets, state.targets, equal_nan=True)
    assert back.contact_bodies == state.contact_bodies
    assert (back.time, back.index, back.robot, back.force_closure) == (
        1.234,
        7,
        "wonik_allegro",
        True,
    )
    assert back.grasp_epsilon == state.grasp_epsilon


def test_empty_contacts_and_no_object(rng):
    state = SimState(0.0, 0, "r", ("a",), [0.0], [0.0], [np.nan])
    assert state.num_contacts == 0
    assert state.object_pose.shape == (0,)
    back = SimState.from_record(state.to_record())
    assert back.contact_positions.shape == (0, 3)


def test_arrays_are_read_only_and_accessors(rng):
    state = make_state(rng)
    with pytest.raises(ValueError):
        state.qpos[0] = 1.0
    assert state.joint("b") == state.qpos[1]
    assert state.as_dict() == {"a": state.qpos[0], "b": state.qpos[1]}
    with pytest.raises(SimulationError, match=r"no joint 'c'.*valid: a, b"):
        state.joint("c")


def test_bad_shapes_and_records(rng):
    with pytest.raises(SimulationError, match=r"qpos must have shape \(2,\)"):
        SimState(0.0, 0, "r", ("a", "b"), [0.0], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(SimulationError, match=r"contact_forces must have shape \(1, 3\)"):
        SimState(
            0.0,
            0,
            "r",
            ("a",),
            [0.0],
            [0.0],
            [0.0],
            contact_positions=np.zeros((1, 3)),
            contact_normals=np.zeros((1, 3)),
            contact_forces=np.zeros((2, 3)),
            contact_distances=np.zeros(1),
            contact_bodies=("x",),
        )
    rec = make_state(rng).to_record()
    del rec["qpos"]
    with pytest.raises(RecordingError, match="not a SimState record"):
        SimState.from_record(rec)
    rec = make_state(rng).to_record()
    rec["joint_names"] = ["a"]
    with pytest.raises(RecordingError, match="bad SimState record"):
        SimState.from_record(rec)
