"""The one error boundary: every failure a user meets is one `edge: error:` line."""

from __future__ import annotations

import errno
import sqlite3
import subprocess
import sys

import pytest

from edge.cli.boundary import (
    EXIT_BROKEN_PIPE,
    EXIT_ERROR,
    EXIT_INTERNAL,
    describe_os_error,
    guarded,
)
from edge.errors import ConfigError


def _raise(exc):
    def body():
        raise exc
    return body


@pytest.mark.parametrize("code, words", [
    (errno.ENOSPC, "disk is full"),
    (errno.EROFS, "read-only"),
    (errno.EACCES, "permission denied"),
    (errno.EISDIR, "directory"),
    (errno.ENOENT, "check the path"),
])
def test_os_errors_name_the_file_and_the_remedy(capsys, code, words):
    exc = OSError(code, "os says no", "/data/site.sqlite")
    assert guarded(_raise(exc)) == EXIT_ERROR
    err = capsys.readouterr().err
    assert err.startswith("edge: error: /data/site.sqlite: os says no")
    assert words in err
    assert "Traceback" not in err


def test_two_file_names_are_both_named():
    exc = OSError(errno.EXDEV, "Invalid cross-device link", "/a/x.tmp", None, "/b/x")
    assert describe_os_error(exc).startswith("/a/x.tmp -> /b/x: Invalid cross-device link")


def test_edge_errors_and_sqlite_errors_are_one_line(capsys):
    assert guarded(_raise(ConfigError("option --k=0: expected a positive integer"))) == 1
    assert capsys.readouterr().err == "edge: error: option --k=0: expected a positive integer\n"
    assert guarded(_raise(sqlite3.DatabaseError("database disk image is malformed"))) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error: SQLite: database disk image is malformed")


def test_opencv_errors_are_user_errors(capsys):
    import cv2

    def body():
        cv2.imdecode(None, cv2.IMREAD_COLOR)

    assert guarded(body) == EXIT_ERROR
    assert capsys.readouterr().err.startswith("edge: error: OpenCV: ")


def test_defects_are_reported_as_internal_errors_with_their_own_status(capsys):
    assert guarded(_raise(KeyError("frames"))) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert err.startswith("edge: internal error: KeyError") and "--debug" in err


def test_debug_reraises_with_the_traceback():
    with pytest.raises(OSError):
        guarded(_raise(OSError(errno.ENOSPC, "No space left on device", "x")), debug=True)


def test_main_turns_a_missing_file_into_an_error(capsys):
    from edge.cli import main

    assert main(["index", "info", "--index", "/nonexistent/site.sqlite"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("edge: error:") and "site.sqlite" in err


def test_a_closed_pipe_ends_quietly():
    """`edge --help | head -1`: the reader goes away; no traceback, no 'Exception ignored'."""
    proc = subprocess.Popen([sys.executable, "-m", "edge", "index", "add", "--help"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.read(10)
    proc.stdout.close()  # the reader exits, as head does
    _, err = proc.communicate(timeout=60)
    assert b"Traceback" not in err and b"Exception ignored" not in err, err.decode()
    assert proc.returncode in (0, EXIT_BROKEN_PIPE)
