"""``edge record`` and ``edge wheel`` refuse bad configuration and options with one clear line."""

from __future__ import annotations

import json

import pytest

from edge.capture.config import canonical_pin, check_name, from_dict, load
from edge.cli import main
from edge.errors import ConfigError, HardwareError


def _fails(capsys, argv, *named):
    """Run ``edge argv``: exit 1, one ``edge: error:`` line naming each of ``named``, no traceback."""
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 1, err
    assert "edge: error:" in err and "Traceback" not in err and "internal error" not in err, err
    for text in named:
        assert text in err, (text, err)
    return err


def _toml(tmp_path, text, name="r.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# -- the configuration file itself ------------------------------------------------------------

def test_binary_configuration_file(tmp_path, capsys):
    path = tmp_path / "r.toml"
    path.write_bytes(bytes(range(256)) * 4)
    _fails(capsys, ["record", "-c", str(path), "--print-config"], str(path), "not a text file")


def test_directory_given_as_configuration(tmp_path, capsys):
    _fails(capsys, ["record", "-c", str(tmp_path), "--print-config"], str(tmp_path), "is a directory")
    _fails(capsys, ["wheel", "watch", "-c", str(tmp_path), "--seconds", "1"], "is a directory")


def test_garbage_text_configuration(tmp_path, capsys):
    path = _toml(tmp_path, "this is = not [ toml\n\x00")
    _fails(capsys, ["record", "-c", str(path), "--print-config"], str(path), "TOML")


@pytest.mark.parametrize("text, named", [
    ("[camera]\nfps = 1e400\n", "[camera] fps = inf"),
    ("[camera]\nfps = inf\n", "[camera] fps = inf"),
    ("[camera]\nfps = nan\n", "[camera] fps = nan"),
    ("[checks]\ndisk_min_mb = -inf\n", "[checks] disk_min_mb"),
    ("[wheel]\nmetres_per_tick = 1e999\n", "[wheel] metres_per_tick"),
    ("[control]\nmax_seconds = nan\n", "[control] max_seconds"),
])
def test_config_numbers_are_finite(tmp_path, capsys, text, named):
    err = _fails(capsys, ["record", "-c", str(_toml(tmp_path, text)), "--print-config"], named)
    assert "finite" in err
    assert capsys.readouterr().out == ""  # nothing printed, in particular no Infinity


@pytest.mark.parametrize("section, key, value", [
    ("camera", "frames", -1), ("camera", "restarts", -1), ("camera", "index", -2),
    ("camera", "width", 10**9), ("control", "max_seconds", -1.0), ("checks", "stall_s", 0.0),
    ("imu", "address", 300), ("synthetic", "stride", 0), ("synthetic", "seed", -1),
    ("synthetic", "wheel_scale_error", 0.5), ("wheel", "baudrate", 0), ("checks", "fps_window_s", -5.0),
])
def test_config_counts_and_durations_in_range(section, key, value):
    with pytest.raises(ConfigError, match=rf"\[{section}\] {key} = "):
        from_dict({section: {key: value}})


def test_printed_configuration_is_valid_json(tmp_path, capsys):
    path = _toml(tmp_path, "[checks]\ndisk_min_mb = 1e300\n[camera]\nbackend = \"mock\"\n")
    assert main(["record", "-c", str(path), "--print-config"]) == 0
    json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))


# -- pins -------------------------------------------------------------------------------------

@pytest.mark.parametrize("line, named", [
    ("pin_a = 99", "[wheel] pin_a = 99"),
    ("pin_a = -1", "[wheel] pin_a = -1"),
    ("pin_b = \"GPIO77\"", "[wheel] pin_b = 'GPIO77'"),
    ("pin_a = \"seventeen\"", "[wheel] pin_a = 'seventeen'"),
    ("pin_a = true", "[wheel] pin_a = True"),
    ("pin_a = 1.5", "[wheel] pin_a = 1.5"),
    ("pin_b = \"\"", "[wheel] pin_b is empty"),
])
def test_invalid_wheel_pin_is_named_with_its_key(tmp_path, capsys, line, named):
    path = _toml(tmp_path, f"[wheel]\n{line}\n")
    _fails(capsys, ["record", "-c", str(path), "--print-config"], named)


