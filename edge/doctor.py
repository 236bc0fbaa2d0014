"""``edge doctor``: what this machine offers the runtime.

Looks, without opening anything, for V4L2 cameras, GPIO chips, I2C buses,
serial ports and kernel rotary encoders (``/dev`` and ``/sys``); reads the
NTP state (``adjtimex``), the onnxruntime version and providers, the Python
version and the free disk where passes are stored.  Every probe reports
"none found" rather than failing on a machine without such hardware.

:func:`probe` takes ``root`` (default ``/``) so the device tree can be a
prepared directory in tests.
"""

from __future__ import annotations

import glob
import grp
import os
import platform
import shutil
import sys
from pathlib import Path

#: Where passes go when nothing else says (systemd's StateDirectory=edge).
DEFAULT_PASSES = "/var/lib/edge/passes"
GROUPS = ("video", "gpio", "i2c", "dialout", "input")


def _read(path: Path) -> str | None:
    try:
        return path.read_text(errors="replace").strip().rstrip("\x00")
    except OSError:
        return None


def _devices(root: Path, pattern: str) -> list[str]:
    return sorted(glob.glob(str(root / pattern)), key=_natural)


def _natural(s: str):
    head = s.rstrip("0123456789")
    tail = s[len(head) :]
    return (head, int(tail) if tail else -1)


def _rel(root: Path, path: str) -> str:
    return "/" + os.path.relpath(path, root) if str(root) != "/" else path


def cameras(root: Path) -> list[dict]:
    out = []
    for dev in _devices(root, "dev/video*"):
        name = Path(dev).name
        sysdir = root / "sys/class/video4linux" / name
        out.append({"device": _rel(root, dev), "name": _read(sysdir / "name"), "index": _read(sysdir / "index")})
    for link in ("dev/edge-camera",):
        if (root / link).exists():
            out.append({"device": "/" + link, "name": "udev link", "target": os.path.realpath(root / link)})
    return out


def gpio_chips(root: Path) -> list[dict]:
    out = []
    for dev in _devices(root, "dev/gpiochip*"):
        name = Path(dev).name
        sysdir = root / "sys/bus/gpio/devices" / name
        label = _read(sysdir / "label") or _read(root / "sys/class/gpio" / name / "label")
        out.append({"device": _rel(root, dev), "label": label})
    return out


def i2c_buses(root: Path) -> list[dict]:
    out = []
    for dev in _devices(root, "dev/i2c-*"):
        name = Path(dev).name
        out.append({"device": _rel(root, dev), "name": _read(root / "sys/class/i2c-dev" / name / "name")})
    return out


def serial_ports(root: Path) -> list[dict]:
    out = []
    for pattern in ("dev/ttyACM*", "dev/ttyUSB*", "dev/ttyAMA*", "dev/serial0", "dev/edge-wheel"):
        for dev in _devices(root, pattern):
            name = Path(dev).name
            info = {"device": _rel(root, dev)}
            usb = root / "sys/class/tty" / name / "device/../"
            vid, pid = _read(usb / "idVendor"), _read(usb / "idProduct")
            if vid:
                info["usb"] = f"{vid}:{pid}"
            if os.path.islink(dev):
                info["target"] = os.path.realpath(dev)
            out.append(info)
    return out


def rotary_encoders(root: Path) -> list[dict]:
    out = []
    for event in _devices(root, "sys/class/input/event*"):
        name = _read(Path(event) / "device/name")
        if name and "rotary" in name:
            out.append({"device": "/dev/input/" + Path(event).name, "name": name})
    return out


def pin_factories() -> dict:
    """gpiozero pin factories whose backing library is importable (no pin is touched)."""
    import importlib.util

    libs = {"lgpio": "lgpio", "rpigpio": "RPi.GPIO", "pigpio": "pigpio"}
    out = {}
    for name, module in libs.items():
        try:
            out[name] = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            out[name] = False
    return out


def onnxruntime_info() -> dict:
    try:
        import onnxruntime as ort
    except ImportError as exc:
        return {"installed": False, "error": str(exc)}
    return {"installed": True, "version": ort.__version__, "providers": list(ort.get_available_providers())}


def disk(passes: Path) -> dict:
    probe_at = passes
    while not probe_at.exists() and probe_at != probe_at.parent:
        probe_at = probe_at.parent
    usage = shutil.disk_usage(probe_at)
    return {
        "passes": str(passes),
        "measured_at": str(probe_at),
        "free_bytes": usage.free,
        "total_bytes": usage.total,
        "exists": passes.exists(),
        "writable": os.access(probe_at, os.W_OK),
    }


