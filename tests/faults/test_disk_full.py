"""A full disk: every writer of ``matrix.WRITERS`` writing into a 2 MB tmpfs that runs out.

As root, a tmpfs of 2 MB is mounted (``mount -t tmpfs -o size=2m``) and
filled with a filler file until only a share of the clean output's size is
left (outputs larger than the filesystem get it empty).  The command must stop
with one ``edge: error:`` line naming the full disk (or, if its output fitted,
give the clean run's output), leave no temporary file and no output that
differs from the clean run's, and then, with the space freed:

- a pass that was being written (``edge record``, ``edge synth``,
  ``edge import``) keeps every committed frame through ``edge pass recover``;
- ``edge index add`` and ``edge synth`` resume to the clean run's result;
- ``edge pass recover`` rerun gives the clean recovery.

Skipped (with the reason) when not root or when mount fails.
"""

from __future__ import annotations

import errno
import os
import shutil

import pytest

from faults import harness as h
from faults.matrix import WRITER_ROW, WRITERS, raw_pass_state, writer_argv
from faults.world import record_config

QUICK_LEVELS = (0.5,)
SLOW_LEVELS = (0.0, 0.2, 0.8, 0.95)
FS_SIZE = 2 * 1024 * 1024

FULL_WORDS = ("No space left", "disk is full", "database or disk is full", "disk quota")


def fill(dest, free: int) -> None:
    """Fill the filesystem of ``dest`` until about ``free`` bytes are left."""
    st = os.statvfs(dest)
    want = max(0, st.f_bavail * st.f_frsize - free)
    chunk = b"\0" * 65536
    with open(dest / ".filler", "wb") as fh:
        while want > 0:
            try:
                want -= fh.write(chunk[:min(len(chunk), want)])
            except OSError as exc:
                if exc.errno == errno.ENOSPC:
                    break
                raise
        try:
            fh.flush()
        except OSError:
            pass


def stage_writer(world, name, case, dest):
    w = WRITERS[name]
    inputs = world.stage(case / "in", w.inputs) if w.inputs else {}
    if w.existing:
        world.stage(dest, w.existing)
    if w.kind == "record":
        (dest / "record.toml").write_text(record_config(dest / "rec"))
    return w, inputs


def reference_output(world, name, ref_root):
    key = f"writer:{name}"
    if key not in world.references:
        case = ref_root / f"writer-{name.replace(' ', '_').replace('(', '').replace(')', '')}"
        dest = case / "dest"
        dest.mkdir(parents=True)
        w, inputs = stage_writer(world, name, case, dest)
        if w.kind == "record":
            world.references[key] = (None, 10**9)  # endless: as large as the filesystem
            return world.references[key]
        out = h.run_edge(writer_argv(w, inputs, dest), timeout=w.timeout)
        assert out.returncode == 0, f"clean {name}: {out.stderr}"
        target = dest / w.output
        if w.kind == "recover":
            digest = raw_pass_state(target)
        elif w.kind == "index":
            digest = h.index_dump(target, case / "in")
        elif w.kind == "passes":
            digest = {str(p.relative_to(target)): [(f.t_mono, f.jpeg_sha) for f in h.committed_frames(p)]
                      for p in sorted(target.rglob("*.pass"))}
        else:
            digest = h.tree_digest(target)
        size = sum(p.stat().st_size for p in ([target] if target.is_file() else target.rglob("*"))
                   if p.is_file())
        world.references[key] = (digest, size)
    return world.references[key]


def run_full(world, ref_root, small_fs, tmp_path, name, level, findings):
    ref, size = reference_output(world, name, ref_root)
    dest = small_fs("2m")
    case = tmp_path / "case"
    w, inputs = stage_writer(world, name, case, dest)
    free = int(level * min(size, FS_SIZE)) if w.kind != "recover" else int(level * 65536)
    fill(dest, free)
    argv = writer_argv(w, inputs, dest)
    out = h.run_edge(argv, timeout=w.timeout)
    label = (f"edge {' '.join(a.replace(str(dest), '<FS>').replace(str(case), '<W>') for a in argv)}"
             f"  [2 MB tmpfs, {free} bytes free]")
    verdicts = []
    verdict, detail = h.status_verdict(out)
    target = dest / w.output
    if verdict is None:
        verdicts.append(_fitted(w, target, ref, case))
    else:
        verdicts.append((verdict, detail))
        if verdict == h.CLEAN_ERROR and not any(word in out.error_line() for word in FULL_WORDS):
            verdicts.append((h.UNCLEAR, f"the error does not name the full disk: {out.error_line()[:200]}"))
    stray = h.stray_temporaries(dest)
    if stray:
        verdicts.append((h.DEBRIS, f"stray temporaries: {', '.join(p.name for p in stray[:3])}"))
    if w.kind in ("file", "tree") and isinstance(ref, dict):
        mine = h.tree_digest(target)
        bad = [k for k, v in mine.items() if ref.get(k) != v]
        if bad:
            verdicts.append((h.DEBRIS, f"left a truncated or different output: {bad[0]}"))
    # free the space, then what was being written must be recoverable or resumable
    (dest / ".filler").unlink(missing_ok=True)
    verdicts.extend(_after_space_freed(world, w, name, argv, target, ref, case))
    findings.add(WRITER_ROW.get(name, name), "disk full", *h.worst(*verdicts), label)


