"""The fault-injection harness: run ``edge`` as a process and judge the outcome.

Every case of the fault suite runs one ``edge`` command on damaged input, on
a full or read-only filesystem, or kills it, and then :func:`classify` gives
the outcome one verdict:

``clean error``
    exit status 1 (or a status the command documents, such as 3 of
    ``edge pass recover``: recovered in part) with one ``edge: error: ...``
    line, the last one on standard error;
``identical``
    exit status 0 and the same answer as on the undamaged input;
``traceback``, ``internal error``, ``hang``, ``silent wrong``,
``lost frames``, ``debris``, ``bad exit``, ``unclear error``, ``no resume``
    defects: a Python traceback; ``edge: internal error`` (status 70); no
    answer within the timeout; status 0 with another answer; a frame that
    was committed (readable by its bytes, CRC and time) before the command
    and is not afterwards, from the pass or from the ``.orig`` copies that
    ``edge pass recover`` keeps; a stray ``.<name>.<pid>-<token>.tmp``
    temporary or an output file that differs from the clean run's (a
    truncated one); an exit status no one documents (2, a signal); a failure
    without its ``edge: error:`` line; a command that, rerun after a crash,
    fails instead of resuming (``no resume``).

The frame check reads passes on its own (``sqlite3`` and the data files, as
docs/PASS_FORMAT.md describes them), not through ``edge.passes``.

With ``EDGE_FAULT_LOG=FILE`` every verdict is appended to FILE as a JSON line
(``tools/fault_matrix.py`` turns them into docs/RELIABILITY.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

CLEAN_ERROR = "clean error"
IDENTICAL = "identical"
TRACEBACK = "traceback"
INTERNAL = "internal error"
HANG = "hang"
SILENT_WRONG = "silent wrong"
LOST_FRAMES = "lost frames"
DEBRIS = "debris"
BAD_EXIT = "bad exit"
UNCLEAR = "unclear error"
NO_RESUME = "no resume"

GOOD = (CLEAN_ERROR, IDENTICAL)
DEFECTS = (TRACEBACK, INTERNAL, HANG, SILENT_WRONG, LOST_FRAMES, DEBRIS, BAD_EXIT, UNCLEAR, NO_RESUME)
VERDICTS = GOOD + DEFECTS

#: The default timeout of one command (seconds); hangs fail fast.
TIMEOUT = float(os.environ.get("EDGE_FAULT_TIMEOUT", "60"))

TEMPORARY = re.compile(r"^\..+\.\d+-[0-9a-f]+\.tmp")


@dataclasses.dataclass
class Outcome:
    argv: list[str]
    returncode: int | None  # None: killed after the timeout
    stdout: str
    stderr: str
    seconds: float

    @property
    def timed_out(self) -> bool:
        return self.returncode is None

    def shell(self) -> str:
        return "edge " + " ".join(self.argv)

    def error_line(self) -> str:
        lines = [ln for ln in self.stderr.splitlines() if ln.strip()]
        return lines[-1] if lines else ""


def edge_env(**extra) -> dict:
    env = dict(os.environ)
    env.update(EDGE_PROGRESS="0", PYTHONPATH=str(REPO), PYTHONDONTWRITEBYTECODE="1",
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    env.pop("EDGE_CONFIG", None)
    env.update(extra)
    return env


def edge_argv(args) -> list[str]:
    return [sys.executable, "-m", "edge", *[str(a) for a in args]]


def run_edge(args, *, cwd=None, timeout: float = TIMEOUT, env=None) -> Outcome:
    """Run ``edge ARGS`` in a new process group; kill the group after ``timeout`` seconds."""
    args = [str(a) for a in args]
    t0 = time.monotonic()
    proc = subprocess.Popen(edge_argv(args), cwd=cwd, env=env or edge_env(), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            errors="replace", start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        with _suppress():
            os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        code = None
    return Outcome(args, code, out, err, time.monotonic() - t0)


class _suppress:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return exc[0] is not None and issubclass(exc[0], OSError)


def spawn_edge(args, *, cwd=None, env=None) -> subprocess.Popen:
    """Start ``edge ARGS`` (for killing it); its output goes to pipes read by the caller."""
    return subprocess.Popen(edge_argv(args), cwd=cwd, env=env or edge_env(), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            errors="replace", start_new_session=True)


# --------------------------------------------------------------------------- verdicts

def status_verdict(out: Outcome, documented=()) -> tuple[str | None, str]:
    """The verdict that the process's status and messages alone decide, or ``None`` (exit 0)."""
    text = out.stdout + out.stderr
    if out.timed_out:
        return HANG, f"no answer within {out.seconds:.0f} s"
    if "Traceback (most recent call last)" in text:
        tail = [ln for ln in out.stderr.splitlines() if ln.strip()][-1:] or [""]
        return TRACEBACK, f"status {out.returncode}: {tail[0][:200]}"
    if out.returncode == 70 or "edge: internal error" in text:
        return INTERNAL, out.error_line()[:300]
    if out.returncode == 0:
        return None, ""
    if out.returncode in documented:
        return CLEAN_ERROR, f"status {out.returncode} (documented): {out.error_line()[:200]}"
    if out.returncode != 1:
        return BAD_EXIT, f"status {out.returncode}: {out.error_line()[:200]}"
    errors = [ln for ln in out.stderr.splitlines() if ln.startswith("edge: error: ")]
    if len(errors) != 1 or out.error_line() != errors[0] or len(errors[0]) <= len("edge: error: "):
        return UNCLEAR, f"stderr: {out.stderr.strip()[-300:]!r}"
    return CLEAN_ERROR, errors[0][:300]