def groups() -> dict:
    """Which of the device groups exist and whether this user is in them."""
    mine = set(os.getgroups())
    out = {}
    for name in GROUPS:
        try:
            gid = grp.getgrnam(name).gr_gid
        except KeyError:
            out[name] = "absent"
            continue
        out[name] = "member" if gid in mine or os.geteuid() == 0 else "not a member"
    return out


def probe(root: str | os.PathLike = "/", passes: str | os.PathLike | None = None) -> dict:
    """Everything :mod:`edge.doctor` knows, as a JSON-ready dict."""
    from edge.hardware.ntp import read_adjtimex

    root = Path(root)
    passes = Path(passes or os.environ.get("EDGE_PASSES") or DEFAULT_PASSES)
    model = _read(root / "proc/device-tree/model") or _read(root / "sys/firmware/devicetree/base/model")
    os_release = {}
    text = _read(root / "etc/os-release") or ""
    for line in text.splitlines():
        key, _, value = line.partition("=")
        os_release[key] = value.strip('"')
    try:
        import picamera2  # noqa: F401

        picam = True
    except Exception:
        picam = False
    return {
        "machine": {
            "model": model,
            "arch": platform.machine(),
            "os": os_release.get("PRETTY_NAME"),
            "kernel": platform.release(),
            "python": sys.version.split()[0],
        },
        "cameras": cameras(root),
        "picamera2": picam,
        "gpio_chips": gpio_chips(root),
        "pin_factories": pin_factories(),
        "i2c_buses": i2c_buses(root),
        "serial_ports": serial_ports(root),
        "rotary_encoders": rotary_encoders(root),
        "clock": read_adjtimex().as_dict(),
        "onnxruntime": onnxruntime_info(),
        "disk": disk(passes),
        "groups": groups(),
    }


def _items(items: list[dict], key: str = "device") -> list[str]:
    if not items:
        return ["none found"]
    lines = []
    for item in items:
        rest = ", ".join(f"{k} {v}" for k, v in item.items() if k != key and v)
        lines.append(item[key] + (f" ({rest})" if rest else ""))
    return lines


def report(info: dict) -> str:
    """The human-readable report of :func:`probe`'s result."""
    m = info["machine"]
    clock = info["clock"]
    ort = info["onnxruntime"]
    d = info["disk"]
    if clock["source"] == "unavailable":
        ntp = "unknown (adjtimex unavailable)"
    elif clock["synchronised"]:
        ntp = f"synchronised ({clock['state']}, max error {clock['max_error_s'] * 1e3:.1f} ms, estimated {clock['est_error_s'] * 1e3:.1f} ms)"
    else:
        ntp = f"NOT synchronised ({clock['state']}, max error {clock['max_error_s']:.1f} s)"
    rows = [
        ("machine", [f"{m['model'] or 'unknown model'}, {m['arch']}, {m['os'] or 'unknown OS'}, kernel {m['kernel']}"]),
        ("python", [m["python"]]),
        ("cameras (V4L2)", _items(info["cameras"])),
        ("picamera2", ["importable" if info["picamera2"] else "not importable (apt install python3-picamera2 on a Pi)"]),
        ("GPIO chips", _items(info["gpio_chips"])),
        ("pin factories", [", ".join(f"{k} {'importable' if v else 'missing'}" for k, v in info["pin_factories"].items())
                           + ("" if info["pin_factories"].get("lgpio") else " (on a Pi: apt install python3-lgpio)")]),
        ("I2C buses", _items(info["i2c_buses"])),
        ("serial ports", _items(info["serial_ports"])),
        ("rotary encoders", _items(info["rotary_encoders"])),
        ("clock (NTP)", [ntp]),
        ("onnxruntime", [f"{ort['version']}, providers {', '.join(ort['providers'])}" if ort["installed"] else f"not installed ({ort['error']})"]),
        ("disk", [f"{d['free_bytes'] / 1e9:.1f} GB free of {d['total_bytes'] / 1e9:.1f} GB at {d['measured_at']}"
                  + ("" if d["exists"] else f" ({d['passes']} does not exist yet)")
                  + ("" if d["writable"] else " (not writable by this user)")]),
        ("groups", [", ".join(f"{k}: {v}" for k, v in info["groups"].items())]),
    ]
    width = max(len(k) for k, _ in rows)
    lines = []
    for key, values in rows:
        for i, value in enumerate(values):
            lines.append(f"{key if i == 0 else '':<{width}}  {value}")
    return "\n".join(lines)
