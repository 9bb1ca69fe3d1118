"""The ``handbridge`` command as a whole: every subcommand has help with an example."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from handbridge.cli import build_parser, main


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    found: dict[str, argparse.ArgumentParser] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found[name] = sub
                for inner, subsub in _subcommands(sub).items():
                    found[f"{name} {inner}"] = subsub
    return found


def test_no_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "handbridge" in capsys.readouterr().out


def test_every_subcommand_has_help_with_an_example() -> None:
    subs = _subcommands(build_parser())
    assert subs, "the CLI registers no subcommands"
    for name, sub in subs.items():
        if _subcommands(sub):
            continue  # a group: its leaves are checked
        text = sub.format_help()
        assert "example" in text.lower(), f"`handbridge {name} --help` shows no example"


def test_module_entry_point_runs() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "handbridge", "--help"], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0
    assert "COMMAND" in done.stdout