@pytest.mark.parametrize("text, named", [
    ("[wheel]\npin_a = 17\npin_b = 17\n", ("[wheel] pin_b", "same pin as [wheel] pin_a")),
    ("[wheel]\npin_a = 17\npin_b = \"BCM17\"\n", ("[wheel] pin_b = 'BCM17'", "same pin")),
    ("[control]\nbutton_pin = 18\n", ("[control] button_pin = 'GPIO18'", "[wheel] pin_b")),
    ("[control]\nbutton_pin = 27\nled_pin = \"GPIO27\"\n", ("[control] led_pin", "[control] button_pin")),
])
def test_pins_used_twice_are_refused(tmp_path, capsys, text, named):
    _fails(capsys, ["record", "-c", str(_toml(tmp_path, text)), "--print-config"], *named)


def test_serial_wheel_does_not_need_pins():
    cfg = from_dict({"wheel": {"backend": "serial", "pin_a": "", "pin_b": ""},
                     "control": {"button_pin": 18}})
    assert cfg.control.button_pin == "GPIO18"


def test_canonical_pins():
    assert canonical_pin("17") == canonical_pin("GPIO17") == canonical_pin("bcm17") == "GPIO17"
    assert canonical_pin("j8:11") == "J8:11" and canonical_pin("BOARD11") == "BOARD11"


def _mock_record(tmp_path, wheel="", control="", camera="backend = \"mock\"\nframes = 3\nfps = 10\n"):
    return _toml(tmp_path, f"[output]\ndir = \"{tmp_path / 'passes'}\"\ndurable = false\n"
                           f"[camera]\n{camera}"
                           f"[wheel]\npin_factory = \"mock\"\nmetres_per_tick = 0.01\n{wheel}"
                           f"[checks]\nntp = \"off\"\nfps = \"off\"\ndisk = \"off\"\n"
                           f"[control]\npin_factory = \"mock\"\n{control}")


def test_pin_gpiozero_refuses_becomes_hardware_error_naming_key(tmp_path, capsys):
    # GPIO40 is a BCM number, but no pin of the (mock) board: gpiozero's PinInvalidPin
    path = _mock_record(tmp_path, wheel="pin_a = 40\n")
    err = _fails(capsys, ["record", "-c", str(path)], "[wheel] pin_a = 'GPIO40'", "PinInvalidPin")
    assert "check [wheel] pin_a" in err


def test_pin_gpiozero_refuses_on_the_synthetic_wheel(tmp_path, capsys):
    path = _toml(tmp_path, "[camera]\nbackend = \"synthetic\"\n[wheel]\npin_factory = \"mock\"\n"
                           "pin_b = 41\n")
    _fails(capsys, ["record", "-c", str(path), "--out", str(tmp_path / "p")],
           "[wheel] pin_b = 'GPIO41'", "PinInvalidPin")


def test_same_pin_under_two_names_is_refused_when_opened(tmp_path, capsys):
    # BOARD11 is GPIO17 on the header: only the pin factory knows
    path = _mock_record(tmp_path, wheel="pin_a = 17\npin_b = \"BOARD11\"\n")
    _fails(capsys, ["record", "-c", str(path)], "[wheel] pin_b = 'BOARD11'", "same pin as channel A")


def test_button_pin_gpiozero_refuses(tmp_path, capsys):
    path = _mock_record(tmp_path, control="button_pin = \"GPIO45\"\n")
    _fails(capsys, ["record", "-c", str(path)], "[control] button_pin = 'GPIO45'", "PinInvalidPin")


def test_gpio_wheel_names_the_channel_directly():
    from edge.hardware.clock import ManualClock
    from edge.hardware.gpio_mock import ClockedMockFactory
    from edge.hardware.wheel_gpio import GpioWheel

    clock = ManualClock()
    wheel = GpioWheel("GPIO17", "GPIO99", pin_factory=ClockedMockFactory(clock), clock=clock)
    with pytest.raises(HardwareError, match=r"channel B, \[wheel\] pin_b = 'GPIO99'"):
        wheel.start()
    # channel A was closed again: a fresh wheel can use it
    ok = GpioWheel("GPIO17", "GPIO18", pin_factory=wheel.pin_factory, clock=clock)
    ok.start()
    ok.stop()


