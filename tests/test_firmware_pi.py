"""The Pi's side (firmware/pi): udev names and overlay pins agree with edge record's defaults."""

from __future__ import annotations

import re
from pathlib import Path

from edge.capture.config import RecordConfig

PI = Path(__file__).resolve().parent.parent / "firmware" / "pi"


def _rules():
    out = []
    for line in (PI / "99-edge.rules").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            out.append(dict(re.findall(r'(\w+(?:\{\w+\})?)(?:==|\+=|=)"([^"]*)"', line)))
    return out


def test_udev_rules_are_well_formed_and_name_the_default_devices():
    rules = _rules()
    assert rules and all("SUBSYSTEM" in r for r in rules)
    links = {"/dev/" + r["SYMLINK"] for r in rules if "SYMLINK" in r}
    cfg = RecordConfig()
    assert {cfg.camera.device, cfg.wheel.port, cfg.wheel.device} <= links
    groups = {r.get("GROUP") for r in rules}
    assert {"video", "dialout", "gpio", "i2c", "input"} <= groups
    pico = next(r for r in rules if r.get("SYMLINK") == "edge-wheel")
    assert pico["ATTRS{idVendor}"] == "2e8a"  # Raspberry Pi's USB vendor id (Pico, MicroPython)


def test_overlay_pins_match_the_gpio_defaults():
    text = (PI / "config.txt").read_text()
    m = re.search(r"dtoverlay=rotary-encoder,pin_a=(\d+),pin_b=(\d+),relative_axis=1,steps-per-period=4", text)
    assert m, "the rotary-encoder overlay line (x4: steps-per-period=4)"
    cfg = RecordConfig()
    assert (f"GPIO{m.group(1)}", f"GPIO{m.group(2)}") == (cfg.wheel.pin_a, cfg.wheel.pin_b)
    assert "dtparam=i2c_arm=on" in text


def test_example_configuration_loads():
    from edge.capture.config import load

    cfg = load(PI / "record.toml")
    assert cfg.camera.device == "/dev/edge-camera" and cfg.control.button_pin == "GPIO27"
    unit = (PI.parent.parent / "systemd" / "edge-record.service").read_text()
    assert "--config /etc/edge/record.toml" in unit
