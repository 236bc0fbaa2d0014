"""``edge doctor`` on this machine and on a prepared device tree."""

from __future__ import annotations

import json
import os

import pytest

from edge.cli import main
from edge.doctor import probe, report

pytestmark = pytest.mark.device


def _tree(root):
    (root / "dev").mkdir()
    (root / "dev/video0").touch()
    (root / "dev/video1").touch()
    (root / "dev/gpiochip0").touch()
    (root / "dev/i2c-1").touch()
    (root / "dev/ttyACM0").touch()
    os.symlink(root / "dev/ttyACM0", root / "dev/edge-wheel")
    for n, name in (("video0", "USB Camera: UVC"), ("video1", "USB Camera: UVC")):
        d = root / "sys/class/video4linux" / n
        d.mkdir(parents=True)
        (d / "name").write_text(name + "\n")
        (d / "index").write_text(n[-1] + "\n")
    g = root / "sys/bus/gpio/devices/gpiochip0"
    g.mkdir(parents=True)
    (g / "label").write_text("pinctrl-rp1\n")
    i = root / "sys/class/i2c-dev/i2c-1"
    i.mkdir(parents=True)
    (i / "name").write_text("bcm2835 (i2c@7e804000)\n")
    usb = root / "sys/bus/usb/devices/1-1"
    (usb / "1-1:1.0").mkdir(parents=True)
    (usb / "idVendor").write_text("2e8a\n")
    (usb / "idProduct").write_text("0005\n")
    (root / "sys/class/tty/ttyACM0").mkdir(parents=True)
    os.symlink(usb / "1-1:1.0", root / "sys/class/tty/ttyACM0/device")
    ev = root / "sys/class/input/event3/device"
    ev.mkdir(parents=True)
    (ev / "name").write_text("rotary@11\n")
    (root / "proc/device-tree").mkdir(parents=True)
    (root / "proc/device-tree/model").write_text("Raspberry Pi 5 Model B Rev 1.0\x00")


def test_prepared_tree_is_found(tmp_path):
    _tree(tmp_path)
    info = probe(tmp_path, passes=tmp_path / "passes")
    assert [c["device"] for c in info["cameras"]] == ["/dev/video0", "/dev/video1"]
    assert info["cameras"][0]["name"] == "USB Camera: UVC"
    assert info["gpio_chips"] == [{"device": "/dev/gpiochip0", "label": "pinctrl-rp1"}]
    assert info["i2c_buses"][0]["name"].startswith("bcm2835")
    ports = {p["device"]: p for p in info["serial_ports"]}
    assert ports["/dev/ttyACM0"]["usb"] == "2e8a:0005"
    assert ports["/dev/edge-wheel"]["target"].endswith("/dev/ttyACM0")
    assert info["rotary_encoders"] == [{"device": "/dev/input/event3", "name": "rotary@11"}]
    assert info["machine"]["model"] == "Raspberry Pi 5 Model B Rev 1.0"
    assert not info["disk"]["exists"] and info["disk"]["free_bytes"] > 0
    text = report(info)
    assert "pinctrl-rp1" in text and "none found" not in text.split("clock")[0]


def test_empty_tree_says_none_found(tmp_path):
    info = probe(tmp_path, passes=tmp_path)
    text = report(info)
    for key in ("cameras (V4L2)", "GPIO chips", "I2C buses", "serial ports", "rotary encoders"):
        line = next(line for line in text.splitlines() if line.startswith(key))
        assert line.endswith("none found"), line
    assert info["clock"]["source"] in ("adjtimex", "unavailable")


def test_cli_json_on_this_machine(capsys, tmp_path):
    assert main(["doctor", "--json", "--passes", str(tmp_path)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["machine"]["python"].count(".") == 2
    assert info["onnxruntime"]["installed"] and "CPUExecutionProvider" in info["onnxruntime"]["providers"]
    assert isinstance(info["clock"]["synchronised"], bool)
    assert info["disk"]["passes"] == str(tmp_path) and info["disk"]["exists"]


def test_cli_text(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    assert "clock (NTP)" in out and "onnxruntime" in out
