"""What several commands' parsers share: the way a command is added, and common options.

`add_command` adds a subcommand that says its `CommandHelp` (description and examples
printed with their line breaks); the ``*_option`` functions add an option that several
commands take, with the same flags, type and default everywhere (the help text may say
what it means for the command).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from handbridge.hand.joints import SIDES

RAW = argparse.RawDescriptionHelpFormatter
"""Help formatter of every command: description and epilog printed as written."""


class CommandHelp(NamedTuple):
    """What a command's ``--help`` says, apart from its options."""

    help: str
    """One line in the list of commands."""
    description: str | None = None
    """What the command does (printed with its line breaks); None: nothing."""
    epilog: str | None = None
    """Examples (printed with their line breaks); None: nothing."""


def add_command(
    sub: argparse._SubParsersAction[Any],
    name: str,
    func: Callable[[argparse.Namespace], int],
    text: CommandHelp,
) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` that runs ``func`` and says ``text`` in its help."""
    parser = sub.add_parser(
        name,
        help=text.help,
        description=text.description,
        epilog=text.epilog,
        formatter_class=RAW,
    )
    parser.set_defaults(func=func)
    return parser


def side_option(
    p: argparse.ArgumentParser, default: str | None = "right", help: str | None = None
) -> None:
    """``--side right|left``: which hand."""
    p.add_argument("--side", choices=SIDES, default=default, help=help)


def robot_option(p: argparse.ArgumentParser, help: str) -> None:
    """``--robot NAME``, by default the Allegro hand."""
    p.add_argument("--robot", default="allegro", help=help)


def seed_option(p: argparse.ArgumentParser, help: str | None = None, default: int = 0) -> None:
    """``--seed N``: the seed of what the command renders or samples."""
    p.add_argument("--seed", type=int, default=default, help=help)


def out_option(p: argparse.ArgumentParser, help: str) -> None:
    """``--out PATH`` (required): what the command writes."""
    p.add_argument("--out", type=Path, required=True, help=help)


def json_option(p: argparse.ArgumentParser, help: str = "print the summary as JSON") -> None:
    """``--json``: print the command's result as JSON instead of text."""
    p.add_argument("--json", action="store_true", help=help)


def quiet_option(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar."""
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def report_options(
    p: argparse.ArgumentParser, json_help: str = "print the summary as JSON"
) -> None:
    """``--json`` and ``--quiet``: how a command that runs for a while reports."""
    json_option(p, json_help)
    quiet_option(p)
