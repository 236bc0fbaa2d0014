"""The one error boundary of ``edge``'s commands and tools.

:func:`guarded` runs a command's body and turns every failure a user can
cause or meet into one line on standard error, ``edge: error: <message>``,
with exit status 1:

- the :class:`edge.errors.EdgeError` family (raised on purpose, already
  naming the thing, the value and what to do);
- operating-system errors (a full disk, a read-only filesystem, a missing
  file, a permission, a directory where a file was expected), named by the
  file and with advice for the common ones;
- SQLite errors from a damaged or locked database file;
- OpenCV errors from an image or video that does not decode.

A closed pipe on standard output (``edge localize ... | head -1``) ends the
command quietly with status 141, as Unix tools that die of SIGPIPE do.
Ctrl-C ends with status 130.  Anything else is a defect of ``edge``: it is
reported as ``edge: internal error: ...`` with status 70 (``EX_SOFTWARE``)
and a request to rerun with ``--debug``, which re-raises every error with
its traceback.
"""

from __future__ import annotations

import errno
import os
import sqlite3
import sys
from collections.abc import Callable

from edge.errors import EdgeError

#: Exit statuses.
EXIT_ERROR = 1
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141

_ADVICE = {
    errno.ENOSPC: "the disk is full; free some space (df -h) and run again",
    errno.EDQUOT: "the disk quota is exhausted; free some space and run again",
    errno.EROFS: "the filesystem is read-only; write somewhere else or remount it read-write",
    errno.EACCES: "permission denied; check the file's owner and mode, or write somewhere else",
    errno.EPERM: "operation not permitted; check the file's owner and mode",
    errno.EISDIR: "it is a directory; give a file name",
    errno.ENOTDIR: "a part of the path is not a directory; check the path",
    errno.ENOENT: "no such file or directory; check the path",
    errno.EEXIST: "it already exists; choose another name or remove it first",
    errno.EIO: "input/output error; the storage may be failing, check it (dmesg)",
    errno.ENAMETOOLONG: "the name is too long; choose a shorter one",
}


def describe_os_error(exc: OSError) -> str:
    """A one-line message for ``exc`` naming the file(s) and what to do."""
    names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
    what = " -> ".join(names) if names else "a file"
    reason = exc.strerror or str(exc)
    advice = _ADVICE.get(exc.errno or -1)
    return f"{what}: {reason}" + (f" ({advice})" if advice else "")


def describe_sqlite_error(exc: sqlite3.Error) -> str:
    """A one-line message for an SQLite error that reached the boundary."""
    text = str(exc)
    if "disk is full" in text or "database or disk is full" in text:
        return f"SQLite: {text} (free some space and run again)"
    if "readonly" in text or "read-only" in text:
        return f"SQLite: {text} (the database file or its directory is read-only)"
    if "locked" in text or "busy" in text:
        return f"SQLite: {text} (another process is writing the file; wait for it or stop it)"
    return (f"SQLite: {text} (the database file is damaged or not what was expected; "
            "check it with 'edge index verify' or 'edge pass validate')")


def describe(exc: BaseException) -> str | None:
    """The user-facing message for ``exc``, or ``None`` when it is a defect of edge."""
    if isinstance(exc, EdgeError):
        return str(exc)
    if isinstance(exc, OSError):
        return describe_os_error(exc)
    if isinstance(exc, sqlite3.Error):
        return describe_sqlite_error(exc)
    cv2 = sys.modules.get("cv2")
    if cv2 is not None and isinstance(exc, cv2.error):
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
        return f"OpenCV: {first} (an image or video could not be read or converted)"
    return None


def _silence_stdout() -> None:
    """After a closed pipe: point stdout at /dev/null so the final flush cannot fail."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def guarded(body: Callable[[], int | None], *, debug: bool = False, prog: str = "edge") -> int:
    """Run ``body()`` inside the error boundary; return the exit status.

    With ``debug`` every error is re-raised (with its traceback) instead.
    """
    try:
        status = int(body() or 0)
        sys.stdout.flush()
        return status
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemExit:
        raise
    except BaseException as exc:  # noqa: BLE001 - this is the boundary
        if debug:
            raise
        message = describe(exc)
        try:
            if message is None:
                print(f"{prog}: internal error: {type(exc).__name__}: {exc} "
                      "(a defect of edge; rerun with --debug and report the traceback)",
                      file=sys.stderr)
                return EXIT_INTERNAL
            print(f"{prog}: error: {message}", file=sys.stderr)
        except (BrokenPipeError, OSError):
            pass
        return EXIT_ERROR
