"""Every script in examples/ runs to completion (small frame counts)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import require_menagerie

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = {
    "synthetic_loop.py": ["--frames", "6"],
    "video_to_robot.py": ["--frames", "6"],
    "live_teleop.py": ["--fake", "--frames", "6"],
    "capture_and_export.py": ["--frames", "5"],
    "bridge.py": ["--frames", "20"],
}
EXPECT = {
    "synthetic_loop.py": "latency frame -> command",
    "video_to_robot.py": "hand in",
    "live_teleop.py": "pairing:",
    "capture_and_export.py": "exported 2 demos",
    "bridge.py": "simulator exited with 0",
}


def test_every_example_is_tested() -> None:
    assert sorted(p.name for p in (REPO / "examples").glob("*.py")) == sorted(EXAMPLES)


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_example_runs(name: str, tmp_path: Path) -> None:
    require_menagerie()
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    done = subprocess.run(
        [sys.executable, str(REPO / "examples" / name), *EXAMPLES[name]],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=180,
        check=False,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    assert EXPECT[name] in done.stdout, done.stdout[-2000:]
