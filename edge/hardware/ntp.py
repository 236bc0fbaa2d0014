"""The kernel's NTP state, read with ``adjtimex(2)`` through ctypes.

``adjtimex`` with ``modes = 0`` only reads, so no privilege is needed.  The
kernel clock counts as *synchronised* when the return value is not
``TIME_ERROR`` and ``STA_UNSYNC`` is clear in ``status`` (what
``timedatectl`` calls "System clock synchronized"); ``maxerror`` and
``esterror`` are the kernel's maximum and estimated error bounds in
microseconds (see ``man 2 adjtimex`` and RFC 5905).
"""

from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import asdict, dataclass

#: ``adjtimex`` return values (``<sys/timex.h>``).
TIME_STATES = {0: "TIME_OK", 1: "TIME_INS", 2: "TIME_DEL", 3: "TIME_OOP", 4: "TIME_WAIT", 5: "TIME_ERROR"}
TIME_ERROR = 5
STA_UNSYNC = 0x0040


class _Timeval(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_usec", ctypes.c_long)]


class _Timex(ctypes.Structure):
    """``struct timex`` of ``<sys/timex.h>`` (natural alignment gives the kernel's padding)."""

    _fields_ = [
        ("modes", ctypes.c_uint),
        ("offset", ctypes.c_long),
        ("freq", ctypes.c_long),
        ("maxerror", ctypes.c_long),
        ("esterror", ctypes.c_long),
        ("status", ctypes.c_int),
        ("constant", ctypes.c_long),
        ("precision", ctypes.c_long),
        ("tolerance", ctypes.c_long),
        ("time", _Timeval),
        ("tick", ctypes.c_long),
        ("ppsfreq", ctypes.c_long),
        ("jitter", ctypes.c_long),
        ("shift", ctypes.c_int),
        ("stabil", ctypes.c_long),
        ("jitcnt", ctypes.c_long),
        ("calcnt", ctypes.c_long),
        ("errcnt", ctypes.c_long),
        ("stbcnt", ctypes.c_long),
        ("tai", ctypes.c_int),
        ("_reserved", ctypes.c_int * 11),
    ]


@dataclass(frozen=True)
class NtpState:
    """What the kernel says about its clock discipline.

    Attributes
    ----------
    synchronised : the clock is NTP-synchronised (``STA_UNSYNC`` clear, not ``TIME_ERROR``).
    state : ``TIME_OK``, ``TIME_ERROR``, ... or ``"unknown"``.
    max_error_s, est_error_s : the kernel's maximum and estimated error, seconds (``None`` if unknown).
    source : ``"adjtimex"``, ``"manual"`` (tests, the synthetic world) or ``"unavailable"``.
    """

    synchronised: bool
    state: str = "unknown"
    max_error_s: float | None = None
    est_error_s: float | None = None
    source: str = "unavailable"

    def as_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        """A short human line: ``"NTP ok +-12 ms"``, ``"NTP unsynchronised"``, ..."""
        if self.source == "unavailable":
            return "NTP unknown"
        if not self.synchronised:
            return "NTP unsynchronised"
        if self.max_error_s is None:
            return "NTP ok"
        return f"NTP ok +-{self.max_error_s * 1e3:.0f} ms"


def read_adjtimex() -> NtpState:
    """The kernel's NTP state now; ``source="unavailable"`` where ``adjtimex`` cannot be called."""
    name = ctypes.util.find_library("c") or "libc.so.6"
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        fn = libc.adjtimex
    except (OSError, AttributeError):
        return NtpState(False)
    fn.argtypes = [ctypes.POINTER(_Timex)]
    fn.restype = ctypes.c_int
    tx = _Timex()
    tx.modes = 0
    rc = fn(ctypes.byref(tx))
    if rc < 0:
        return NtpState(False)
    synced = rc != TIME_ERROR and not (tx.status & STA_UNSYNC)
    return NtpState(
        synchronised=bool(synced),
        state=TIME_STATES.get(rc, str(rc)),
        max_error_s=tx.maxerror / 1e6,
        est_error_s=tx.esterror / 1e6,
        source="adjtimex",
    )
