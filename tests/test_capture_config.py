"""``edge record`` configuration: defaults, types, choices, unknown keys, overrides."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.capture.config import RecordConfig, from_dict, load, merge
from edge.errors import ConfigError

pytestmark = pytest.mark.device


def test_defaults_and_state_directory(monkeypatch):
    monkeypatch.setenv("STATE_DIRECTORY", "/var/lib/edge")
    cfg = RecordConfig()
    assert cfg.passes_dir() == Path("/var/lib/edge/passes")
    assert cfg.calibration_path() == Path("/var/lib/edge/wheel-calibration.toml")
    monkeypatch.delenv("STATE_DIRECTORY")
    assert from_dict({"output": {"dir": "/data/p"}}).passes_dir() == Path("/data/p")


def test_file_round_trip(tmp_path):
    f = tmp_path / "r.toml"
    f.write_text('[camera]\nbackend = "file"\npath = "/x.avi"\nfps = 25\n[wheel]\npin_a = 5\npin_b = "GPIO6"\n'
                 '[checks]\nntp = "refuse"\n')
    cfg = load(f)
    assert (cfg.camera.backend, cfg.camera.fps, cfg.wheel.pin_a, cfg.wheel.pin_b) == ("file", 25.0, "GPIO5", "GPIO6")
    assert cfg.checks.ntp == "refuse" and isinstance(cfg.camera.fps, float)


@pytest.mark.parametrize("data, match", [
    ({"camra": {}}, r"unknown section \[camra\].*camera"),
    ({"camera": {"framerate": 30}}, r"unknown key 'framerate' in \[camera\].*fps"),
    ({"camera": {"fps": "thirty"}}, r"\[camera\] fps = 'thirty': expected a number"),
    ({"camera": {"width": 12.5}}, r"\[camera\] width = 12.5: expected an integer"),
    ({"camera": {"backend": "webcam"}}, r"\[camera\] backend = 'webcam': expected one of v4l2"),
    ({"checks": {"ntp": "maybe"}}, r"\[checks\] ntp = 'maybe': expected one of warn, refuse, off"),
    ({"output": {"durable": 1}}, r"\[output\] durable = 1: expected true or false"),
    ({"camera": {"fps": 0}}, r"\[camera\] fps = 0.0: must be > 0"),
    ({"camera": {"backend": "file"}}, r"needs path"),
    ({"output": {"jpeg_quality": 101}}, r"jpeg_quality = 101"),
    ({"output": {"name": "{route}_{date}"}}, r"unknown placeholder 'date'.*\{route\}"),
])
def test_mistakes_are_named(data, match):
    with pytest.raises(ConfigError, match=match):
        from_dict(data)


def test_bad_toml_and_missing_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[camera\nbackend=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load(f)
    with pytest.raises(ConfigError, match="does not exist"):
        load(tmp_path / "none.toml")


def test_merge_validates_overrides():
    cfg = merge(RecordConfig(), {"output": {"route": "C4"}, "camera": {"backend": "mock"}})
    assert cfg.output.route == "C4" and cfg.camera.backend == "mock"
    with pytest.raises(ConfigError, match="command line.*'webcam'"):
        merge(cfg, {"camera": {"backend": "webcam"}}, source="command line")


def test_cli_prints_resolved_configuration(tmp_path, capsys):
    import json

    from edge.cli import main

    f = tmp_path / "r.toml"
    f.write_text('[camera]\nbackend = "mock"\n')
    assert main(["record", "-c", str(f), "--route", "C3", "--seconds", "5", "--print-config"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["camera"]["backend"] == "mock" and data["output"]["route"] == "C3"
    assert data["control"]["max_seconds"] == 5.0 and data["wheel"]["backend"] == "gpio"
