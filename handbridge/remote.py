"""The far end of the bridge: a simulation driven by a publisher's robot commands.

`handbridge serve` publishes commands (`handbridge.io.bridge.Publisher`); `follow` reads
them from a `Subscriber` and steps a `HandSimulation` with every valid one, counting what
it applied and what the simulation refused (a valid command for another robot).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from handbridge.errors import BridgeError, HandbridgeError

STEP_TIMES_KEPT = 10_000
"""Step durations kept for the median; the older half is dropped beyond this."""


def auth_failure_text(peer: str, failures: dict[str, int]) -> str:
    """One line saying why the handshakes with ``peer`` failed (count per cause)."""
    from handbridge.io.bridge import HANDSHAKE_FAILURES

    why = "; ".join(f"{n}x {HANDSHAKE_FAILURES.get(k, k)}" for k, n in sorted(failures.items()))
    return f"authentication with {peer} failed: {why}"


@dataclass(frozen=True)
class FollowResult:
    """What following a publisher did."""

    applied: int
    """Commands the simulation stepped with."""
    rejected: int
    """Valid commands the simulation refused (another robot's joints?)."""
    step_median: float
    """Median duration of one simulation step [s] (nan when none ran)."""
    interrupted: bool
    """Stopped by Ctrl-C rather than by ``frames`` or ``idle``."""


def follow(
    subscriber: Any,
    simulation: Any,
    *,
    peer: str,
    frames: int | None = None,
    idle: float = 5.0,
    first_wait: float = 0.0,
    on_step: Callable[[], None] | None = None,
    on_reject: Callable[[HandbridgeError], None] | None = None,
) -> FollowResult:
    """Step ``simulation`` with every command ``subscriber`` receives.

    Args:
        subscriber: a `Subscriber` of ``command`` (and ``heartbeat``) messages.
        simulation: the `HandSimulation` to drive.
        peer: the publisher's endpoint as the user gave it (for the error message).
        frames: stop after this many applied commands (None: no limit).
        idle: stop after this long without any message [s], once one has come.
        first_wait: wait at least this long [s] for the first message: a publisher
            that is still starting (fetching robot models, compiling its kernels) says
            nothing for a while, and the idle clock must not run out on it.
        on_step: called after each applied command (e.g. to render a video frame).
        on_reject: called with the error of each refused command.

    Raises:
        BridgeError: the handshake with the publisher failed before any valid message.
    """
    applied = rejected = 0
    steps: list[float] = []
    interrupted = False
    try:
        last = time.monotonic()
        limit = max(idle, first_wait)  # until the publisher has said something
        while frames is None or applied < frames:
            message = subscriber.receive(timeout=0.2)
            failures = subscriber.auth_failures
            if failures and subscriber.accepted == 0:
                raise BridgeError(auth_failure_text(peer, failures))
            if message is None:
                if time.monotonic() - last > limit:
                    break
                continue
            last = time.monotonic()
            limit = idle
            if message.kind != "command":
                continue
            t0 = time.perf_counter()
            try:
                simulation.step(message.value)
            except HandbridgeError as exc:  # valid, but not for this robot: count, go on
                rejected += 1
                if on_reject is not None:
                    on_reject(exc)
                continue
            steps.append(time.perf_counter() - t0)
            if len(steps) > STEP_TIMES_KEPT:
                del steps[: STEP_TIMES_KEPT // 2]
            applied += 1
            if on_step is not None:
                on_step()
    except KeyboardInterrupt:
        interrupted = True
    return FollowResult(
        applied=applied,
        rejected=rejected,
        step_median=float(np.median(steps)) if steps else math.nan,
        interrupted=interrupted,
    )
