"""How a command prints its result: one JSON document under ``--json``, else text.

Every command that takes `handbridge.commands.options.json_option` ends with
`print_result`, so the choice between the two forms is made in one place: the JSON form
is `handbridge.outputs.json_text` (strict JSON, never ``NaN``), the text form is the
command's own.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from typing import Any


def print_result(
    args: argparse.Namespace,
    record: Any,
    text: str | Callable[[], object],
    indent: int | None = 2,
) -> None:
    """Print ``record`` as JSON when ``--json`` was given (``args.json``), else ``text``.

    Args:
        args: the parsed command line (its ``json`` flag).
        record: the JSON-able result (see `handbridge.outputs.to_json`).
        text: the text form: a string, printed as it is, or a function that prints it
            (called only without ``--json``).
        indent: spaces per JSON nesting level; None: the document on one line.
    """
    if args.json:
        from handbridge.outputs import json_text

        print(json_text(record, indent=indent))
    elif callable(text):
        text()
    else:
        print(text)


def key_values(record: Mapping[str, Any], width: int) -> str:
    """``record`` as text: one ``key: value`` line per entry, keys right-aligned to
    ``width`` characters."""
    return "\n".join(f"{k:>{width}}: {v}" for k, v in record.items())


__all__ = ["key_values", "print_result"]