def classify(out: Outcome, answer, reference, documented=()) -> tuple[str, str]:
    """The verdict of ``out`` whose normalised answer is ``answer`` (reference: the clean run's)."""
    verdict, detail = status_verdict(out, documented)
    if verdict is not None:
        return verdict, detail
    ref_code, ref_answer = reference
    if ref_code == 0 and answer == ref_answer:
        return IDENTICAL, ""
    return SILENT_WRONG, f"exit 0 with another answer: {_difference(answer, ref_answer)}"


def _difference(a, b, where: str = "") -> str:
    """Where ``a`` first differs from ``b``, briefly."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted({*a, *b}, key=str):
            if a.get(k) != b.get(k):
                return _difference(a.get(k), b.get(k), f"{where}.{k}")
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return f"{where or 'answer'}: {len(a)} items vs {len(b)} in the clean run"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if x != y:
                return _difference(x, y, f"{where}[{i}]")
    sa, sb = str(a), str(b)
    i = next((k for k in range(min(len(sa), len(sb))) if sa[k] != sb[k]), min(len(sa), len(sb)))
    return (f"{where or 'answer'}: {sa[max(0, i - 30):i + 60]!r} vs clean "
            f"{sb[max(0, i - 30):i + 60]!r}")


def worst(*verdicts: tuple[str, str]) -> tuple[str, str]:
    """The most serious of several (verdict, detail) pairs."""
    order = [HANG, TRACEBACK, INTERNAL, BAD_EXIT, LOST_FRAMES, NO_RESUME, DEBRIS, SILENT_WRONG, UNCLEAR,
             CLEAN_ERROR, IDENTICAL]
    return min(verdicts, key=lambda v: order.index(v[0]))


# --------------------------------------------------------------------------- the log

def log_verdict(command: str, fault: str, verdict: str, detail: str = "", case: str = "",
                slow: bool = False) -> None:
    """Append one verdict to $EDGE_FAULT_LOG (if set)."""
    path = os.environ.get("EDGE_FAULT_LOG")
    if not path:
        return
    line = json.dumps({"command": command, "fault": fault, "verdict": verdict,
                       "detail": detail, "case": case, "slow": slow}) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line.encode())
    finally:
        os.close(fd)


class Findings:
    """The verdicts of one test: logged as they come, asserted at the end."""

    def __init__(self, slow: bool = False) -> None:
        self.slow = slow
        self.defects: list[str] = []
        self.count = 0

    def add(self, command: str, fault: str, verdict: str, detail: str, case: str) -> None:
        assert verdict in VERDICTS, verdict
        self.count += 1
        log_verdict(command, fault, verdict, detail, case, self.slow)
        if verdict in DEFECTS:
            self.defects.append(f"[{verdict}] {command} / {fault}: {case}: {detail}")

    def check(self) -> None:
        if self.defects:
            shown = "\n  ".join(self.defects[:25])
            more = f"\n  ... and {len(self.defects) - 25} more" if len(self.defects) > 25 else ""
            raise AssertionError(f"{len(self.defects)} of {self.count} case(s) are defects:\n  "
                                 f"{shown}{more}")


# --------------------------------------------------------------------------- damage

def flip_bytes(path: Path, flips) -> str:
    """XOR bytes of ``path``: ``flips`` = [(position in [0, 1), mask 1..255)]."""
    data = bytearray(path.read_bytes())
    if not data:
        return "empty file"
    where = []
    for frac, mask in flips:
        pos = min(len(data) - 1, int(frac * len(data)))
        data[pos] ^= mask
        where.append(f"{pos}^{mask:#04x}")
    path.write_bytes(bytes(data))
    return f"flip {path.name} @ " + ",".join(where) + f" of {len(data)}"


def truncate_file(path: Path, frac: float) -> str:
    size = path.stat().st_size
    keep = min(size - 1, int(frac * size)) if size else 0
    os.truncate(path, max(0, keep))
    return f"truncate {path.name} {size} -> {max(0, keep)} bytes"


# --------------------------------------------------------------------------- passes, read independently

@dataclasses.dataclass(frozen=True)
class Frame:
    t_mono: float
    crc: int
    jpeg_sha: str
    offset: int
    length: int


def _read_frame_rows(db: Path) -> list[tuple] | None:
    """Rows (idx, t_mono, offset, length, crc32) of the frames table of a copy of ``db`` (with its WAL)."""
    if not db.is_file():
        return None
    with tempfile.TemporaryDirectory(prefix="edge-faults-db-") as tmp:
        copy = Path(tmp) / "p.sqlite"
        shutil.copyfile(db, copy)
        wal = db.with_name(db.name + "-wal")
        if wal.is_file():
            shutil.copyfile(wal, copy.with_name("p.sqlite-wal"))
        try:
            conn = sqlite3.connect(copy)
            try:
                return conn.execute("SELECT idx, t_mono, offset, length, crc32 FROM frames "
                                    "ORDER BY idx").fetchall()
            finally:
                conn.close()
        except (sqlite3.Error, OverflowError, ValueError):
            return None


def committed_frames(pass_dir: Path) -> list[Frame]:
    """Every frame of ``pass_dir`` whose row and bytes are sound (CRC), read without edge."""
    rows = _read_frame_rows(pass_dir / "pass.sqlite") or []
    try:
        data = (pass_dir / "frames.mjpeg").read_bytes()
    except OSError:
        data = b""
    frames = []
    for _idx, t, off, length, crc in rows:
        try:
            blob = data[int(off):int(off) + int(length)]
        except (TypeError, ValueError):
            continue
        if len(blob) == length and (zlib.crc32(blob) & 0xFFFFFFFF) == (int(crc) & 0xFFFFFFFF):
            frames.append(Frame(float(t), int(crc) & 0xFFFFFFFF, hashlib.sha256(blob).hexdigest(),
                                int(off), int(length)))
    return frames


def intact_frames(reference: list[Frame], pass_dir: Path) -> list[Frame]:
    """The reference frames whose JPEG bytes are still in place in ``pass_dir``'s frames.mjpeg."""
    try:
        data = (pass_dir / "frames.mjpeg").read_bytes()
    except OSError:
        return []
    return [f for f in reference
            if hashlib.sha256(data[f.offset:f.offset + f.length]).hexdigest() == f.jpeg_sha]


