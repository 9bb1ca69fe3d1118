"""The simulated robot hand shown live in MuJoCo's passive viewer (`mujoco.viewer`).

`ViewerSink` is a pipeline sink: after each frame it syncs the viewer with the
simulation's ``MjData`` (the viewer draws from its own copy, so the simulation keeps
stepping in the caller's thread). Closing the window ends the run cleanly: the sink's
``stop_reason`` tells `handbridge.pipeline.Pipeline.run` to stop after that frame, and
everything already recorded by the other sinks is kept.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from handbridge.closing import Closeable
from handbridge.errors import SimulationError


def has_display() -> bool:
    """Whether an X11 or Wayland display is available for a window."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


CLUTCH_KEY = 96
"""GLFW key code of the clutch key in the viewer: the backtick/grave key, which the
MuJoCo viewer itself does not use."""


def _launch_passive(model: Any, data: Any, on_key: Callable[[int], None] | None = None) -> Any:
    import mujoco.viewer

    return mujoco.viewer.launch_passive(model, data, key_callback=on_key)


class ViewerSink(Closeable):
    """Keeps a passive MuJoCo viewer in step with a `HandSimulation`.

    Args:
        simulation: has ``model`` and ``data`` (MuJoCo ``MjModel`` / ``MjData``).
        launch: opens the viewer, ``(model, data) -> handle`` with ``is_running()``,
            ``sync()`` and ``close()``; `mujoco.viewer.launch_passive` by default.
        clutch: toggled by `CLUTCH_KEY` in the viewer (``clutch(engaged)``, e.g. a
            `handbridge.retarget.teleop_safety.WristFollower`): while engaged the robot hand stays
            and the human may move; on release the workspace re-centres.

    Raises:
        SimulationError: the viewer cannot open (no display, no OpenGL window system);
            the message says how to run without it.
    """

    def __init__(
        self,
        simulation: Any,
        launch: Callable[[Any, Any], Any] | None = None,
        clutch: Any = None,
    ):
        self.clutch = clutch
        try:
            if launch is not None:
                self.viewer: Any = launch(simulation.model, simulation.data)
            else:
                m, d = simulation.model, simulation.data
                self.viewer = (
                    _launch_passive(m, d, self.key) if clutch is not None else _launch_passive(m, d)
                )
        except Exception as exc:  # GLFW / display errors surface as several types
            raise SimulationError(
                f"cannot open the MuJoCo viewer ({exc}); run with --viewer off to write a "
                "video instead"
            ) from exc
        self.frames = 0
        self.stop_reason: str | None = None

    def key(self, keycode: int) -> None:
        """The viewer's key callback: `CLUTCH_KEY` toggles the clutch."""
        if keycode == CLUTCH_KEY and self.clutch is not None:
            self.clutch.clutch(not self.clutch.clutched)

    def consume(self, result: Any) -> None:
        """Show this frame's simulation state; note a closed window as the stop reason."""
        if self.viewer is None or self.stop_reason is not None:
            return
        if not self.viewer.is_running():
            self.stop_reason = "the viewer window was closed"
            return
        self.viewer.sync()
        self.frames += 1

    def close(self) -> None:
        """Close the viewer window; idempotent."""
        if self.viewer is not None:
            viewer, self.viewer = self.viewer, None
            viewer.close()


__all__ = ["ViewerSink", "has_display"]
