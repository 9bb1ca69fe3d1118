"""CLI subcommands of this stage (being written; registers nothing yet)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: argparse._SubParsersAction[Any]) -> None:
    """Add this stage's subcommands to the handbridge parser."""