def frames_to_keep(reference: list[Frame], pass_dir: Path) -> list[Frame]:
    """The frames readable in ``pass_dir`` before a command: its sound rows, plus the
    reference frames whose bytes are in place though their rows cannot be read."""
    readable = committed_frames(pass_dir)
    shas = {f.jpeg_sha for f in readable}
    return readable + [f for f in intact_frames(reference, pass_dir) if f.jpeg_sha not in shas]


def _file_digests(directory: Path) -> dict[str, str]:
    out = {}
    for p in directory.iterdir() if directory.is_dir() else ():
        if p.is_file():
            out[p.name] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def snapshot_files(directory: Path) -> dict[str, str]:
    """sha256 of every file in ``directory`` (to know later whether the originals were kept)."""
    return _file_digests(directory)


def lost_frames(must_keep: list[Frame], pass_dir: Path, before_files: dict[str, str]) -> list[Frame]:
    """Frames of ``must_keep`` that cannot be read after the command.

    A frame is kept when a frames table in the directory (``pass.sqlite`` or a
    copy of it, such as ``pass.sqlite.orig``) holds a row with its time whose
    bytes in a data file (``frames.mjpeg`` or a copy) match its CRC; or, when
    the damage made the table unreadable before the command, when the damaged
    database is still there byte for byte and the frame's bytes too.
    """
    if not must_keep:
        return []
    files = sorted(p for p in pass_dir.iterdir()) if pass_dir.is_dir() else []
    dbs = [p for p in files if p.name.startswith("pass.sqlite") and p.is_file()
           and not p.name.endswith(("-wal", "-shm", "-journal"))]
    datas = [p.read_bytes() for p in files if p.name.startswith("frames.mjpeg") and p.is_file()]
    found: set[tuple[float, str]] = set()
    for db in dbs:
        for _idx, t, off, length, crc in _read_frame_rows(db) or []:
            for data in datas:
                try:
                    blob = data[int(off):int(off) + int(length)]
                except (TypeError, ValueError):
                    continue
                if len(blob) == length and (zlib.crc32(blob) & 0xFFFFFFFF) == (int(crc) & 0xFFFFFFFF):
                    found.add((float(t), hashlib.sha256(blob).hexdigest()))
                    break
    after = _file_digests(pass_dir)
    kept_db = {before_files.get(n) for n in ("pass.sqlite",)} <= set(after.values()) and (
        "pass.sqlite-wal" not in before_files or before_files["pass.sqlite-wal"] in after.values())
    lost = []
    for f in must_keep:
        if (f.t_mono, f.jpeg_sha) in found:
            continue
        if kept_db and any(hashlib.sha256(d[f.offset:f.offset + f.length]).hexdigest() == f.jpeg_sha
                           for d in datas):
            continue  # the table was (and still is) unreadable; the original is kept as it was
        lost.append(f)
    return lost


