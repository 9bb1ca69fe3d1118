"""The shared command-line pieces of `handbridge.commands.options`."""

from __future__ import annotations

import argparse

import pytest

from handbridge.commands import options
from handbridge.hand.joints import SIDES


def _sub() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    root = argparse.ArgumentParser(prog="handbridge")
    return root, root.add_subparsers(dest="command")


def _run(args: argparse.Namespace) -> int:
    return 7


def test_add_command_wires_func_and_keeps_line_breaks() -> None:
    root, sub = _sub()
    text = options.CommandHelp(
        help="one line", description="first line\n  second, indented", epilog="e.g.:\n  x y"
    )
    p = options.add_command(sub, "thing", _run, text)
    args = root.parse_args(["thing"])
    assert args.func(args) == 7
    shown = p.format_help()
    assert "first line\n  second, indented" in shown
    assert "e.g.:\n  x y" in shown
    assert "one line" in root.format_help()


def test_side_option_takes_the_sides_and_refuses_others() -> None:
    p = argparse.ArgumentParser()
    options.side_option(p)
    assert p.parse_args([]).side == "right"
    assert p.parse_args(["--side", "left"]).side == "left"
    assert tuple(p._option_string_actions["--side"].choices) == SIDES
    with pytest.raises(SystemExit):
        p.parse_args(["--side", "middle"])


def test_report_out_and_seed_options() -> None:
    p = argparse.ArgumentParser()
    options.report_options(p, "print as JSON")
    options.out_option(p, "where")
    options.seed_option(p, default=7)
    a = p.parse_args(["--out", "x.npz", "--json"])
    assert (a.json, a.quiet, str(a.out), a.seed) == (True, False, "x.npz", 7)
    assert p._option_string_actions["--json"].help == "print as JSON"
    with pytest.raises(SystemExit):
        p.parse_args([])  # --out is required
