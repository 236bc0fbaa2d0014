"""The cached Debian arm64 roots of ``make pi-check`` and running commands inside them.

A root is made once by ``debootstrap --arch=arm64`` (both stages run through
qemu-user-static) into ``work/pi-check/roots/<suite>`` and kept there with a
stamp (``<suite>.json``: the suite, mirror and packages it was made with); a
root whose stamp does not match is made again.  Making one takes several
minutes of emulation; a cached one is reused at once.

Every command inside a root runs in a private mount namespace (``unshare
--mount``) with ``/proc`` mounted and ``/dev`` bound into the root, so
nothing stays mounted on the host when it ends (or is killed).  The host's
``/sys`` is never bound: onnxruntime's CPU detection crashes on the host's
(x86) ``/sys`` under emulation.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from pathlib import Path

from pi_check.steps import PiCheckError, say

MIRROR = "http://deb.debian.org/debian"
#: What every root gets: edge's install (python3-venv), TLS for PyPI, systemd for
#: systemd-analyze verify, passwd for the installer's useradd.
PACKAGES = ("python3", "python3-venv", "ca-certificates", "systemd", "passwd")
#: The CPU qemu emulates (``QEMU_CPU``): a Raspberry Pi 4's Cortex-A72 by default, so NumPy's
#: OpenBLAS and onnxruntime pick the kernels a Pi runs.  qemu's default ("max") CPU offers SVE,
#: which no Pi has, and OpenBLAS's SVE kernels there gave NaNs and non-converging SVDs.
#: ``cortex-a76`` is a Pi 5, ``cortex-a53`` a Pi 3 or Zero 2 W.
DEFAULT_CPU = "cortex-a72"
#: The suites checked, with the Python each ships.
SUITES = {"bookworm": "3.11", "trixie": "3.13"}
PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
#: The host's CA bundle, trusted inside the roots too: where the host reaches PyPI through a
#: TLS-inspecting proxy whose certificate it trusts, pip inside the root does the same.
HOST_CA = Path("/etc/ssl/certs/ca-certificates.crt")
ROOT_CA = "/etc/pi-check/host-ca-certificates.crt"


class Root:
    """One Debian arm64 root under ``roots``."""

    def __init__(self, roots: Path, suite: str, mirror: str = MIRROR,
                 cpu: str = DEFAULT_CPU) -> None:
        self.suite = suite
        self.mirror = mirror
        self.cpu = cpu
        self.path = (roots / suite).resolve()
        self.stamp = roots / f"{suite}.json"

    def wanted(self) -> dict:
        return {"suite": self.suite, "arch": "arm64", "variant": "minbase", "mirror": self.mirror,
                "packages": sorted(PACKAGES)}

    def cached(self) -> bool:
        """Whether a complete root made with :meth:`wanted` is there."""
        try:
            stamp = json.loads(self.stamp.read_text())
        except (OSError, ValueError):
            return False
        return {k: stamp.get(k) for k in self.wanted()} == self.wanted() \
            and (self.path / "usr/bin/python3").exists()

    def make(self, log: Path) -> None:
        """debootstrap the root (into ``<suite>.partial`` first, so a killed run leaves no half root)."""
        partial = self.path.with_name(self.path.name + ".partial")
        for old in (partial, self.path):
            if old.exists():
                _remove_tree(old)
        self.stamp.unlink(missing_ok=True)
        partial.parent.mkdir(parents=True, exist_ok=True)
        cmd = ["debootstrap", "--arch=arm64", "--variant=minbase",
               f"--include={','.join(PACKAGES)}", self.suite, str(partial), self.mirror]
        say(f"  {' '.join(cmd)} (log {log})")
        code = stream(cmd, log, echo=lambda line: line.startswith(("I: Retrieving Release",
                                                                   "I: Installing core",
                                                                   "I: Unpacking the base",
                                                                   "I: Configuring the base",
                                                                   "I: Base system installed",
                                                                   "E:", "W: Failure")))
        if code != 0:
            tail = _tail(log)
            raise PiCheckError(f"debootstrap of {self.suite} arm64 failed ({tail}); see {log}, "
                               f"check the mirror {self.mirror} is reachable, and run again")
        partial.rename(self.path)
        stamp = dict(self.wanted(), made=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        self.stamp.write_text(json.dumps(stamp, indent=2) + "\n")

    def run(self, argv: list[str], log: Path, cwd: str = "/", env: dict | None = None,
            echo=None, check: str | None = None, timeout: float | None = None) -> int:
        """Run ``argv`` inside the root (as its root user); output to ``log`` (and echoed lines).

        ``check``: a message for a non-zero exit (then a :class:`PiCheckError`).
        """
        self.refresh_resolver()
        tls = {}
        if HOST_CA.exists():
            tls = {"PIP_CERT": ROOT_CA, "SSL_CERT_FILE": ROOT_CA, "REQUESTS_CA_BUNDLE": ROOT_CA}
        inner_env = {**tls, "QEMU_CPU": self.cpu, "PATH": PATH, "HOME": "/root", "LANG": "C.UTF-8", "TERM": "dumb",
                     "PYTHONDONTWRITEBYTECODE": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1",
                     "PIP_ROOT_USER_ACTION": "ignore", **(env or {})}
        script = ('set -e; r="$1"; shift; mount -t proc proc "$r/proc"; '
                  'mount --rbind /dev "$r/dev"; exec chroot "$r" "$@"')
        cmd = ["unshare", "--mount", "--propagation", "private", "--fork", "sh", "-c", script,
               "pi-check", str(self.path), "/usr/bin/env", "-i",
               *(f"{k}={v}" for k, v in inner_env.items()),
               "/bin/sh", "-c", 'cd "$0" && exec "$@"', cwd, *argv]
        code = stream(cmd, log, echo=echo, timeout=timeout, env={"QEMU_CPU": self.cpu})
        if code != 0 and check:
            raise PiCheckError(f"{check} ({self.suite}: '{' '.join(argv)}' exited {code}: "
                               f"{_tail(log)}; log {log})")
        return code

    def refresh_resolver(self) -> None:
        """The host's resolver configuration and CA bundle, so pip inside reaches PyPI."""
        target = self.path / "etc/resolv.conf"
        if target.is_symlink():
            target.unlink()
        shutil.copyfile("/etc/resolv.conf", target)
        if HOST_CA.exists():
            ca = self.inside(ROOT_CA)
            ca.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(HOST_CA, ca)

    def inside(self, path: str) -> Path:
        """The host's path of ``path`` inside the root."""
        return self.path / path.lstrip("/")


