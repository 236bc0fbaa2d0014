"""``make pi-check``: edge on emulated Raspberry Pi OS (Debian arm64) roots, checked against x86.

Modules, one job each:

- :mod:`pi_check.steps`: the progress lines (each step with its elapsed time) and the error
  that ends the check as one ``pi-check: error: ...`` line;
- :mod:`pi_check.host`: what the host needs (root, binfmt_misc, qemu-user-static,
  debootstrap), installed with apt where missing;
- :mod:`pi_check.rootfs`: the cached Debian arm64 roots under ``work/pi-check/roots`` and
  running commands inside one (a private mount namespace with ``/proc`` and ``/dev``, never
  the host's ``/sys``);
- :mod:`pi_check.fixture`: the synthetic world, model and index built on the host;
- :mod:`pi_check.frames`: the replay of a held-out pass's first frames (runtime only: it runs
  on the host and inside the roots alike);
- :mod:`pi_check.compare`: the two replays side by side;
- :mod:`pi_check.suite`: everything checked inside one root;
- :mod:`pi_check.run`: the command line and the results file.
"""
