"""The video of the two-hand loop: the left camera with both hands' tips, and both robots.

`PairVideoSink` takes `handbridge.pipeline_bimanual.BimanualResult`s and writes one MP4
frame each: on the left the left camera image with each tracked hand's fingertips
(projected from 3D; the left hand blue, the right red, an unseen tip hollow) and its
safety mode; on the right the pair simulation rendered with both robot hands. Written
on the caller's thread (the robot panel must show that frame's state).

Units: pixels.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import ConfigError, RecordingError

COLOURS = ((255, 128, 0), (0, 0, 255))
"""BGR colour of each hand's marks (hand 0 left: blue, hand 1 right: red)."""


class PairVideoSink:
    """Writes the two-hand demo video (``mp4v``).

    Args:
        path: the ``.mp4`` to write (replaced if it exists).
        rig: the `StereoRig` (projects the tips into the left image).
        simulation: the `PairSimulation` to render (None: the camera panel only).
        fps: frame rate of the file [Hz].
        panel: (width, height) of each panel [px].

    Raises:
        RecordingError: the folder does not exist or OpenCV cannot open the writer.
    """

    def __init__(
        self,
        path: str | Path,
        rig: Any,
        simulation: Any = None,
        fps: float = 15.0,
        panel: tuple[int, int] = (480, 360),
    ) -> None:
        import cv2

        w, h = (int(v) for v in panel)
        if w < 16 or h < 16:
            raise ConfigError(f"panel must be at least 16x16 px; got {w}x{h}")
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise RecordingError(f"folder {str(self.path.parent)!r} for the video does not exist")
        self.rig, self.simulation, self.panel = rig, simulation, (w, h)
        panels = 1 if simulation is None else 2
        self.size = (w * panels, h)
        self._writer: Any = cv2.VideoWriter(
            str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), float(fps), self.size
        )
        if not self._writer.isOpened():
            raise RecordingError(f"OpenCV cannot write an mp4v video to {str(self.path)!r}")
        self.frames = 0

    def _camera(self, result: Any) -> np.ndarray:
        import cv2

        image = np.ascontiguousarray(result.frame.left).copy()
        sx = self.panel[0] / image.shape[1]
        sy = self.panel[1] / image.shape[0]
        image = cv2.resize(image, self.panel, interpolation=cv2.INTER_AREA)
        for h, obs in enumerate(result.observation.hands):
            if not obs.has_hand:
                continue
            tips = np.asarray(obs.tips, dtype=float)
            ok = np.isfinite(tips).all(axis=1)
            if not ok.any():
                continue
            uv, _ = self.rig.project(tips[ok])
            seen = np.asarray(obs.tips_seen, dtype=bool)[ok]
            for (u, v), s in zip(np.asarray(uv), seen, strict=True):
                p = (round(float(u) * sx), round(float(v) * sy))
                cv2.circle(image, p, 4, COLOURS[h], -1 if s else 1, cv2.LINE_AA)
        text = (
            f"#{result.index}  left {result.safety[0]}  right {result.safety[1]}  "
            f"between {result.command.between * 1e3:.2f} mm"
        )
        cv2.putText(image, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1)
        return image

    def consume(self, result: Any) -> None:
        """Write one frame."""
        panels = [self._camera(result)]
        if self.simulation is not None:
            rgb = self.simulation.render(*self.panel)
            panels.append(np.ascontiguousarray(rgb[..., ::-1]))
        self._writer.write(np.hstack(panels))
        self.frames += 1

    def close(self) -> None:
        """Finish the file (safe to call twice)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None


__all__ = ["COLOURS", "PairVideoSink"]
