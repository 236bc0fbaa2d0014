"""``edge synth`` on the command line."""

from __future__ import annotations

import pytest

from edge.cli import main


@pytest.mark.parametrize("args, message", [
    (["--corridors", "0"], "corridors=0"),
    (["--corridors", "two"], "--corridors 'two': expected an integer"),
    (["--passes", "1.5"], "--passes '1.5'"),
    (["--scale", "huge"], "scale='huge': expected one of mini, paper"),
    (["--size", "1280"], "--size '1280': expected WIDTHxHEIGHT"),
    (["--lengths", "ten"], "--lengths 'ten'"),
    (["--seed", "-3"], "seed=-3"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, args, message):
    status = main(["synth", "--out", str(tmp_path / "s"), *args])
    err = capsys.readouterr().err
    assert status == 1
    assert err.startswith("edge: error: ") and message in err
    assert "Traceback" not in err


def test_unwritable_output_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["synth", "--out", str(blocker / "site"), "--corridors", "1", "--passes", "1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error: output directory") and "Traceback" not in err


def test_makes_a_small_site_with_a_preview(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("EDGE_PROGRESS", "0")
    out = tmp_path / "s"
    status = main(["synth", "--out", str(out), "--corridors", "1", "--passes", "2", "--lengths", "4",
                   "--size", "104x58", "--jobs", "1", "--preview"])
    assert status == 0
    assert (out / "passes" / "C1" / "C1_P02.pass").is_dir()
    assert (out / "preview_C1.png").is_file()
    assert "2 passes" in capsys.readouterr().out


def test_help_mentions_the_layout(capsys):
    with pytest.raises(SystemExit):
        main(["synth", "--help"])
    assert "site.json" in capsys.readouterr().out
