"""The ``handbridge`` command: parses argv and calls the library, nothing more.

Each group of subcommands lives in one module of `handbridge.commands` with a
``register(subparsers)`` function; this module only assembles them and maps errors to
exit codes: a `HandbridgeError` is one line and `EXIT_ERROR`, an unexpected exception one
"internal error" line and `EXIT_INTERNAL` (distinct from argparse's usage errors, 2).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import traceback
import warnings
from collections.abc import Sequence
from pathlib import Path

from handbridge.errors import HandbridgeError

COMMAND_MODULES: tuple[str, ...] = (
    "calib",
    "hand",
    "render",
    "vision",
    "retarget",
    "demo",
    "teleop",
    "capture",
    "bridge",
    "batch",
)
"""Modules of `handbridge.commands`, in the order their subcommands appear in --help."""
EXIT_ERROR = 1
"""Exit code of a refused input or a failed run (a `HandbridgeError`: one line)."""
EXIT_USAGE = 2
"""Exit code of a command line argparse rejects (and of no subcommand)."""
EXIT_INTERNAL = 3
"""Exit code of an unexpected exception (a bug): one "internal error" line."""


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
        return EXIT_USAGE
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            code = func(args)
    except HandbridgeError as exc:
        print(f"handbridge {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except MemoryError:
        print(
            f"handbridge {args.command}: error: out of memory (ask for less: fewer frames, a "
            "smaller input)",
            file=sys.stderr,
        )
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`handbridge ... | head`): stop quietly, as Unix tools do.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as exc:  # a bug, not bad input: one line, its own exit code
        where = _origin(exc)
        print(
            f"handbridge {args.command}: internal error: {type(exc).__name__}: "
            f"{_one_line(exc)}{where} (please report it; -v shows the traceback)",
            file=sys.stderr,
        )
        if args.verbose:
            traceback.print_exc()
        return EXIT_INTERNAL
    return int(code or 0)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:2000] + ("..." if len(text) > 2000 else "")


def _origin(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return ""
    last = frames[-1]
    return f" at {Path(last.filename).name}:{last.lineno}"


def _one_line_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: object = None,
    line: str | None = None,
) -> None:
    print(f"warning: {' '.join(str(message).split())}", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
