"""Subcommands that hold subcommands of their own (``handbridge calib``, ``handbridge hand``)."""

from __future__ import annotations

import argparse
from typing import Any


def command_group(
    sub: argparse._SubParsersAction[Any], name: str, *, dest: str, metavar: str, **kw: Any
) -> tuple[argparse.ArgumentParser, argparse._SubParsersAction[Any]]:
    """Add the group ``name`` (``kw``: its help, description, epilog) and return it with the
    action its subcommands are added to. Given without a subcommand, the group prints its
    help and exits with 2, argparse's usage error."""
    group = sub.add_parser(name, formatter_class=argparse.RawDescriptionHelpFormatter, **kw)
    inner = group.add_subparsers(dest=dest, metavar=metavar)
    group.set_defaults(func=lambda args: _help(group))
    return group, inner


def _help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2
