"""Writing output files atomically: the old file or the whole new one, never half.

Every file ``edge`` writes as a result (vocabularies, models and their
manifests, calibration files, reports, figures, caches, exports) goes
through this module.  The new content is written to a hidden temporary file
beside the target (``.<name>.<pid>-<token>.tmp<suffix>``, same directory so
the rename cannot cross filesystems), flushed and fsynced, then renamed over
the target with :func:`os.replace`, and the directory is fsynced.  If
anything fails on the way (a full disk, a closed pipe, an exception in the
code producing the content) the temporary file is removed and the target is
left as it was.  A process killed by SIGKILL cannot clean up after itself;
the next atomic write to the same target removes temporaries left by
processes that no longer run.

Example::

    with atomic_path("words.npz") as tmp:
        np.savez(tmp, words=words)          # tmp keeps the target's suffix
    write_text("cal.toml", text)
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Iterator
from pathlib import Path


def temporary_for(path: Path) -> Path:
    """A fresh temporary name beside ``path``: ``.<name>.<pid>-<token>.tmp<suffix>``."""
    token = secrets.token_hex(4)
    return path.with_name(f".{path.name}.{os.getpid()}-{token}.tmp{path.suffix}")


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` runs (one of another user counts as running)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove temporaries of ``path`` left by processes that died; return what was removed."""
    path = Path(path)
    removed = []
    try:
        candidates = list(path.parent.glob(f".{path.name}.*.tmp*"))
    except OSError:
        return removed
    for tmp in candidates:
        rest = tmp.name[len(path.name) + 2:]
        pid_text = rest.split("-", 1)[0]
        if not pid_text.isdigit() or pid_alive(int(pid_text)):
            continue
        with contextlib.suppress(OSError):
            tmp.unlink()
            removed.append(tmp)
    return removed


def fsync_directory(directory: str | os.PathLike) -> None:
    """fsync ``directory`` so a rename in it survives a power cut (best effort)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def ensure_parent_folders(path: Path) -> None:
    """Create ``path``'s folders; a part of the path that is a file is ENOTDIR naming ``path``."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in [*reversed(path.parents)] if p.exists() and not p.is_dir()),
                       path.parent)
        raise NotADirectoryError(errno.ENOTDIR, f"{blocker} is a file, not a folder",
                                 str(path)) from None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, make_parents: bool = True) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s new content to; commit it on success.

    The temporary path has the same suffix as ``path`` (so writers that pick
    a format from the suffix, such as ``np.save`` or ``savefig``, behave the
    same).  When the block ends normally the file is fsynced and renamed
    over ``path``; when it raises, the temporary file is removed and
    ``path`` is untouched.  Raises :class:`OSError` as the filesystem does
    (the CLI turns it into ``edge: error: ...``).
    """
    path = Path(path)
    if make_parents:
        ensure_parent_folders(path)
    remove_stale_temporaries(path)
    tmp = temporary_for(path)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(2, "the writer produced no file", str(path))
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_directory(path.parent)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb", **kwargs) -> Iterator:
    """``open(path, mode)`` whose content replaces ``path`` only if the block succeeds."""
    if mode not in ("w", "wb", "wt", "x", "xb", "xt"):
        raise ValueError(f"atomic_open: mode {mode!r} is not a write mode")
    with atomic_path(path) as tmp:
        with open(tmp, mode.replace("x", "w"), **kwargs) as fh:
            yield fh
            fh.flush()


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Replace ``path``'s content by ``data`` atomically; return ``path``."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Replace ``path``'s content by ``text`` atomically; return ``path``."""
    return write_bytes(path, text.encode(encoding))
