"""What the host needs for emulated arm64 roots, checked (and installed with apt) before any work.

- root: debootstrap, chroot and mounting ``/proc`` in a private mount namespace need it;
- ``binfmt_misc`` mounted at ``/proc/sys/fs/binfmt_misc`` (mounted here when it is not);
- qemu-user-static registered for aarch64 with the ``F`` flag (the interpreter is opened at
  registration, so it works inside a chroot without a copy of qemu there);
- ``debootstrap``, ``chroot`` and ``unshare``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from pi_check.steps import PiCheckError, say

BINFMT = Path("/proc/sys/fs/binfmt_misc")
AARCH64 = BINFMT / "qemu-aarch64"
PACKAGES = ("debootstrap", "qemu-user-static", "binfmt-support")


def require_root() -> None:
    if os.geteuid() != 0:
        raise PiCheckError("pi-check needs root (debootstrap, chroot, mount): run 'sudo make pi-check'")


def apt_install(packages: list[str]) -> None:
    """``apt-get install`` on the host, waiting for another apt to finish."""
    if not shutil.which("apt-get"):
        raise PiCheckError(f"{', '.join(packages)} missing and this host has no apt-get: "
                           "install them by hand")
    say(f"host: apt-get install {' '.join(packages)}")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for cmd in (["apt-get", "update", "-qq"],
                ["apt-get", "install", "-y", "-qq", "-o", "DPkg::Lock::Timeout=600", *packages]):
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode != 0 and cmd[1] == "install":
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["?"]
            raise PiCheckError(f"could not install {' '.join(packages)} on the host ({tail[0]}); "
                               f"run 'sudo apt-get install {' '.join(packages)}'")


def aarch64_registered() -> bool:
    try:
        text = AARCH64.read_text()
    except OSError:
        return False
    return text.startswith("enabled") and "flags:" in text and "F" in text.split("flags:")[1].split()[0]


def prepare() -> list[str]:
    """Make the host ready; the lines describing what it offers."""
    require_root()
    if not (BINFMT / "register").exists():
        r = subprocess.run(["mount", "-t", "binfmt_misc", "binfmt_misc", str(BINFMT)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise PiCheckError(f"binfmt_misc is not mounted and cannot be ({r.stderr.strip()}); "
                               f"run 'mount -t binfmt_misc binfmt_misc {BINFMT}' (in a container: "
                               "start it with binfmt_misc available)")
        say(f"host: mounted binfmt_misc at {BINFMT}")
    missing = [p for p, exe in zip(PACKAGES, ("debootstrap", "qemu-aarch64-static", "update-binfmts"),
                                   strict=True) if not shutil.which(exe)]
    if missing:
        apt_install(missing)
    if not aarch64_registered():
        subprocess.run(["update-binfmts", "--enable", "qemu-aarch64"], capture_output=True)
        if not aarch64_registered() and Path("/usr/lib/binfmt.d/qemu-aarch64-static.conf").exists():
            line = Path("/usr/lib/binfmt.d/qemu-aarch64-static.conf").read_text().strip()
            try:
                (BINFMT / "register").write_text(line)
            except OSError:
                pass
    if not aarch64_registered():
        raise PiCheckError(f"qemu-aarch64 is not registered with binfmt_misc (flag F) in {BINFMT}; "
                           "run 'sudo apt-get install qemu-user-static binfmt-support' and "
                           "'sudo update-binfmts --enable qemu-aarch64'")
    for exe in ("chroot", "unshare", "mount"):
        if not shutil.which(exe):
            raise PiCheckError(f"{exe} is missing on the host: apt-get install util-linux coreutils")
    qemu = subprocess.run(["qemu-aarch64-static", "--version"], capture_output=True, text=True)
    return [qemu.stdout.splitlines()[0] if qemu.stdout else "qemu-aarch64-static",
            f"binfmt {AARCH64}: enabled, flag F"]
