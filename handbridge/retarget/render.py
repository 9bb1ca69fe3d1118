"""Offscreen video of a robot hand following retargeted joint targets (for inspection)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from handbridge.errors import RenderError
from handbridge.retarget.robot import RobotHand


def render_commands(
    robot: RobotHand,
    q: ArrayLike,
    path: str | Path,
    palm_body: str = "",
    size: tuple[int, int] = (480, 360),
    fps: float = 30.0,
) -> Path:
    """Render poses ``q (N, n)`` [rad] of ``robot`` to an mp4 at ``path`` (width, height).

    Raises:
        RenderError: No offscreen GL backend, or the video cannot be written.
    """
    from handbridge.glbackend import select_gl_backend

    select_gl_backend()
    import cv2
    import mujoco

    qs = np.asarray(q, dtype=float)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = copy.copy(robot.model)  # the view settings below must not leak into the robot
    model.vis.quality.offsamples = 0
    model.vis.headlight.ambient[:] = 0.45
    model.vis.headlight.diffuse[:] = 0.7
    data = mujoco.MjData(model)
    width, height = size
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter.fourcc(*"mp4v"), fps, (width, height))
    if not writer.isOpened():
        raise RenderError(f"cannot write video {out}")
    palm = robot.body_id(palm_body) if palm_body else 1
    cam = mujoco.MjvCamera()
    try:
        with mujoco.Renderer(model, height, width) as renderer:
            robot.qpos_from_q(qs[0], data.qpos)
            mujoco.mj_kinematics(model, data)
            cam.lookat[:] = data.xpos[palm] + data.xmat[palm].reshape(3, 3) @ [0, 0, 0.06]
            cam.distance = 0.45
            cam.azimuth, cam.elevation = 150.0, -25.0
            for row in qs:
                robot.qpos_from_q(row, data.qpos)
                mujoco.mj_kinematics(model, data)
                renderer.update_scene(data, cam)
                writer.write(cv2.cvtColor(renderer.render(), cv2.COLOR_RGB2BGR))
    except mujoco.FatalError as exc:
        raise RenderError(f"offscreen rendering failed: {exc}") from None
    finally:
        writer.release()
    return out


__all__ = ["render_commands"]
