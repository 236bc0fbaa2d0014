"""``make install-device`` (tools/install_device.py): the adapted units, and an install into a
staging root (files only: no accounts, no venv), again, edited, and removed."""

from __future__ import annotations

import configparser
import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SPEC = importlib.util.spec_from_file_location("install_device", REPO / "tools" / "install_device.py")
install_device = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(install_device)

UNITS = ("edge-record.service", "edge-localize.service")


def _unit(text: str) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str
    cp.read_string(text)
    return cp


def _adapted(name: str) -> str:
    return install_device.adapt_unit((REPO / "systemd" / name).read_text(), name)


@pytest.mark.parametrize("name", UNITS)
def test_installed_units_run_the_venv_as_user_edge(name):
    original = (REPO / "systemd" / name).read_text()
    text = _adapted(name)
    s = _unit(text)["Service"]
    assert s["ExecStart"].startswith("/opt/edge/venv/bin/edge ")
    assert s["User"] == "edge" and "DynamicUser" not in s
    assert s["Group"] == ("edge-localize" if name == "edge-localize.service" else "edge")
    # everything else, the hardening included, as in the checkout
    kept = {line for line in original.splitlines()
            if not line.startswith(("ExecStart=", "DynamicUser="))}
    assert kept <= set(text.splitlines())
    assert install_device.adapt_unit(original, name) == text


def _resolvable(text: str, tmp_path: Path, name: str) -> Path:
    """The unit with its ExecStart binary (absent here) replaced by /usr/bin/env edge."""
    path = tmp_path / name
    path.write_text(re.sub(r"^ExecStart=/opt/edge/venv/bin/edge", "ExecStart=/usr/bin/env edge",
                           text, flags=re.MULTILINE))
    return path


@pytest.mark.parametrize("name", UNITS)
def test_installed_units_verify_and_stay_hardened(name, tmp_path):
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.skip("systemd-analyze is not installed (apt install systemd)")
    unit = _resolvable(_adapted(name), tmp_path, name)
    r = subprocess.run([exe, "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr
    r = subprocess.run([exe, "security", "--offline=yes", "--no-pager", str(unit)],
                       capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", r.stdout)
    assert m and float(m.group(1)) <= 3.0, r.stdout + r.stderr


def _run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "tools" / "install_device.py"), *args],
                          capture_output=True, text=True, timeout=60)


def test_install_into_a_root_again_and_uninstall(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    r = _run("install", "--root", str(root), "--no-accounts", "--no-venv")
    assert r.returncode == 0, r.stderr
    etc = root / "etc"
    assert (etc / "udev/rules.d/99-edge.rules").read_text() == \
        (REPO / "firmware/pi/99-edge.rules").read_text()
    example = (REPO / "firmware/pi/record.toml").read_text()
    assert (etc / "edge/record.toml").read_text() == example
    assert (etc / "edge/record.toml.example").read_text() == example
    for name in UNITS:
        assert (etc / "systemd/system" / name).read_text() == _adapted(name)
    assert (root / "var/lib/edge/passes").is_dir()

    again = _run("install", "--root", str(root), "--no-accounts", "--no-venv")
    assert again.returncode == 0 and "written" not in again.stdout, again.stdout

    (etc / "edge/record.toml").write_text(example + "# edited on the device\n")
    (root / "var/lib/edge/passes/C1_P01.pass").mkdir()
    kept = _run("install", "--root", str(root), "--no-accounts", "--no-venv")
    assert "edited on the device" in (etc / "edge/record.toml").read_text(), kept.stdout

    r = _run("uninstall", "--root", str(root), "--no-accounts")
    assert r.returncode == 0, r.stderr
    for name in UNITS:
        assert not (etc / "systemd/system" / name).exists()
    assert not (etc / "udev/rules.d/99-edge.rules").exists()
    assert not (etc / "edge/record.toml.example").exists()
    assert "edited on the device" in (etc / "edge/record.toml").read_text()
    assert (root / "var/lib/edge/passes/C1_P01.pass").is_dir()

    r = _run("uninstall", "--root", str(root), "--no-accounts", "--purge")
    assert r.returncode == 0, r.stderr
    assert not (etc / "edge").exists() and not (root / "var/lib/edge").exists()


def test_a_venv_in_another_root_is_refused_in_one_line(tmp_path):
    r = _run("install", "--root", str(tmp_path), "--no-accounts")
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("install-device: error: ")
    assert "--no-venv" in lines[0]
    assert not (tmp_path / "etc").exists()
