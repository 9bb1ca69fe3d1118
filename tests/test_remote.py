"""`follow`: the simulation end of the bridge, with a scripted subscriber."""

from __future__ import annotations

import time
from types import SimpleNamespace

from handbridge.remote import follow


class _LateSubscriber:
    """Says nothing for ``silence`` seconds (a publisher still starting), then sends
    ``n`` commands."""

    def __init__(self, silence: float, n: int):
        self.start = time.monotonic()
        self.silence = silence
        self.left = n
        self.accepted = 0
        self.auth_failures: dict[str, int] = {}

    def receive(self, timeout: float = 1.0) -> SimpleNamespace | None:
        if time.monotonic() - self.start < self.silence or self.left == 0:
            time.sleep(min(timeout, 0.02))
            return None
        self.left -= 1
        self.accepted += 1
        return SimpleNamespace(kind="command", value=self.left)


class _Simulation:
    def __init__(self) -> None:
        self.steps: list[object] = []

    def step(self, command: object) -> None:
        self.steps.append(command)


def test_a_publisher_slower_to_start_than_idle_is_waited_for() -> None:
    # the first message comes after 3x the idle time: the idle clock starts with it
    sim = _Simulation()
    sub = _LateSubscriber(silence=0.6, n=5)
    result = follow(sub, sim, peer="tcp://127.0.0.1:1", frames=5, idle=0.2, first_wait=5.0)
    assert result.applied == 5 and len(sim.steps) == 5


def test_idle_counts_from_the_last_message_once_one_came() -> None:
    sim = _Simulation()
    sub = _LateSubscriber(silence=0.0, n=3)
    t0 = time.monotonic()
    result = follow(sub, sim, peer="tcp://127.0.0.1:1", frames=10, idle=0.2, first_wait=30.0)
    assert result.applied == 3
    assert time.monotonic() - t0 < 5.0  # the long first wait no longer applies


def test_no_publisher_ends_after_the_longer_of_idle_and_first_wait() -> None:
    sub = _LateSubscriber(silence=60.0, n=1)
    t0 = time.monotonic()
    result = follow(sub, _Simulation(), peer="x", frames=1, idle=0.1, first_wait=0.4)
    waited = time.monotonic() - t0
    assert result.applied == 0 and 0.4 <= waited < 5.0
