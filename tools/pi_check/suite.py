"""Everything ``make pi-check`` checks inside one emulated root.

In order, each a step with its elapsed time:

1. the root: made by debootstrap the first time, reused after (:mod:`pi_check.rootfs`);
2. the checkout copied to ``/opt/edge-src`` and ``tools/install_device.py install`` run
   there, as on a Pi: the user ``edge``, ``/opt/edge/venv`` (``--system-site-packages``,
   edge and its runtime dependencies from PyPI's aarch64 wheels), udev rules, ``/etc/edge``,
   the systemd units; then that the venv holds no build extras;
3. ``systemd-analyze verify`` of the installed units, inside the root, or where that cannot
   run in a chroot, the host's ``systemd-analyze --root=`` on it (the result says which);
4. ``edge doctor`` (and ``--json``);
5. the device tests (``-m device``) with pytest and pytest-timeout only;
6. the replay of the held-out pass's first frames (:mod:`pi_check.frames`) against the
   model and index built on the host, compared with the host's replay (:mod:`pi_check.compare`).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

from pi_check.compare import compare
from pi_check.rootfs import Root
from pi_check.steps import PiCheckError, step

SRC = "/opt/edge-src"
DATA = "/opt/edge-check/data"
OUT = "/opt/edge-check/out"
VENV_PY = "/opt/edge/venv/bin/python"
UNITS = ("/etc/systemd/system/edge-record.service", "/etc/systemd/system/edge-localize.service")
#: Workstation extras that must not be in the device's venv.
BUILD_EXTRAS = ("onnx", "scikit-learn", "scipy", "dask", "distributed", "matplotlib", "tqdm",
                "hypothesis")
COPY_IGNORE = shutil.ignore_patterns(".git", ".venv", "work", "build", "*.egg-info", "__pycache__",
                                     "*.pyc", ".pytest_cache", ".ruff_cache", ".hypothesis")


def device_test_files(checkout: Path) -> list[str]:
    """The test files holding device tests (a ``pytest.mark.device`` mark), relative names."""
    return sorted(p.name for p in (checkout / "tests").glob("test_*.py")
                  if "pytest.mark.device" in p.read_text())


def check_suite(suite: str, roots: Path, logs: Path, checkout: Path, fixture, host_replay: Path,
                frames: int, timings: dict, cpu: str) -> dict:
    """Run every step in the root of ``suite`` on the emulated ``cpu``; what each found (a
    JSON-ready dict)."""
    root = Root(roots, suite, cpu=cpu)
    result: dict = {"suite": suite, "cpu": cpu}
    log = logs / f"{suite}.log"
    log.unlink(missing_ok=True)

    with step(f"{suite}: arm64 root", timings) as out:
        if root.cached():
            out.append(f"reused {root.path}")
            result["root"] = "cached"
        else:
            root.make(logs / f"{suite}-debootstrap.log")
            out.append(f"made {root.path}")
            result["root"] = "made"
        os_release = root.inside("etc/os-release").read_text()
        result["os"] = re.search(r'PRETTY_NAME="([^"]*)"', os_release).group(1)
        py = subprocess.run(["chroot", str(root.path), "python3", "--version"], capture_output=True,
                            text=True)
        result["python"] = py.stdout.strip().split()[-1] if py.returncode == 0 else "?"
        out.append(f"{result['os']}, Python {result['python']}")
        root.inside("opt/edge-check").mkdir(parents=True, exist_ok=True)

    with step(f"{suite}: install-device (user edge, /opt/edge/venv, udev, /etc/edge, units)",
              timings) as out:
        src = root.inside(SRC)
        if src.exists():
            shutil.rmtree(src)
        shutil.copytree(checkout, src, ignore=COPY_IGNORE)
        root.run(["python3", f"{SRC}/tools/install_device.py", "install", "--source", SRC], log,
                 echo=lambda line: line.startswith(("install-device", "Collecting",
                                                    "Successfully installed", "ERROR")),
                 check="install-device failed inside the root")
        listed = subprocess.run(["chroot", str(root.path), VENV_PY, "-m", "pip", "list",
                                 "--format=json", "--disable-pip-version-check"],
                                capture_output=True, text=True)
        packages = {p["name"].lower(): p["version"] for p in json.loads(listed.stdout or "[]")}
        extras = sorted(set(packages) & set(BUILD_EXTRAS))
        if extras:
            raise PiCheckError(f"the device venv holds build extras {', '.join(extras)}: "
                               "the runtime dependencies in pyproject.toml pull them in; remove them")
        cfg = root.inside("opt/edge/venv/pyvenv.cfg").read_text()
        ids = subprocess.run(["chroot", str(root.path), "id", "edge"], capture_output=True, text=True)
        result["install"] = {
            "venv_packages": packages,
            "system_site_packages": "include-system-site-packages = true" in cfg,
            "user": ids.stdout.strip(),
            "files": [p for p in ("/etc/udev/rules.d/99-edge.rules", "/etc/edge/record.toml",
                                  "/etc/edge/record.toml.example", *UNITS, "/var/lib/edge/passes")
                      if root.inside(p).exists()],
        }
        out.append(f"numpy {packages.get('numpy')}, opencv {packages.get('opencv-python-headless')}, "
                   f"onnxruntime {packages.get('onnxruntime')}; no build extras")

    with step(f"{suite}: systemd-analyze verify of the installed units", timings) as out:
        result["units"] = verify_units(root, log)
        out.append(result["units"]["summary"])
        if not result["units"]["clean"]:
            first = (result["units"]["output"] or "?").splitlines()[0]
            raise PiCheckError(f"the installed units do not verify ({first}; all of it in {log}): "
                               "fix systemd/*.service or tools/install_device.py")

    with step(f"{suite}: edge doctor", timings) as out:
        root.run(["/opt/edge/venv/bin/edge", "doctor"], log, echo=quiet_cpuinfo,
                 check="edge doctor failed inside the root")
        root.run(["sh", "-c", "/opt/edge/venv/bin/edge doctor --json > /opt/edge-check/doctor.json"],
                 log, check="edge doctor --json failed inside the root")
        result["doctor"] = json.loads(root.inside("opt/edge-check/doctor.json").read_text())
        out.append(f"onnxruntime {result['doctor']['onnxruntime'].get('version')} "
                   f"{result['doctor']['machine']['arch']}")

    with step(f"{suite}: device tests (pytest -m device, pytest + pytest-timeout only)",
              timings) as out:
        result["tests"] = run_device_tests(root, log, checkout)
        t = result["tests"]
        out.append(f"{t['passed']} passed, {t['failed']} failed, {t['errors']} errors, "
                   f"{t['skipped']} skipped of {t['files']} files")
    # a failed test is reported after the replay, which still runs
    failed_tests = result["tests"]["failed"] + result["tests"]["errors"]

    with step(f"{suite}: replay of {frames} frames of {fixture.pass_path.stem} "
              "(host's model and index)", timings) as out:
        data = root.inside(DATA)
        if data.exists():
            shutil.rmtree(data)
        data.mkdir(parents=True)
        shutil.copytree(fixture.pass_path, data / fixture.pass_path.name)
        for f in fixture.files():
            shutil.copy2(f, data / f.name)
        outdir = root.inside(OUT)
        if outdir.exists():
            shutil.rmtree(outdir)
        root.run([VENV_PY, f"{SRC}/tools/pi_check/frames.py",
                  "--pass", f"{DATA}/{fixture.pass_path.name}", "--model", f"{DATA}/{fixture.model.name}",
                  "--index", f"{DATA}/{fixture.index.name}", "--frames", str(frames), "--out", OUT,
                  "--descriptors", f"{DATA}/{fixture.descriptors.name}"],
                 log, env={"OMP_NUM_THREADS": "1"}, echo=quiet_cpuinfo,
                 check="the replay failed inside the root")
        keep = logs.parent / "replays" / suite
        if keep.exists():
            shutil.rmtree(keep)
        shutil.copytree(outdir, keep)
        result["replay"] = compare(host_replay, keep)
        r = result["replay"]
        out.append(f"best matches identical on {r['same_best_match_frames']}/{r['frames']} frames, "
                   f"encodings max abs diff {r['encodings_max_abs_diff']:.3g}, descriptors "
                   f"{r.get('descriptors_max_abs_diff', float('nan')):.3g}, "
                   f"{r['device_seconds_per_frame']:.1f} s a frame emulated")
    if failed_tests:
        raise SuiteFailed(f"{failed_tests} device tests failed in {suite} "
                          f"({', '.join(result['tests']['failures'][:3])}); see {log}", result)
    if not result["replay"].get("identical_best_matches"):
        raise SuiteFailed(f"the replay in {suite} differs from the host's on "
                          f"{r['frames'] - r['same_best_match_frames']} of {r['frames']} frames' "
                          f"best matches; see {keep}", result)
    return result


class SuiteFailed(PiCheckError):
    """A suite that ran to its end with a failure; ``result`` holds everything it found."""

    def __init__(self, message: str, result: dict) -> None:
        super().__init__(message)
        self.result = result


def quiet_cpuinfo(line: str) -> bool:
    """Echo a line unless it is onnxruntime's warning about the CPU list it cannot read without
    /sys (kept in the log)."""
    return "cpuinfo" not in line


def verify_units(root: Root, log: Path) -> dict:
    """``systemd-analyze verify`` of the installed units: inside the root if it runs there,
    else the host's with ``--root=``.  Clean means exit 0 and no message."""
    # --man=no: a minbase root has no man pages to check the units' Documentation= against
    inside = subprocess.run(["unshare", "--mount", "--fork", "sh", "-c",
                             f'mount -t proc proc "{root.path}/proc" && exec chroot "{root.path}" '
                             f'systemd-analyze verify --man=no {" ".join(UNITS)}'],
                            capture_output=True, text=True)
    text = (inside.stdout + inside.stderr).strip()
    with log.open("a") as f:
        f.write(f"\n$ (in root) systemd-analyze verify {' '.join(UNITS)}\n{text}\nexit {inside.returncode}\n")
    if inside.returncode == 0 and not text:
        version = subprocess.run(["chroot", str(root.path), "systemd-analyze", "--version"],
                                 capture_output=True, text=True).stdout.split("\n")[0]
        return {"where": "inside the root (--man=no)", "clean": True, "output": "",
                "summary": f"clean inside the root ({version}, --man=no)"}
    host = subprocess.run(["systemd-analyze", f"--root={root.path}", "verify",
                           *(f"{root.path}{u}" for u in UNITS)], capture_output=True, text=True)
    host_text = (host.stdout + host.stderr).strip()
    with log.open("a") as f:
        f.write(f"\n$ systemd-analyze --root={root.path} verify ...\n{host_text}\nexit {host.returncode}\n")
    clean = host.returncode == 0 and not host_text
    return {"where": "host systemd-analyze --root", "clean": clean,
            "inside_root_output": text[:500], "output": host_text[:500],
            "summary": ("clean with the host's systemd-analyze --root= "
                        f"(inside the root it said: {text.splitlines()[0][:120] if text else 'nothing'})")
            if clean else "NOT clean"}


