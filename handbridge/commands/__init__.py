"""Subcommands of the ``handbridge`` CLI, one module per stage.

Each module exposes ``register(subparsers)``, which adds its subcommands with ``--help``
text and an example, and sets ``func`` to a handler ``(argparse.Namespace) -> int``.
Handlers parse nothing themselves beyond argparse, call the library, and own the terminal
(tables, progress bars, JSON output). Modules that need MuJoCo rendering call
`handbridge.glbackend.select_gl_backend` before importing anything that imports mujoco.
"""
