"""The ``edge`` command line: a thin layer over the library.

Each subcommand lives in its own module ``edge/cli/cmd_<name>.py`` that
defines ``register(subparsers)``; it adds its parser and sets
``func=<callable(args) -> int>`` as a default.  Command modules must be
cheap to import: heavy libraries (NumPy, OpenCV, onnxruntime) are imported
inside the functions that use them.

Every failure a user can cause or meet ends as ``edge: error: <message>``
with exit status 1 (:mod:`edge.cli.boundary`); ``--debug`` (or
``EDGE_DEBUG=1``) re-raises it with a traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

from edge import __version__
from edge.cli.boundary import guarded


def command_modules() -> list[str]:
    """Names of the subcommand modules, ``cmd_*`` in this package, sorted."""
    here = os.path.dirname(__file__)
    return sorted(m.name for m in pkgutil.iter_modules([here]) if m.name.startswith("cmd_"))


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="edge",
        description="edge: record ground-truthed corridor passes, encode them with dense "
        "patch descriptors, and localize on-device against a SQLite index.",
    )
    parser.add_argument("--version", action="version", version=f"edge {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show full tracebacks instead of one-line errors"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in command_modules():
        module = importlib.import_module(f"edge.cli.{name}")
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``edge`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv or os.environ.get("EDGE_DEBUG") == "1"
    return guarded(lambda: _run(argv), debug=debug)


def _run(argv: list[str]) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if args.command is None else 1
    return int(args.func(args) or 0)