def stream(cmd: list[str], log: Path, echo=None, timeout: float | None = None,
           env: dict | None = None) -> int:
    """Run ``cmd`` (with ``env`` added to this process's environment), appending its output
    to ``log``; lines for which ``echo(line)`` holds (or every line, for ``echo=True``) are
    printed too.  The exit status."""
    log.parent.mkdir(parents=True, exist_ok=True)
    deadline = time.monotonic() + timeout if timeout else None
    with log.open("a") as out:
        out.write(f"\n$ {' '.join(cmd)}\n")
        out.flush()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                errors="replace", bufsize=1,
                                env={**os.environ, **env} if env else None)
        assert proc.stdout is not None
        for line in proc.stdout:
            out.write(line)
            if echo is True or (callable(echo) and echo(line)):
                print(f"      {line.rstrip()}", flush=True)
            if deadline and time.monotonic() > deadline:
                proc.kill()
                out.write(f"pi-check: killed after {timeout:.0f} s\n")
                break
        return proc.wait()


def _tail(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no output"
    return lines[-1][:200] if lines else "no output"


def _remove_tree(path: Path) -> None:
    """Remove an old root; refuse while something is still mounted inside it."""
    with open("/proc/mounts") as mounts:
        inside = [line.split()[1] for line in mounts if line.split()[1].startswith(str(path) + "/")]
    if inside:
        raise PiCheckError(f"{inside[0]} is still mounted inside {path}: unmount it "
                           f"('umount -R {inside[0]}') and run again")
    shutil.rmtree(path)