def stray_temporaries(root: Path) -> list[Path]:
    """Temporaries of edge.atomic (``.<name>.<pid>-<token>.tmp...``) under ``root``."""
    return sorted(p for p in root.rglob(".*") if TEMPORARY.match(p.name))


def tree_digest(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``root``."""
    if not root.exists():
        return {}
    if root.is_file():
        return {root.name: hashlib.sha256(root.read_bytes()).hexdigest()}
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- indexes

#: Columns that hold timings or wall-clock times (and the catalog checksum, which covers
#: them), left out of index dumps.
VOLATILE_INDEX = {("meta", "created_wall"), ("meta", "catalog_sha256"), ("indexed_passes", "seconds"),
                  ("indexed_passes", "t_wall_done")}


def index_dump(path: Path, base: Path | None = None) -> dict | str:
    """A canonical dump of an index's tables without timing columns (frame ids by pass and idx).

    Returns a string describing the failure when the file cannot be read.
    """
    if not path.is_file():
        return "missing"
    with tempfile.TemporaryDirectory(prefix="edge-faults-ix-") as tmp:
        copy = Path(tmp) / "i.sqlite"
        shutil.copyfile(path, copy)
        for suffix in ("-wal", "-journal"):
            side = path.with_name(path.name + suffix)
            if side.is_file():
                shutil.copyfile(side, copy.with_name("i.sqlite" + suffix))
        try:
            conn = sqlite3.connect(copy)
            try:
                return _dump(conn, base)
            finally:
                conn.close()
        except sqlite3.Error as exc:
            return f"unreadable: {exc}"


def _dump(conn, base) -> dict:
    out = {}
    ok = conn.execute("PRAGMA integrity_check").fetchall()
    out["integrity"] = [r[0] for r in ok]
    out["user_version"] = conn.execute("PRAGMA user_version").fetchone()[0]
    tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table' "
                                         "ORDER BY name")]
    frame_key = {}
    if "frames" in tables:
        frame_key = {r[0]: (r[1], r[2]) for r in conn.execute("SELECT id, pass_id, idx FROM frames")}
    for table in tables:
        cols = [r[1] for r in conn.execute(f"PRAGMA table_info({table})")]
        keep = [c for c in cols if (table, c) not in VOLATILE_INDEX and not (table == "frames" and c == "id")]
        rows = []
        for row in conn.execute(f"SELECT {', '.join(cols)} FROM {table}"):
            rec = dict(zip(cols, row, strict=True))
            if table == "meta" and (table, rec.get("key")) in VOLATILE_INDEX:
                continue
            if "frame_id" in rec:
                rec["frame_id"] = frame_key.get(rec["frame_id"], ("?", rec["frame_id"]))
            vals = []
            for c in keep:
                v = rec[c]
                if isinstance(v, bytes):
                    v = hashlib.sha256(v).hexdigest()[:16]
                elif isinstance(v, str) and base is not None:
                    v = v.replace(str(base), "<W>")
                vals.append(v)
            rows.append(tuple(vals))
        out[table] = sorted(rows, key=repr)
    return out
