"""Every systemd unit in systemd/: ``systemd-analyze verify`` clean, ``security`` exposure bounded."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
from pathlib import Path

import pytest

UNITS = sorted((Path(__file__).resolve().parent.parent / "systemd").glob("*.service"))
#: highest acceptable "Overall exposure level" of systemd-analyze security (0 best, 10 worst)
MAX_EXPOSURE = 3.0


def _analyze():
    exe = shutil.which("systemd-analyze")
    if exe is None:
        pytest.skip("systemd-analyze is not installed (apt install systemd)")
    return exe


def _resolvable_copy(unit: Path, tmp_path: Path) -> Path:
    """The unit with Exec*= binaries that do not exist here replaced by /usr/bin/env <name>."""
    out = []
    for line in unit.read_text().splitlines():
        m = re.match(r"^(Exec\w+=)([-@:+!]*)(/\S+)(.*)$", line)
        if m and not Path(m.group(3)).exists():
            line = f"{m.group(1)}{m.group(2)}/usr/bin/env {Path(m.group(3)).name}{m.group(4)}"
        out.append(line)
    copy = tmp_path / unit.name
    copy.write_text("\n".join(out) + "\n")
    return copy


@pytest.mark.parametrize("unit", UNITS, ids=[u.name for u in UNITS])
def test_verify_is_clean(unit, tmp_path):
    exe = _analyze()
    r = subprocess.run([exe, "verify", str(_resolvable_copy(unit, tmp_path))],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == "", r.stderr


@pytest.mark.parametrize("unit", UNITS, ids=[u.name for u in UNITS])
def test_security_exposure_is_low(unit, tmp_path):
    exe = _analyze()
    r = subprocess.run([exe, "security", "--offline=yes", "--no-pager", str(_resolvable_copy(unit, tmp_path))],
                       capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", r.stdout)
    assert m, r.stdout + r.stderr
    assert float(m.group(1)) <= MAX_EXPOSURE, r.stdout


def test_record_unit_contract():
    unit = next(u for u in UNITS if u.name == "edge-record.service")
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str
    cp.read_string(unit.read_text())
    s, u = cp["Service"], cp["Unit"]
    assert s["Type"] == "notify" and s["Restart"] == "on-failure"
    assert float(s["WatchdogSec"]) > 0
    assert int(u["StartLimitBurst"]) >= 1 and int(u["StartLimitIntervalSec"]) > 0
    assert s["ProtectSystem"] == "strict" and s["DynamicUser"] == "yes"
    assert s["StateDirectory"] == "edge" and s["DevicePolicy"] == "closed"
    assert set(s["SupplementaryGroups"].split()) >= {"video", "gpio", "i2c", "dialout"}
    assert "edge record" in s["ExecStart"]
