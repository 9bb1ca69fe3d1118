"""The kernel warm-up drives the real stages (so it breaks when their API changes)."""

from __future__ import annotations

import pytest
from conftest import require_menagerie

from handbridge.errors import ConfigError
from handbridge.warmup import main, warm_up


def test_warm_up_runs_every_task(capsys: pytest.CaptureFixture[str]) -> None:
    require_menagerie()
    assert main(["--frames", "2", "--workers", "1"]) == 0
    line = capsys.readouterr().out
    assert line.startswith("handbridge: kernels compiled in"), line
    assert "perception" in line and "robot" in line


def test_warm_up_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="workers >= 1 and frames >= 2"):
        warm_up(frames=1)
    with pytest.raises(ConfigError, match="workers >= 1"):
        warm_up(workers=0)
