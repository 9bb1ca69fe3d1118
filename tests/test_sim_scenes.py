"""The scene registry: every scene compiles, objects are where and what they claim."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from handbridge.errors import SimulationError
from handbridge.sim import SCENES, load_scene
from handbridge.sim.scenes import OBJECT_PREFIX, scenes_dir


@pytest.mark.parametrize("name", sorted(SCENES))
def test_every_scene_compiles_with_its_object(name):
    model = load_scene(name).compile()
    info = SCENES[name]
    free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    assert len(free) == (info.object_file is not None)
    assert model.opt.timestep <= 0.002
    assert (
        (model.body("table").id > 0)
        if info.table
        else all(model.body(b).name != "table" for b in range(model.nbody))
    )
    if free:
        assert model.joint(free[0]).name == OBJECT_PREFIX + "object_joint"
        body = model.body(OBJECT_PREFIX + "object")
        assert 0.05 < body.subtreemass[0] < 0.5  # [kg]
        # The object rests on the table top (z = 0.40 m) without penetration.
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        gid = np.flatnonzero(model.geom_bodyid == body.id)
        bottom = min(data.geom_xpos[g][2] - model.geom_rbound[g] for g in gid)
        assert bottom <= 0.40 + 1e-6
        assert all(data.contact.dist[: data.ncon] > -1e-3)


def test_unknown_scene_lists_the_valid_ones():
    with pytest.raises(
        SimulationError, match=r"unknown scene 'kitchen'; valid: .*'cylinder'.*'mug'"
    ):
        load_scene("kitchen")


def test_scene_from_a_path(tmp_path):
    path = tmp_path / "mine.xml"
    path.write_text("<mujoco><worldbody><site name='hand_mount'/></worldbody></mujoco>")
    assert load_scene(path).compile().nsite == 1
    with pytest.raises(SimulationError, match="scene file not found"):
        load_scene(tmp_path / "none.xml")


def test_scene_files_exist():
    for info in SCENES.values():
        if info.object_file:
            assert (scenes_dir() / info.object_file).is_file()
    assert (scenes_dir() / "table.xml").is_file()
