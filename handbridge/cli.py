"""The ``handbridge`` command: parses argv and calls the library, nothing more.

Each group of subcommands lives in one module of `handbridge.commands` with a
``register(subparsers)`` function; this module only assembles them and maps errors to
exit codes.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from handbridge.errors import HandbridgeError

COMMAND_MODULES: tuple[str, ...] = (
    "calib",
    "hand",
    "render",
    "vision",
    "retarget",
    "pipeline",
    "batch",
)
"""Modules of `handbridge.commands`, in the order their subcommands appear in --help."""


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="handbridge",
        description=(
            "Binocular bare-hand tracking, closed-form human hand IK and retargeting "
            "onto MuJoCo robot hands."
        ),
        epilog="example: handbridge demo   (the synthetic closed loop, no arguments needed)",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"handbridge.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``handbridge`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(levelname)s %(name)s: %(message)s",
    )
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        code = func(args)
    except HandbridgeError as exc:
        print(f"handbridge {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`handbridge ... | head`): stop quietly, as Unix tools do.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
