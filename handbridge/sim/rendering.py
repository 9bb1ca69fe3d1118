"""Offscreen renderers of a compiled scene, made once per image size."""

from __future__ import annotations

import mujoco

from handbridge.errors import SimulationError


def cached_renderer(
    model: mujoco.MjModel,
    renderers: dict[tuple[int, int], mujoco.Renderer],
    width: int,
    height: int,
) -> mujoco.Renderer:
    """The offscreen renderer of `model` for (width, height) from `renderers`, made and
    cached there on first use (offscreen buffer grown to fit, no multisampling, shadows,
    reflections and skybox off).

    Raises:
        SimulationError: no GL context could be made.
    """
    renderer = renderers.get((width, height))
    if renderer is None:
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        model.vis.quality.offsamples = 0
        try:
            renderer = mujoco.Renderer(model, height, width)
        except Exception as exc:  # MuJoCo raises FatalError / RuntimeError without GL
            raise SimulationError(
                f"cannot create an offscreen renderer ({exc}); call "
                "handbridge.glbackend.select_gl_backend() before importing mujoco"
            ) from None
        flags = renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        renderers[(width, height)] = renderer
    return renderer


__all__ = ["cached_renderer"]
