"""Read-only storage and paths that cannot be written: every writer of ``matrix.WRITERS``.

Three ways to make a destination unwritable:

- ``read-only``: as root (who ignores file modes), a tmpfs is mounted, the
  files a command opens for writing are staged onto it (an existing index for
  ``edge index add``, an interrupted pass for ``edge pass recover``), and it is
  remounted read-only (``mount -o remount,ro``: EROFS); as another user the
  destination directory and the staged files are made read-only with chmod
  (EACCES) instead;
- ``not a directory``: the output path lies under a regular file (ENOTDIR),
  for every user.

The command must stop with one ``edge: error:`` line (naming the read-only
filesystem, the permission or the path), change nothing on the destination
and leave no temporary file.
"""

from __future__ import annotations

import os
import stat
import subprocess

import pytest

from faults import harness as h
from faults.matrix import WRITER_ROW, WRITERS, writer_argv
from faults.test_disk_full import stage_writer

RO_WORDS = ("read-only", "Read-only", "readonly", "Permission denied", "permission")
NOTDIR_WORDS = ("Not a directory", "not a directory", "No such file", "exists")


def _judge(out, dest_before, dest_after, dest, words, what):
    verdict, detail = h.status_verdict(out)
    verdicts = []
    if verdict is None:
        verdicts.append((h.SILENT_WRONG, f"exit 0 although {what}"))
    else:
        verdicts.append((verdict, detail))
        if verdict == h.CLEAN_ERROR and not any(w in out.error_line() for w in words):
            verdicts.append((h.UNCLEAR, f"the error does not say why ({what}): {out.error_line()[:200]}"))
    if dest_after != dest_before:
        changed = sorted(set(dest_after.items()) ^ set(dest_before.items()))
        verdicts.append((h.LOST_FRAMES if any(".pass" in k for k, _ in changed) else h.DEBRIS,
                         f"the unwritable destination changed: {changed[0][0]}"))
    stray = h.stray_temporaries(dest) if dest.is_dir() else []
    if stray:
        verdicts.append((h.DEBRIS, f"stray temporaries: {stray[0].name}"))
    return h.worst(*verdicts)


def _make_readonly(dest: Path) -> str:
    if os.geteuid() == 0:
        r = subprocess.run(["mount", "-o", "remount,ro", str(dest)], capture_output=True, text=True,
                           timeout=30)
        if r.returncode != 0:
            pytest.skip(f"cannot remount {dest} read-only: {r.stderr.strip()}")
        return "tmpfs remounted read-only"
    for p in sorted(dest.rglob("*"), reverse=True):
        p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    dest.chmod(0o555)
    return "chmod a-w"


from pathlib import Path  # noqa: E402


@pytest.mark.parametrize("name", list(WRITERS))
def test_read_only_destination(world, small_fs, tmp_path, name):
    findings = h.Findings()
    if os.geteuid() == 0:
        dest = small_fs("8m")
    else:
        dest = tmp_path / "dest"
        dest.mkdir()
    case = tmp_path / "case"
    w, inputs = stage_writer(world, name, case, dest)
    how = _make_readonly(dest)
    before = h.tree_digest(dest)
    argv = writer_argv(w, inputs, dest)
    out = h.run_edge(argv, timeout=w.timeout)
    label = (f"edge {' '.join(a.replace(str(dest), '<RO>').replace(str(case), '<W>') for a in argv)}"
             f"  [{how}]")
    verdict, detail = _judge(out, before, h.tree_digest(dest), dest, RO_WORDS, "the destination is read-only")
    findings.add(WRITER_ROW.get(name, name), "read-only", verdict, detail, label)
    if os.geteuid() != 0:
        for p in [dest, *dest.rglob("*")]:
            p.chmod(p.stat().st_mode | stat.S_IWUSR)
    findings.check()


@pytest.mark.parametrize("name", [n for n, w in WRITERS.items() if not w.existing])
def test_destination_under_a_file(world, tmp_path, name):
    findings = h.Findings()
    case = tmp_path / "case"
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file\n")
    dest = blocker / "sub"
    w = WRITERS[name]
    inputs = world.stage(case / "in", w.inputs) if w.inputs else {}
    if w.kind == "record":  # the configuration is readable; its output directory lies under a file
        from faults.world import record_config

        cfg = tmp_path / "record.toml"
        cfg.write_text(record_config(dest / "rec"))
        argv = ["record", "-c", str(cfg), "--seconds", "30"]
    else:
        argv = writer_argv(w, inputs, dest)
    out = h.run_edge(argv, timeout=w.timeout)
    label = (f"edge {' '.join(a.replace(str(tmp_path), '<W>') for a in argv)}  [<W>/blocker is a "
             "regular file]")
    verdict, detail = _judge(out, {}, {}, tmp_path, NOTDIR_WORDS, "a part of the path is a file")
    if blocker.read_text() != "a regular file\n":
        verdict, detail = h.DEBRIS, "the regular file in the path was overwritten"
    findings.add(WRITER_ROW.get(name, name), "not a directory", verdict, detail, label)
    findings.check()
