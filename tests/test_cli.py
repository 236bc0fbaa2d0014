"""The command line as a user meets it: help everywhere, one-line errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from edge.cli import build_parser, command_modules, main


def _subcommand_paths(parser, prefix=()):
    """Every (sub)command path in the parser tree, e.g. ("pass", "info")."""
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield prefix + (name,)
                yield from _subcommand_paths(sub, prefix + (name,))


def test_top_level_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "usage: edge" in out


def test_every_command_module_registers_a_subcommand():
    parser = build_parser()
    paths = list(_subcommand_paths(parser))
    assert len([p for p in paths if len(p) == 1]) >= len(command_modules())


@pytest.mark.parametrize("path", list(_subcommand_paths(build_parser())), ids=" ".join)
def test_every_subcommand_has_help(path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*path, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "usage: edge " + " ".join(path) in out.replace("\n", " ").replace("  ", " ")


def test_unknown_command_is_an_argparse_error():
    proc = subprocess.run(
        [sys.executable, "-m", "edge", "no-such-command"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr


def test_edge_error_becomes_one_line(monkeypatch, capsys):
    from edge.errors import InputDataError

    parser = build_parser()

    def boom(args):
        raise InputDataError("walk.csv line 3: 'abc' is not a number; fix the row")

    args = parser.parse_args([])
    args.func = boom
    monkeypatch.setattr("edge.cli.build_parser", lambda: _Fixed(parser, args))
    assert main([]) == 1
    err = capsys.readouterr().err
    assert err == "edge: error: walk.csv line 3: 'abc' is not a number; fix the row\n"


class _Fixed:
    """A parser stand-in returning fixed parsed arguments."""

    def __init__(self, parser, args):
        self.parser, self.args = parser, args

    def parse_args(self, argv):
        return self.args

    def print_help(self):
        self.parser.print_help()
