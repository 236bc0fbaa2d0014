"""``sudo make install-device`` / ``make uninstall-device``: edge as a service on a Raspberry Pi.

Standard library only: it runs with the system's ``python3`` before any
virtual environment exists.  ``install`` does, and a second run repeats
nothing that is already in place:

1. accounts: the device groups ``video gpio i2c dialout input`` (created
   as system groups where missing, as on a machine that is not a Pi), the
   socket readers' group ``edge-localize``, and the system user ``edge``
   in the device groups (home ``/var/lib/edge``, no login shell);
2. ``/opt/edge/venv``: a virtual environment with
   ``--system-site-packages``, so apt's ``python3-picamera2`` and
   ``python3-lgpio`` are importable in it, and ``edge`` with its runtime
   dependencies installed from this checkout (built from a copy, so the
   checkout stays clean; skipped when the installed copy is of the same
   source);
3. ``/etc/udev/rules.d/99-edge.rules`` (``firmware/pi/99-edge.rules``);
4. ``/etc/edge/``: ``record.toml`` (the commented example,
   ``firmware/pi/record.toml``, only where none exists: a local edit is
   kept) and ``record.toml.example`` (always the current one);
5. ``/etc/systemd/system/edge-record.service`` and
   ``edge-localize.service``: the units of ``systemd/`` adapted to this
   installation (:func:`adapt_unit`: ``/opt/edge/venv/bin/edge``, the user
   ``edge``);
6. ``/var/lib/edge/passes`` (the recorder's) and ``/var/lib/edge-localize`` (the
   localizer's index and model), owned by ``edge``.

On a running systemd it reloads systemd and udev; it enables nothing (the
recorder wants its camera and wheel, the localizer its index and model) and
prints what to enable.  ``uninstall`` stops and disables the units and
removes what ``install`` wrote; a ``/etc/edge/record.toml`` that differs
from the example is kept, and the data under ``/var/lib`` and the accounts
stay unless ``--purge`` (which removes only the groups and user that the
install created, as ``/var/lib/edge/.install-device.json`` records).

``--root DIR`` installs the files into a tree at ``DIR`` instead of ``/``
(a chroot's root or a staging directory); the virtual environment then needs
the installer to be run inside that root (``chroot DIR python3 ...``), so
``--root`` other than ``/`` goes with ``--no-venv``.  Errors are one
``install-device: error: ...`` line with exit status 1.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parent.parent
PREFIX = Path("/opt/edge")
VENV = PREFIX / "venv"
EDGE_BIN = VENV / "bin" / "edge"
#: What install created, for uninstall (beside the data, which outlives a plain uninstall).
MANIFEST = Path("/var/lib/edge/.install-device.json")
SOURCE_STAMP = VENV / ".edge-source.sha256"
CONFIG_DIR = Path("/etc/edge")
UDEV_RULES = Path("/etc/udev/rules.d/99-edge.rules")
UNIT_DIR = Path("/etc/systemd/system")
UNITS = ("edge-record.service", "edge-localize.service")
STATE_DIRS = (Path("/var/lib/edge"), Path("/var/lib/edge-localize"),
              Path("/var/lib/private/edge"), Path("/var/lib/private/edge-localize"))
PASSES_DIR = Path("/var/lib/edge/passes")
#: The localizer's index and model (edge-localize.service's StateDirectory).
LOCALIZE_DIR = Path("/var/lib/edge-localize")
USER = "edge"
DEVICE_GROUPS = ("video", "gpio", "i2c", "dialout", "input")
READERS_GROUP = "edge-localize"
#: What the build of the package reads: a change here is a new source to install.
SOURCE_PARTS = ("edge", "pyproject.toml", "README.md")
#: Left out of the copy pip builds from.
COPY_IGNORE = shutil.ignore_patterns(".git", ".venv", "work", "build", "*.egg-info",
                                     "__pycache__", "*.pyc", ".pytest_cache", ".ruff_cache",
                                     ".hypothesis")


class InstallError(Exception):
    """A failure the user can act on; its message says what to do."""


def log(text: str) -> None:
    print(f"install-device: {text}", flush=True)


# -- what is installed --------------------------------------------------------------------

def adapt_unit(text: str, name: str) -> str:
    """The unit ``name`` of ``systemd/`` as installed here.

    ``ExecStart=`` runs ``/opt/edge/venv/bin/edge`` (the checkout's units say
    ``/usr/local/bin/edge`` or ``/usr/bin/env edge``), and the service runs
    as the system user ``edge`` instead of a dynamic user, so its passes and
    state under ``/var/lib`` keep one owner across restarts and reinstalls;
    its primary group is ``edge`` unless the unit names one
    (``edge-localize``: the socket's readers).  The unit's other settings,
    and its hardening, are kept as they are.
    """
    lines = [f"# Installed by edge's 'make install-device' from systemd/{name}; "
             "edit that file and install again."]
    has_group = re.search(r"^Group=", text, re.MULTILINE) is not None
    for line in text.splitlines():
        m = re.match(r"^(Exec\w+=[-@:+!]*)(/usr/local/bin/edge|/usr/bin/env edge)(\s.*)?$", line)
        if m:
            line = f"{m.group(1)}{EDGE_BIN}{m.group(3) or ''}"
        elif line.strip() == "DynamicUser=yes":
            lines.append(f"User={USER}")
            line = "" if has_group else f"Group={USER}"
            if not line:
                continue
        lines.append(line)
    return "\n".join(lines) + "\n"


def source_sha256(source: Path) -> str:
    """sha256 over the files the package is built from (:data:`SOURCE_PARTS`)."""
    h = hashlib.sha256()
    for part in SOURCE_PARTS:
        path = source / part
        files = [path] if path.is_file() else sorted(
            p for p in path.rglob("*") if p.is_file() and "__pycache__" not in p.parts
            and p.suffix != ".pyc")
        for f in files:
            h.update(str(f.relative_to(source)).encode() + b"\0")
            h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


class Installer:
    """Installs into (or removes from) the tree at ``root``."""

    def __init__(self, root: Path, source: Path, accounts: bool = True, venv: bool = True,
                 python: str = "python3") -> None:
        self.root = root
        self.source = source
        self.accounts = accounts
        self.venv = venv
        self.python = python
        self.manifest = self._load_manifest()

    def at(self, path: Path) -> Path:
        """``path`` (absolute, on the device) inside the installation's root."""
        return self.root / path.relative_to("/")

    @property
    def live(self) -> bool:
        """Whether this is the running system (``--root /``) with systemd as init."""
        return self.root == Path("/") and Path("/run/systemd/system").is_dir()

    def _load_manifest(self) -> dict:
        path = self.at(MANIFEST)
        if path.exists():
            try:
                return json.loads(path.read_text())
            except (OSError, ValueError):
                pass
        return {"files": [], "created_groups": [], "created_user": False}

    def _save_manifest(self) -> None:
        self.manifest["files"] = sorted(set(self.manifest["files"]))
        self._write(MANIFEST, json.dumps(self.manifest, indent=2) + "\n", record=False)

    # -- install steps

    def install(self) -> None:
        self._check_source()
        if self.accounts:
            self._accounts()
        if self.venv:
            self._venv()
        changed_rules = self._write(UDEV_RULES, (self.source / "firmware/pi/99-edge.rules").read_text())
        self._config()
        changed_units = False
        for name in UNITS:
            text = adapt_unit((self.source / "systemd" / name).read_text(), name)
            changed_units |= self._write(UNIT_DIR / name, text)
        self._state()
        self._save_manifest()
        self._reload(changed_units, changed_rules)
        log(f"installed into {self.root}; next, on the wearable: 'sudo install -o edge -g "
            "edge-localize -m 0640 site.sqlite model.onnx model.onnx.json /var/lib/edge-localize/' "
            "and 'sudo systemctl enable --now edge-localize'; on a recording device: edit "
            "/etc/edge/record.toml and 'sudo systemctl enable --now edge-record'")

    def _check_source(self) -> None:
        for need in ("pyproject.toml", "firmware/pi/99-edge.rules", "firmware/pi/record.toml",
                     *(f"systemd/{u}" for u in UNITS)):
            if not (self.source / need).exists():
                raise InstallError(f"{self.source} is not an edge checkout ({need} is missing); "
                                   "run from the checkout or pass --source")

    def _accounts(self) -> None:
        if os.geteuid() != 0:
            raise InstallError("creating the user 'edge' needs root: run 'sudo make install-device' "
                               "(or pass --no-accounts)")
        for group in (*DEVICE_GROUPS, READERS_GROUP):
            if group not in self._names("etc/group"):
                self._run(["groupadd", "--system", *self._root_opt(), group])
                self.manifest["created_groups"].append(group)
                log(f"group {group}: created")
        if USER not in self._names("etc/passwd"):
            self._run(["useradd", "--system", *self._root_opt(), "--user-group",
                       "--home-dir", "/var/lib/edge", "--no-create-home",
                       "--shell", "/usr/sbin/nologin", "--comment", "edge localization",
                       "--groups", ",".join(DEVICE_GROUPS), USER])
            self.manifest["created_user"] = True
            log(f"user {USER}: created, in groups {', '.join(DEVICE_GROUPS)}")
        else:
            self._run(["usermod", *self._root_opt(), "--append", "--groups",
                       ",".join(DEVICE_GROUPS), USER])
            log(f"user {USER}: exists, in groups {', '.join(DEVICE_GROUPS)}")

    def _names(self, table: str) -> set[str]:
        path = self.root / table
        if not path.exists():
            return set()
        return {line.split(":", 1)[0] for line in path.read_text().splitlines() if ":" in line}

    def _root_opt(self) -> list[str]:
        return [] if self.root == Path("/") else ["--root", str(self.root)]

    def _venv(self) -> None:
        if self.root != Path("/"):
            raise InstallError(f"the virtual environment is made inside the root: run the installer "
                               f"there ('chroot {self.root} python3 tools/install_device.py install') "
                               "or pass --no-venv")
        python = VENV / "bin" / "python"
        if not python.exists():
            r = subprocess.run([self.python, "-m", "venv", "--system-site-packages", str(VENV)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise InstallError(f"cannot create {VENV} ({_last_line(r)}); on Debian and Raspberry "
                                   "Pi OS install python3-venv: sudo apt install python3-venv")
            log(f"{VENV}: created (--system-site-packages)")
        sha = source_sha256(self.source)
        stamp = SOURCE_STAMP
        if stamp.exists() and stamp.read_text().strip() == sha and (VENV / "bin/edge").exists():
            log(f"{VENV}: edge already installed from this source ({sha[:12]})")
            return
        with tempfile.TemporaryDirectory(prefix="edge-install-") as tmp:
            copy = Path(tmp) / "edge"
            shutil.copytree(self.source, copy, ignore=COPY_IGNORE)
            log(f"{VENV}: installing edge and its runtime dependencies (pip)")
            r = subprocess.run([str(python), "-m", "pip", "install", "--progress-bar", "off",
                                "--disable-pip-version-check", str(copy)], text=True)
            if r.returncode != 0:
                raise InstallError(f"pip could not install edge into {VENV} (its messages are above); "
                                   "check the network to PyPI and run again")
        stamp.write_text(sha + "\n")
        log(f"{VENV}: edge installed ({sha[:12]})")

    def _config(self) -> None:
        example = (self.source / "firmware/pi/record.toml").read_text()
        self._write(CONFIG_DIR / "record.toml.example", example)
        config = self.at(CONFIG_DIR / "record.toml")
        if config.exists():
            log(f"{CONFIG_DIR / 'record.toml'}: kept as it is")
        else:
            self._write(CONFIG_DIR / "record.toml", example)

    def _state(self) -> None:
        """``/var/lib/edge/passes`` and ``/var/lib/edge-localize``, owned by the services' user."""
        for path, group in ((PASSES_DIR.parent, USER), (PASSES_DIR, USER),
                            (LOCALIZE_DIR, READERS_GROUP)):
            target = self.at(path)
            if not target.exists():
                target.mkdir(parents=True)
                log(f"{path}: created")
            if self.accounts:
                self._run(["chown", f"{USER}:{group}", str(path)] if self.root == Path("/") else
                          ["chroot", str(self.root), "chown", f"{USER}:{group}", str(path)])
                target.chmod(0o750)

    def _reload(self, units: bool, rules: bool) -> None:
        if not self.live:
            log("systemd is not running here: nothing reloaded")
            return
        if units:
            self._run(["systemctl", "daemon-reload"])
        if rules and shutil.which("udevadm"):
            self._run(["udevadm", "control", "--reload"])
            self._run(["udevadm", "trigger"])

    # -- uninstall

    def uninstall(self, purge: bool = False) -> None:
        if self.live:
            for name in UNITS:
                subprocess.run(["systemctl", "disable", "--now", name], capture_output=True)
        for name in UNITS:
            self._remove(UNIT_DIR / name)
        self._remove(UDEV_RULES)
        self._remove(CONFIG_DIR / "record.toml.example")
        config = self.at(CONFIG_DIR / "record.toml")
        if config.exists():
            if purge or config.read_text() == (self.source / "firmware/pi/record.toml").read_text():
                self._remove(CONFIG_DIR / "record.toml")
            else:
                log(f"{CONFIG_DIR / 'record.toml'}: kept (edited; remove it by hand or use --purge)")
        for path in (self.at(CONFIG_DIR),):
            if path.is_dir() and (purge or not any(path.iterdir())):
                shutil.rmtree(path)
        if self.at(PREFIX).exists():
            shutil.rmtree(self.at(PREFIX))
            log(f"{PREFIX}: removed")
        if purge:
            for path in STATE_DIRS:
                target = self.at(path)
                if target.is_symlink() or target.is_file():
                    target.unlink()
                elif target.is_dir():
                    shutil.rmtree(target)
                    log(f"{path}: removed")
            if self.accounts:
                self._remove_accounts()
        else:
            log("data under /var/lib/edge and /var/lib/edge-localize and the user 'edge' are kept "
                "(--purge removes them)")
        if self.live:
            self._run(["systemctl", "daemon-reload"])
            if shutil.which("udevadm"):
                self._run(["udevadm", "control", "--reload"])
        log(f"uninstalled from {self.root}")

    def _remove_accounts(self) -> None:
        if os.geteuid() != 0:
            raise InstallError("removing the user 'edge' needs root: run 'sudo make uninstall-device "
                               "PURGE=1' (or pass --no-accounts)")
        if USER in self._names("etc/passwd") and self.manifest.get("created_user"):
            self._run(["userdel", *self._root_opt(), USER])
            log(f"user {USER}: removed")
        for group in self.manifest.get("created_groups", []):
            if group in self._names("etc/group") and group != USER:
                self._run(["groupdel", *self._root_opt(), group])
                log(f"group {group}: removed")

    # -- helpers

    def _write(self, path: Path, text: str, record: bool = True) -> bool:
        """Write ``text`` to ``path`` (on the device) unless it already holds it; True if written."""
        target = self.at(path)
        if record:
            self.manifest["files"].append(str(path))
        if target.exists() and target.read_text() == text:
            return False
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.tmp")
        tmp.write_text(text)
        tmp.chmod(0o644)
        os.replace(tmp, target)
        if record:
            log(f"{path}: written")
        return True

    def _remove(self, path: Path) -> None:
        target = self.at(path)
        if target.exists() or target.is_symlink():
            target.unlink()
            log(f"{path}: removed")

    def _run(self, cmd: list[str]) -> None:
        try:
            r = subprocess.run(cmd, capture_output=True, text=True)
        except FileNotFoundError as exc:
            raise InstallError(f"{cmd[0]} is not installed here ({exc.strerror}); install it "
                               "(Debian: passwd, systemd, udev) and run again") from exc
        if r.returncode != 0:
            raise InstallError(f"'{' '.join(cmd)}' failed: {_last_line(r)}")


def _last_line(r: subprocess.CompletedProcess) -> str:
    text = (r.stderr or r.stdout or "").strip().splitlines()
    return text[-1] if text else f"exit status {r.returncode}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("action", choices=("install", "uninstall"))
    parser.add_argument("--root", type=Path, default=Path("/"),
                        help="install into the tree at DIR instead of / (default /)")
    parser.add_argument("--source", type=Path, default=CHECKOUT,
                        help="the edge checkout to install (default: this script's)")
    parser.add_argument("--purge", action="store_true",
                        help="uninstall: also remove /etc/edge, the data under /var/lib and the "
                             "accounts the install created")
    parser.add_argument("--no-accounts", action="store_true",
                        help="neither create nor remove the user 'edge' and the groups")
    parser.add_argument("--no-venv", action="store_true",
                        help="do not make /opt/edge/venv (files only)")
    parser.add_argument("--python", default="python3",
                        help="the Python that makes the virtual environment (default python3)")
    args = parser.parse_args(argv)
    installer = Installer(args.root.resolve(), args.source.resolve(), accounts=not args.no_accounts,
                          venv=not args.no_venv, python=args.python)
    try:
        if not args.root.is_dir():
            raise InstallError(f"--root {args.root} is not a directory")
        if args.action == "install":
            installer.install()
        else:
            installer.uninstall(purge=args.purge)
    except InstallError as exc:
        print(f"install-device: error: {exc}", file=sys.stderr)
        return 1
    except PermissionError as exc:
        print(f"install-device: error: {exc.filename}: permission denied; run it as root "
              "(sudo make install-device)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