def run_device_tests(root: Root, log: Path, checkout: Path) -> dict:
    """pytest ``-m device`` on the test files with device tests, in the installed venv."""
    have = subprocess.run(["chroot", str(root.path), VENV_PY, "-c", "import pytest, pytest_timeout"],
                          capture_output=True)
    if have.returncode != 0:
        root.run([VENV_PY, "-m", "pip", "install", "--quiet", "pytest", "pytest-timeout"], log,
                 check="could not install pytest and pytest-timeout inside the root")
    files = device_test_files(checkout)
    junit = "/opt/edge-check/junit.xml"
    root.inside(junit).unlink(missing_ok=True)
    # from /tmp, so the checkout copy is not on sys.path and the tests import the installed edge
    root.run([VENV_PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "device",
              "--timeout", "1200", "-o", "faulthandler_timeout=1190", f"--junitxml={junit}",
              *(f"{SRC}/tests/{f}" for f in files)], log, cwd="/tmp",
             env={"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1", "COLUMNS": "100"},
             echo=lambda line: bool(re.search(r"(%\]|passed|failed|error|FAILED|ERROR)", line)))
    counts = {"files": len(files), "passed": 0, "failed": 0, "errors": 0, "skipped": 0,
              "failures": [], "seconds": 0.0}
    path = root.inside(junit)
    if not path.exists():
        raise PiCheckError(f"pytest wrote no results inside the root; see {log}")
    for suite_el in ET.parse(path).getroot().iter("testsuite"):
        counts["seconds"] += float(suite_el.get("time", 0))
        for case in suite_el.iter("testcase"):
            name = f"{case.get('classname')}::{case.get('name')}"
            if case.find("failure") is not None:
                counts["failed"] += 1
                counts["failures"].append(name)
            elif case.find("error") is not None:
                counts["errors"] += 1
                counts["failures"].append(name)
            elif case.find("skipped") is not None:
                counts["skipped"] += 1
            else:
                counts["passed"] += 1
    counts["seconds"] = round(counts["seconds"], 1)
    return counts
