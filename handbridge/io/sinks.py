"""The pipeline's sinks: a capture writer, the network bridge, the ground-truth scorer.

Each takes one `handbridge.pipeline.FrameResult` per frame through ``consume`` (the
`handbridge.pipeline.Sink` protocol); the video sinks are in `handbridge.io.video`, the
viewer in `handbridge.io.viewer`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from handbridge.pipeline import StageSummary, StageTimes

if TYPE_CHECKING:
    from handbridge.pipeline import FrameResult


class CaptureSink:
    """Writes every frame result into a capture (`handbridge.io.capture.CaptureWriter`).

    Per frame: both camera images (unless the writer's config turns them off), the
    observation, the pose (when there is one), the command sent to the robot, the
    simulation state, and a ``/pipeline/frame`` record of timings [s], latency [s] and
    the safety mode. Closing the sink closes the writer (summary and footer).
    """

    def __init__(self, writer: Any):
        self.writer = writer

    def consume(self, result: FrameResult) -> None:
        from handbridge.io import capture as rec

        w, t, i = self.writer, result.t, result.index
        w.write_frame(result.frame)
        if result.observation is not None:
            w.write_value(rec.TOPIC_OBSERVATION, result.observation, t, i)
        if result.pose is not None:
            w.write_value(rec.TOPIC_POSE, result.pose, t, i)
        if result.command is not None:
            w.write_value(rec.TOPIC_COMMAND, result.command, t, i)
        if result.state is not None:
            w.write_value(rec.TOPIC_STATE, result.state, t, i)
        w.write_record(
            rec.TOPIC_FRAME,
            {
                "index": i,
                "t": t,
                "has_hand": result.pose is not None,
                "safety": result.safety,
                "wrist": None if result.wrist is None else result.wrist.mode,
                "latency": result.latency,
                "timings": dict(result.timings),
            },
            t,
            i,
        )

    def close(self) -> None:
        self.writer.close()


class PublisherSink:
    """Publishes poses and commands on the network bridge (`handbridge.io.bridge`).

    A frame with a command publishes it (kind "command"); with a pose, the pose too; a
    frame with neither publishes a heartbeat, so subscribers can tell a lost hand from a
    dead link.
    """

    def __init__(self, publisher: Any, *, poses: bool = True):
        self.publisher = publisher
        self.poses = poses

    def consume(self, result: FrameResult) -> None:
        p, t, i = self.publisher, result.t, result.index
        if self.poses and result.pose is not None:
            p.publish("pose", result.pose, t, i)
        if result.command is not None:
            p.publish("command", result.command, t, i)
        elif result.pose is None:
            p.publish("heartbeat", {}, t, i)

    def close(self) -> None:
        self.publisher.close()


class TruthScorer:
    """Scores every stage against the renderer's ground truth (a sink).

    Per frame with ``frame.truth`` (a `handbridge.render.GroundTruth`): fingertip error of
    the observation [m] (tips measured this frame, and all tips), palm position [m] and
    orientation [rad] errors, joint angle error of the pose [rad] (mean absolute over the
    20 joints), keypoint error of the recovered skeleton [m] (mean over 21), and the
    retargeter's fingertip error [m]. Values go to fixed-size buffers (`StageTimes`).
    """

    METRICS: tuple[str, ...] = (
        "tip_error_seen",
        "tip_error_all",
        "palm_position",
        "palm_rotation",
        "joint_angles",
        "keypoints",
        "robot_tips",
    )

    def __init__(self, ik: Any, capacity: int = 8192):
        self.ik = ik
        self.values = StageTimes(capacity)
        self.frames = 0
        self.detected = 0

    def consume(self, result: FrameResult) -> None:
        truth = result.frame.truth
        if truth is None:
            return
        self.frames += 1
        obs, pose, add = result.observation, result.pose, self.values.add
        if obs is not None and obs.has_hand:
            self.detected += 1
            err = np.linalg.norm(np.asarray(obs.tips) - np.asarray(truth.tips_left), axis=1)
            seen = np.asarray(obs.tips_seen, dtype=bool) & np.isfinite(err)
            for e in err[seen]:
                add("tip_error_seen", float(e))
            for e in err[np.isfinite(err)]:
                add("tip_error_all", float(e))
            palm = np.asarray(obs.palm_pose, dtype=float)
            true_palm = np.asarray(truth.wrist_pose_left, dtype=float)
            if np.isfinite(palm).all():
                add("palm_position", float(np.linalg.norm(palm[:3, 3] - true_palm[:3, 3])))
                r = palm[:3, :3].T @ true_palm[:3, :3]
                add("palm_rotation", float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))
        if pose is not None:
            add("joint_angles", float(np.mean(np.abs(pose.angles - truth.pose.angles))))
            kp = np.asarray(self.ik.model(pose.side).forward(pose))
            add("keypoints", float(np.mean(np.linalg.norm(kp - truth.keypoints_left, axis=1))))
        command = result.raw_command
        if command is not None and not command.held:
            for e in np.asarray(command.tip_errors, dtype=float):
                if np.isfinite(e):
                    add("robot_tips", float(e))

    def close(self) -> None:
        """Nothing to release."""

    def summary(self) -> dict[str, StageSummary]:
        """Metric -> median, p95, mean over the scored frames (tips: over tips)."""
        return {m: self.values.summary(m) for m in self.METRICS if m in self.values.stages()}


__all__ = ["CaptureSink", "PublisherSink", "TruthScorer"]