# -- names of routes and passes ---------------------------------------------------------------

@pytest.mark.parametrize("route", ["../../x", "a/b", "..", ".", "", ".hidden", "a..b", "x" * 65,
                                   "C 1", "C1\n", "-C1", "C1\\x", "é"])
def test_unsafe_route_is_refused(tmp_path, capsys, route):
    _fails(capsys, ["record", f"--route={route}", "--camera", "mock", "--out", str(tmp_path / "p")],
           "--route", "not a valid name")
    assert not (tmp_path / "p").exists() and not (tmp_path.parent / "x.pass").exists()


@pytest.mark.parametrize("route", ["C1", "corridor-2", "R_3.b", "7", "x" * 64])
def test_safe_routes_are_accepted(route):
    assert check_name("--route", route) == route
    assert from_dict({"output": {"route": route}}).output.route == route


@pytest.mark.parametrize("data, named", [
    ({"output": {"route": "../up"}}, "[output] route"),
    ({"output": {"name": "../{route}_{time}"}}, "[output] name"),
    ({"output": {"name": "{route}/{time}"}}, "[output] name"),
    ({"output": {"name": ""}}, "[output] name"),
])
def test_unsafe_names_in_the_file_are_refused(data, named):
    with pytest.raises(ConfigError, match=named.replace("[", r"\[").replace("]", r"\]")):
        from_dict(data)


def test_route_from_file_is_checked_too(tmp_path, capsys):
    path = _toml(tmp_path, "[output]\nroute = \"../../etc\"\n")
    _fails(capsys, ["record", "-c", str(path), "--print-config"], str(path), "[output] route")


# -- options ----------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "-inf"])
def test_seconds_must_be_positive_and_finite(tmp_path, capsys, value):
    _fails(capsys, ["record", f"--seconds={value}", "--camera", "mock", "--out", str(tmp_path)],
           f"--seconds {value}")


@pytest.mark.parametrize("argv, named", [
    (["wheel", "watch", "--seconds", "-1"], "--seconds -1"),
    (["wheel", "calibrate", "--distance", "0", "--seconds", "1"], "--distance 0"),
    (["wheel", "calibrate", "--distance", "-10", "--seconds", "1"], "--distance -10"),
    (["wheel", "calibrate", "--distance", "nan", "--seconds", "1"], "--distance nan"),
    (["wheel", "calibrate", "--distance", "10", "--seconds", "-2"], "--seconds -2"),
])
def test_wheel_options(tmp_path, capsys, argv, named):
    path = _mock_record(tmp_path)
    _fails(capsys, argv + ["-c", str(path)], named)


def test_default_configuration_loads():
    assert load(None).output.route == "R1"


# -- devices that are not what the configuration says -----------------------------------------

@pytest.mark.parametrize("kind", ["file", "directory"])
def test_evdev_wheel_on_a_file_or_directory(tmp_path, capsys, kind):
    target = tmp_path / "not-a-device"
    if kind == "file":
        target.write_bytes(b"\x00" * 96)
    else:
        target.mkdir()
    path = _mock_record(tmp_path, wheel=f"backend = \"evdev\"\ndevice = \"{target}\"\n")
    _fails(capsys, ["record", "-c", str(path)], str(target), f"is a {'regular file' if kind == 'file' else 'directory'}")


def test_file_camera_names_a_damaged_jpeg(tmp_path, capsys):
    import cv2
    import numpy as np

    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "001.jpg"), np.full((48, 64, 3), 90, np.uint8))
    (folder / "002.jpg").write_bytes(b"\xff\xd8\xff\xc0\x00\x11\x08\x00\x10\x00\x10\x03garbage")
    path = _mock_record(tmp_path, camera=f"backend = \"file\"\npath = \"{folder}\"\npace = false\n",
                        wheel="backend = \"none\"\n")
    _fails(capsys, ["record", "-c", str(path)], str(folder / "002.jpg"), "does not decode")
