"""The README's two quick-start commands are what CI runs, and their runner is in place."""

from __future__ import annotations

import os
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _quick_start_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    section = text[text.index("## Quick start") : text.index("## The CLI")]
    return re.findall(r"```bash\n(.+)\n```", section)


def test_readme_has_two_one_line_commands() -> None:
    demo, test = _quick_start_commands()
    assert demo == "bash .ci/setup && .ci/py -m handbridge demo"
    assert test.startswith("bash .ci/setup --test && ") and test.endswith("-m pytest -q")


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    _, test = _quick_start_commands()
    lines = (REPO / ".ci" / "run").read_text().splitlines()
    commands = [line for line in lines if line and not line.startswith("#")]
    assert commands[-1] == test


def test_runner_scripts_are_executable() -> None:
    for name in ("py", "run", "setup"):
        assert os.access(REPO / ".ci" / name, os.X_OK), name