def _fitted(w, target, ref, case):
    """The command succeeded (its output fitted): it must be the clean run's."""
    if w.kind in ("file", "tree"):
        return (h.IDENTICAL, "") if h.tree_digest(target) == ref else (
            h.SILENT_WRONG, "exit 0 but the output differs from the clean run's")
    if w.kind == "index":
        dump = h.index_dump(target, case / "in")
        return (h.IDENTICAL, "") if dump == ref else (h.SILENT_WRONG, "exit 0 but the index differs: "
                                                     + h._difference(dump, ref))
    if w.kind == "recover":
        state = raw_pass_state(target)
        return (h.IDENTICAL, "") if state == ref else (h.SILENT_WRONG, "exit 0 but the pass differs: "
                                                      + h._difference(state, ref))
    return h.IDENTICAL, ""


def _after_space_freed(world, w, name, argv, target, ref, case):
    out = []
    passes = []
    if w.kind in ("passes", "record"):
        passes = sorted(target.rglob("*.pass")) if target.is_dir() else []
    elif w.kind == "recover":
        passes = [target]
    for p in passes:
        keep = h.committed_frames(p)
        before = h.snapshot_files(p)
        rec = h.run_edge(["pass", "recover", p])
        v, d = h.status_verdict(rec, (3,))
        if v not in (None, h.CLEAN_ERROR) or (v == h.CLEAN_ERROR and keep):
            out.append((h.NO_RESUME if v == h.CLEAN_ERROR else v,
                        f"edge pass recover {p.name} after freeing space: {d}"))
        lost = h.lost_frames(keep, p, before)
        if lost:
            out.append((h.LOST_FRAMES, f"{p.name}: {len(lost)} of {len(keep)} committed frames lost"))
    if w.kind in ("index", "recover") or name == "synth":
        again = h.run_edge(argv, timeout=w.timeout)
        v, d = h.status_verdict(again)
        if v is not None:
            out.append((h.NO_RESUME if v == h.CLEAN_ERROR else v, f"rerun after freeing space: {d}"))
        elif w.kind == "index":
            dump = h.index_dump(target, case / "in")
            if dump != ref:
                out.append((h.SILENT_WRONG, "rerun after freeing space: the index differs from a clean "
                                            "run's: " + h._difference(dump, ref)))
        elif w.kind == "recover":
            state = raw_pass_state(target)
            if state != ref:
                out.append((h.SILENT_WRONG, "rerun after freeing space: the pass differs: "
                            + h._difference(state, ref)))
        else:
            mine = {str(p.relative_to(target)): [(f.t_mono, f.jpeg_sha) for f in h.committed_frames(p)]
                    for p in sorted(target.rglob("*.pass"))}
            if mine != ref:
                out.append((h.SILENT_WRONG, "rerun after freeing space: the passes differ from a clean "
                                            "run's: " + h._difference(mine, ref)))
    return out


def _case(world, ref_root, small_fs, tmp_path, name, levels, slow):
    findings = h.Findings(slow=slow)
    for k, level in enumerate(levels):
        sub = tmp_path / f"l{k}"
        sub.mkdir()
        run_full(world, ref_root, small_fs, sub, name, level, findings)
        shutil.rmtree(sub / "case", ignore_errors=True)
    findings.check()


@pytest.mark.parametrize("name", list(WRITERS))
def test_disk_full(world, ref_root, small_fs, tmp_path, name):
    _case(world, ref_root, small_fs, tmp_path, name, QUICK_LEVELS, slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(WRITERS))
def test_disk_full_levels(world, ref_root, small_fs, tmp_path, name):
    _case(world, ref_root, small_fs, tmp_path, name, SLOW_LEVELS, slow=True)
