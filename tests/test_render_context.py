"""Renders stay correct when another MuJoCo renderer (e.g. the simulation's) ran between."""

from __future__ import annotations

import mujoco
import numpy as np

from handbridge.render.source import SyntheticSource


def test_other_renderer_does_not_corrupt_synthetic_frames() -> None:
    with SyntheticSource(sequence="waving", frames=2) as src:
        before = src.render_frame(0).left
        m = mujoco.MjModel.from_xml_string(
            '<mujoco><worldbody><light pos="0 0 1"/><geom type="sphere" size=".1"/>'
            '<camera name="c" pos="0 0 1"/></worldbody></mujoco>'
        )
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        with mujoco.Renderer(m, 240, 320) as other:
            other.update_scene(d, "c")
            other.render()
            after = src.render_frame(0).left
    assert np.array_equal(before, after)
